# A deterministic run of the verification train (1 motor + 1 trailer car of a CRH3) at 250 km/h
# over the default ballasted track, with the German low-disturbance irregularity: the quickest
# end-to-end check of an installation (`tbtss run quick`).
name: quick
description: >-
  Deterministic run: 1 motor + 1 trailer car at 250 km/h over 4 x 15 m of ballasted track with
  German low-disturbance irregularity (seconds once the kernels are compiled).
analysis: deterministic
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
  - displacement:rail.z@x=37.5
  - displacement:sleeper.z@x=37.5
  - displacement:ballast.z@x=37.5
  - acceleration:car1.body.z
  - wheel_rail_force:car1.wheelset1
