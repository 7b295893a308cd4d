# The verification case of the paper (Section 3.1) at a tenth of its size: the 1M1T train at
# 250 km/h, one random parameter -- the rail pad stiffness of the whole zone, N(79, 8.5) MN/m --
# represented by 50 GP points, and the PDEM of three responses.
name: quick-pdem
description: >-
  PDEM study: 1 motor + 1 trailer car at 250 km/h, random pad stiffness N(79, 8.5) MN/m, 50 GP
  points, PDEM of rail displacement, car-body acceleration and wheel-rail force (a few minutes).
analysis: pdem
train: 1M1T
speed_kmh: 250
irregularity:
  spectrum: german-low
  seed: 2021               # one irregularity sample shared by every point
random_parameters:
  random: [k_pc]
  k_pc:
    shared: true           # one value for the whole zone, as in the paper's verification
    mean: 79.0e+6          # N/m per rail seat
    std: 8.5e+6
design:
  method: gp
  n: 50
  seed: 1
  probabilities: equal
solver:
  dt: 1.0e-4
output:
  decimation: 10           # 1 kHz display histories; PDEM uses every step
responses:
  - displacement:rail.z@x=37.5
  - acceleration:car1.body.z
  - wheel_rail_force:car1.wheelset1
pdem:
  p_target: 0.9974
  limiter: superbee
  exceedance_limits:            # P(max |response| over the zone passage > limit)
    displacement:rail.z@x=37.5: [1.20e-3, 1.25e-3, 1.30e-3]   # m
    acceleration:car1.body.z: [0.25]                          # m/s^2
