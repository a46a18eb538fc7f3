# Dataset 2 of the paper: multi-chamber failure. Chamber 4 perturbed while chambers 3
# and 5 are punctured; 99 episodes (49 with chamber 4 working, 50 punctured). Test only.
name: dataset2
description: Multi-chamber failure. Chamber 4 perturbed while chambers 3 and 5 are punctured.
license: cc-by-4.0
select:
  protocols: [localisation]
  chambers: [4]
  labels: [working, punctured]
  contact: false
  other_failed: [3, 5]
window:
  anchor: inflate_start
  before_ms: 100
  length_ms: 1000
splits:
  ratios: {test: 1.0}
  stratify: [chamber, label]
  seed: 0
require:
  min_episodes: 99
  min_per_class: {working: 49, punctured: 50}
parameters:
  paper_thresh: 0.4
