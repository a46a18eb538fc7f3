# The paper's severity set: chamber 3, puncture diameters 0 (none), 0.51, 1.06, 1.30 and
# 2.00 mm, 50 episodes each, severity protocol (four deflation pulses) with pressure.
# Train and test splits, 70/30 stratified by diameter (35 + 15 of each).
name: severity
description: Severity. Chamber 3 with holes of 0, 0.51, 1.06, 1.30 and 2.00 mm, with pressure.
license: cc-by-4.0
select:
  protocols: [severity]
  chambers: [3]
  labels: [working, punctured]
  contact: false
  other_failed: []
  diameters_mm: [0.0, 0.51, 1.06, 1.30, 2.00]
window:
  anchor: inflate_start
  before_ms: 100
  length_ms: 1300           # 20 + 500 + 320 ms of four deflation pulses + 360 ms response, after 100 ms before_ms
splits:
  ratios: {train: 0.7, test: 0.3}
  stratify: [diameter_mm]
  seed: 0
require:
  min_episodes: 250
  min_per_class: {working: 50, punctured: 200}
parameters:
  diameters_mm: [0.0, 0.51, 1.06, 1.30, 2.00]
  alpha_reference_mm: [0.0, 2.0]   # alpha = 0 for no puncture, 1 for 2.00 mm
