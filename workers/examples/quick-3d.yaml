# A deterministic run of the 3D model (docs/model.md §13): the verification train (1 motor + 1
# trailer car of a CRH3, 38 DOF a car) at 250 km/h over two rails in vertical and lateral bending
# and torsion, Hertz normal and Kalker creep contact, with the German low-disturbance vertical,
# alignment, cross-level and gauge irregularity on both rails.
name: quick-3d
description: >-
  Deterministic 3D run: 1 motor + 1 trailer car at 250 km/h over 4 x 15 m of ballasted track,
  both rails, Kalker creep, German low-disturbance irregularity in four components (well under a
  minute once the kernels are compiled).
analysis: deterministic
model: 3d
train: 1M1T
speed_kmh: 250
irregularity:
  spectrum: german-low
  seed: 2021
solver:
  dt: 1.0e-4
output:
  decimation: 10            # 1 kHz display histories
responses:
  - displacement:rail.left.z@x=37.5
  - displacement:rail.left.y@x=37.5
  - displacement:sleeper.z@x=37.5
  - acceleration:car1.body.z
  - acceleration:car1.body.y
  - displacement:car1.body.rx
  - wheel_rail_force:car1.wheelset1.left
  - lateral_force:car1.wheelset1.left
  - derailment_coefficient:car1.wheelset1.left
  - unloading_ratio:car1.wheelset1.left
