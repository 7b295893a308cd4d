# The paper's one-at-a-time sensitivity study (Mao et al. 2021, Section 3.2, Figs. 10-11).
#
# - train: 8 cars, 4 motor + 4 trailer with a motor car at each end (MTTMMTTM, CRH3 presets,
#   parameters.md §0 and §2.5), 250 km/h, the irregularity sample of the other paper studies;
# - factors: the six parameter types k_pc, c_pc, k_b, c_b, k_s, c_s; each range of Table 1
#   (parameters.md §1.7: k_pc 53-104 MN/m, c_pc 34-67 kN s/m, k_b 165-220 MN/m, c_b 70-94 kN s/m,
#   k_s 40-133 MN/m, c_s 16-53 kN s/m; the damping ranges are reconstructions) split into 13
#   levels S1...S13, the other five held at S7 (the mid-range), applied to all 4 sections of the
#   random zone: 6 x 13 = 78 deterministic runs;
# - responses: the rail displacement at the pad (Fig. 10) and the accelerations of the car body,
#   the rail, the ballast and the subgrade (Fig. 11), at the pad nearest x = 37.5 m; the car body
#   is the leading motor car's;
# - Delta of Eq. 25 over the whole run (the paper's definition). scripts/paper_reproduction.py
#   also gives the car body's Delta over the time its own wheels are on the random zone.
#
# Integrator: HHT-alpha (alpha = -0.1), see paper-verification.yaml (the rail acceleration).
name: paper-sensitivity
description: >-
  Paper Section 3.2 (Figs. 10-11): 78 one-at-a-time cases (6 parameters x 13 levels of Table 1),
  8-car train at 250 km/h; rail displacement and car body, rail, ballast and subgrade accelerations.
analysis: sensitivity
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
  decimation: 1            # every step stored: the peaks of Eq. 25 are not blurred by sampling
                           # (Delta of c_b and c_s is expected below 0.05 %)
sensitivity:
  factors: [k_pc, c_pc, k_b, c_b, k_s, c_s]
  n_levels: 13
responses:
  - displacement:rail.z@x=37.5
  - acceleration:car1.body.z
  - acceleration:rail.z@x=37.5
  - acceleration:ballast.z@x=37.5
  - acceleration:subgrade.z@x=37.5
  - displacement:car1.body.z
