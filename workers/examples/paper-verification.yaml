# The paper's numerical verification (Mao et al. 2021, Section 3.1, Fig. 9): PDEM with 400
# representative points against Monte Carlo with 9 999 samples of the same input.
#
# - train: 1 motor + 1 trailer car (CRH3 presets, parameters.md §2.5) at 250 km/h;
# - one random parameter: the rail pad stiffness k_pc ~ N(79, 8.5) MN/m per rail seat, one value
#   for the whole random zone ("shared"), parameters.md §0 "MCS check";
# - one irregularity sample (German low-interference spectrum, 0.04-3.14 rad/m), the same for
#   every point and sample;
# - responses: rail displacement and acceleration at the pad nearest x = 37.5 m (middle of
#   section 3), as in Fig. 9 (a)-(d).
#
# The GP set of Eq. 16 (the paper's point design, Section 2.3) is nested: its first n points are
# the n-point set, so scripts/paper_reproduction.py evaluates PDEM at n = 50, 100, 200 from the
# same stored points.
#
# Integrator: HHT-alpha (alpha = -0.1) instead of the paper's plain Newmark-beta. Both are members
# of the same family; the average-acceleration rule leaves the rail's element modes undamped, and
# the raw rail acceleration peak then moves by 24 % when the rail mesh is refined (docs/model.md §8).
# With HHT the rail acceleration peak at the pad is 16.5 / 16.7 m/s^2 with 2 / 4 rail elements per
# bay (Newmark: 17.3 / 21.4) and every displacement is unchanged to 1e-5 (measured on this run).
#
# About 10 400 simulations of ~0.7-1 s: an hour or two on the 2-core local cluster.
name: paper-verification
description: >-
  Paper Section 3.1 (Fig. 9): 1 motor + 1 trailer car at 250 km/h, random pad stiffness
  N(79, 8.5) MN/m; PDEM with 400 GP points against Monte Carlo with 9 999 samples (hours).
analysis: verification
train: 1M1T
speed_kmh: 250
irregularity:
  spectrum: german-low
  seed: 2021
solver:
  dt: 1.0e-4
  scheme: hht
  hht_alpha: -0.1
output:
  decimation: 5            # 2 kHz display histories (the Monte Carlo statistics are taken at these times)
random_parameters:
  random: [k_pc]
  k_pc:
    shared: true           # one value for the whole zone
    mean: 79.0e+6          # N/m per rail seat
    std: 8.5e+6
design:
  method: gp               # Eq. 16, Y = 2; in one dimension {q * sqrt(2)}
  n: 400
  seed: 1
  probabilities: equal
mcs:
  n_samples: 9999
  seed: 2
  bins: 60
responses:
  - displacement:rail.z@x=37.5
  - acceleration:rail.z@x=37.5
pdem:
  p_target: 0.9974
points_per_task: 10
