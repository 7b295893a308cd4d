# The paper's case study (Mao et al. 2021, Section 3.3, Figs. 12-14): the probability density of
# the car body, rail, ballast and subgrade responses when four parameter types are random at once.
#
# - train: 8 cars, MTTMMTTM (4 motor + 4 trailer), 250 km/h, the irregularity sample of the other
#   paper studies;
# - random: k_pc, c_pc, k_b, k_s (Eq. 26), one variable per 15 m section (N = 4, s = 16), normal,
#   correlated within a type by Eq. 11 with R_max = 0.6, R_min = 0 (off-diagonals 0.45, 0.30, 0.15),
#   independent between types. Table 2 as reconstructed in parameters.md §1.7: mean = mid-range,
#   std = range/6 (k_pc 78.5 / 8.5 MN/m, c_pc 50.5 / 5.5 kN s/m, k_b 192.5 / 9.17 MN/m,
#   k_s 86.5 / 15.5 MN/m); c_b and c_s stay at their Table-1 mid values;
# - points: the GP set of Eq. 16 (Y = 2), the paper's method, equal probabilities. The paper gives
#   no count. The GP set is nested (its first n points are the n-point set), so this one study of
#   800 points also holds the 100-, 200- and 400-point studies; scripts/paper_reproduction.py
#   reports how the 99.74 % bounds change from one size to the next;
# - p_target = 0.9974 (Eq. 31);
# - responses at the leading motor car's body centre and at the pad nearest x = 37.5 m.
#
# Integrator: HHT-alpha (alpha = -0.1), see paper-verification.yaml (the rail acceleration).
# About 800 runs of the 8-car train (4-7 s each): an hour or more on the 2-core local cluster.
name: paper-case-study
description: >-
  Paper Section 3.3 (Figs. 12-14): 8-car train at 250 km/h, random k_pc, c_pc, k_b, k_s (4 sections,
  Eq. 11 correlation R_max 0.6, R_min 0), 800 GP points, PDEM with 99.74 % bounds (an hour or more).
analysis: pdem
train: MTTMMTTM
track:
  # The car body's peak depends on how long it has run on the irregular track before the zone
  # (it starts from static equilibrium, not from its stationary random motion): at the means, car 1's
  # peak displacement over its zone passage is 9.77, 10.37, 10.81, 11.08, 11.17, 11.13 mm with 30, 60,
  # 120, 240, 480, 960 m before the zone. 240 m is the shortest of these whose peaks change <= 2 % with
  # one four times longer (docs/model.md section 7).
  start_before_zone: 240.0
speed_kmh: 250
irregularity:
  spectrum: german-low
  seed: 2021
solver:
  dt: 1.0e-4
  scheme: hht
  hht_alpha: -0.1
output:
  decimation: 5            # 2 kHz display histories and PDEM outputs; the GDEE runs at every step
random_parameters:
  random: [k_pc, c_pc, k_b, k_s]
  k_pc: {mean: 78.5e+6, std: 8.5e+6, r_max: 0.6, r_min: 0.0}        # N/m per rail seat
  c_pc: {mean: 50.5e+3, std: 5.5e+3, r_max: 0.6, r_min: 0.0}        # N s/m per rail seat
  k_b: {mean: 192.5e+6, std: 9.1666667e+6, r_max: 0.6, r_min: 0.0}     # N/m per sleeper
  k_s: {mean: 86.5e+6, std: 15.5e+6, r_max: 0.6, r_min: 0.0}        # N/m per sleeper
design:
  method: gp
  n: 800
  seed: 1
  probabilities: equal
responses:
  - displacement:car1.body.z
  - acceleration:car1.body.z
  - displacement:rail.z@x=37.5
  - acceleration:rail.z@x=37.5
  - displacement:ballast.z@x=37.5
  - acceleration:ballast.z@x=37.5
  - displacement:subgrade.z@x=37.5
  - acceleration:subgrade.z@x=37.5
pdem:
  p_target: 0.9974
points_per_task: 4
