"""Turning anomaly scores into decisions: the paper's rule and a deployable one.

- `paper`: as the paper states it, an episode is punctured when its score is at or above
  `thresh` times the mean score of the batch being evaluated (0.4 for Datasets 1 and 2,
  1.6 for Dataset 3). It needs the whole test batch, and its result depends on the mix
  of working and punctured episodes in it, so it cannot run on a robot. It is defined
  for non-negative scores (the autoencoder's reconstruction error); the one-class SVM
  and the isolation forest keep their own decision boundary, as the paper used them.
- `deployable`: a fixed threshold set from training data alone: the `quantile` of
  out-of-fold scores of the working training episodes (each scored by a model that did
  not see it, so the threshold reflects unseen working episodes).
"""

from __future__ import annotations

import numpy as np

PAPER_THRESH = {"dataset1": 0.4, "dataset2": 0.4, "dataset3": 1.6}
DEFAULT_PAPER_THRESH = 0.4
RULES = ("paper", "deployable")


def paper_thresh_for(dataset_name: str) -> float:
    """The paper's `thresh` for a dataset name such as `dataset3` or `dataset3@1.0.0`."""
    base = dataset_name.split("@", 1)[0].split(":", 1)[0]
    return PAPER_THRESH.get(base, DEFAULT_PAPER_THRESH)


def batch_relative_threshold(scores: np.ndarray, thresh: float) -> float:
    """The paper's rule: punctured when score >= thresh * mean(score over the batch)."""
    return thresh * float(np.mean(scores))


def deployable_threshold(out_of_fold_scores: np.ndarray, quantile: float) -> float:
    return float(np.quantile(out_of_fold_scores, quantile))
