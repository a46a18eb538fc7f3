# Dataset 1 of the paper (section III-C): single-chamber punctures, chambers 1-7, each
# working and punctured, about 100 episodes per chamber and case: 1388 (682 working,
# 706 punctured) from the built-in plan `paper-dataset1`. Train and test splits; the
# paper gives no ratio, 70/30 stratified by chamber and label is ours.
name: dataset1
description: Single chamber. Chambers 1-7 perturbed, each working and punctured, tip free.
license: cc-by-4.0
select:
  protocols: [localisation]
  chambers: [1, 2, 3, 4, 5, 6, 7]
  labels: [working, punctured]
  contact: false
  other_failed: []          # only the chamber under test may be punctured
window:
  anchor: inflate_start     # the executed inlet opening of the chamber under test
  before_ms: 100
  length_ms: 1000           # 20 ms inflate + 500 ms delay + 20 ms deflate + 360 ms response, after 100 ms before_ms
splits:
  ratios: {train: 0.7, test: 0.3}
  stratify: [chamber, label]
  seed: 0
require:
  min_episodes: 1388
  min_per_class: {working: 682, punctured: 706}
parameters:
  paper_thresh: 0.4         # the paper's reconstruction-error threshold for this set
