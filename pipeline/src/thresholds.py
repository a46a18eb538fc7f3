"""Turning anomaly scores into decisions: the paper's rule and a deployable one.

- `paper`: as the paper states it, an episode is punctured when its score is at or above
  `thresh` times the mean score of the batch being evaluated (0.4 for Datasets 1 and 2,
  1.6 for Dataset 3). It needs the whole test batch, and its result depends on the mix
  of working and punctured episodes in it, so it cannot run on a robot. It is defined
  for non-negative scores (the autoencoder's reconstruction error); the one-class SVM
  and the isolation forest keep their own decision boundary, as the paper used them.
  `thresh` belongs to the evaluation set-up (`evaluation.EvaluationTarget`: a recipe's
  `parameters.paper_thresh`, or given with the split), never to a dataset's name.
- `deployable`: a fixed threshold set from training data alone: the `quantile` of
  out-of-fold scores of the working training episodes (each scored by a model that did
  not see it, so the threshold reflects unseen working episodes).
"""

from __future__ import annotations

from enum import StrEnum

import numpy as np

# the paper's untuned multiplier (Datasets 1 and 2); a split that names none gets it
DEFAULT_PAPER_THRESH = 0.4


class Rule(StrEnum):
    """A threshold rule; the value is the name in results, metrics.json and score tables."""

    PAPER = "paper"
    DEPLOYABLE = "deployable"
    # the paper's rule at the untuned multiplier, beside a split's own (Dataset 3's 1.6)
    PAPER_AT_DEFAULT_THRESH = f"paper-{DEFAULT_PAPER_THRESH:g}"


def batch_relative_threshold(scores: np.ndarray, thresh: float) -> float:
    """The paper's rule: punctured when score >= thresh * mean(score over the batch)."""
    return thresh * float(np.mean(scores))


def deployable_threshold(out_of_fold_scores: np.ndarray, quantile: float) -> float:
    return float(np.quantile(out_of_fold_scores, quantile))
