# Dataset 3 of the paper: tip contact. Chamber 3 only, the tip resting on a fixed
# object; 103 episodes (53 working, 50 punctured). Test only.
name: dataset3
description: Tip contact. Chamber 3 perturbed with the tip resting on a fixed object.
license: cc-by-4.0
select:
  protocols: [localisation]
  chambers: [3]
  labels: [working, punctured]
  contact: true
  other_failed: []
window:
  anchor: inflate_start
  before_ms: 100
  length_ms: 1000
splits:
  ratios: {test: 1.0}
  stratify: [chamber, label]
  seed: 0
require:
  min_episodes: 103
  min_per_class: {working: 53, punctured: 50}
parameters:
  paper_thresh: 1.6         # the paper's tuned threshold for tip contact
