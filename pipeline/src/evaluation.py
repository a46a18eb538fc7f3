"""Scoring trained models on dataset splits: detection metrics and severity error.

What to evaluate on is an `EvaluationTarget`: a split reference and, for the paper's
batch-relative rule, its multiplier `thresh`. The multiplier is part of the evaluation
set-up, given with the split (`punctures evaluate --on dataset3@1.0.0=1.6`) or taken
from the dataset's recipe (`parameters.paper_thresh`: the built-in recipes carry the
paper's, which `reproduce` uses), else the paper's untuned 0.4; never guessed from a
dataset's name.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from sklearn import metrics

from punctures.errors import InvalidInput
from punctures.pipeline.episodes import EpisodeSet
from punctures.pipeline.kinds import FeatureSet
from punctures.pipeline.severity import SeverityModel
from punctures.pipeline.thresholds import DEFAULT_PAPER_THRESH, Rule, batch_relative_threshold
from punctures.pipeline.training import TrainConfig, TrainedDetector, feature_views, paper_features
from punctures.progress import ProgressLike, as_progress


@dataclass(frozen=True)
class EvaluationTarget:
    """One split to evaluate on and the paper rule's multiplier for it.

    `ref` is `NAME@VERSION[:split]` (test split by default). `paper_thresh` None means:
    the recipe's `parameters.paper_thresh` if it has one, else `DEFAULT_PAPER_THRESH`.
    """

    ref: str
    paper_thresh: float | None = None

    def __post_init__(self) -> None:
        t = self.paper_thresh
        if t is not None and not (isinstance(t, (int, float)) and math.isfinite(t) and t > 0):
            raise InvalidInput(self.ref, f"paper threshold {t!r} is not a positive number")

    @classmethod
    def parse(cls, text: str) -> EvaluationTarget:
        """`dataset3@1.0.0`, `dataset3@1.0.0:test` or, with the multiplier, `...=1.6`."""
        ref, sep, value = text.partition("=")
        if not sep:
            return cls(text)
        try:
            thresh = float(value)
        except ValueError:
            raise InvalidInput(
                text, f"{value!r} after '=' is not a number (the paper rule's multiplier)"
            ) from None
        return cls(ref, thresh)

    def resolved_thresh(self, recipe: Any) -> float:
        """The multiplier: this target's, else the recipe's `parameters.paper_thresh`,
        else the paper's untuned default."""
        if self.paper_thresh is not None:
            return float(self.paper_thresh)
        parameters = recipe.get("parameters") if isinstance(recipe, Mapping) else None
        value = parameters.get("paper_thresh") if isinstance(parameters, Mapping) else None
        if value is None:
            return DEFAULT_PAPER_THRESH
        try:
            return float(value)
        except (TypeError, ValueError):
            raise InvalidInput(
                self.ref, f"the recipe's parameters.paper_thresh {value!r} is not a number"
            ) from None


@dataclass
class DetectionResult:
    """One detector, one dataset, one threshold rule."""

    key: str
    dataset: str
    rule: Rule
    rule_detail: str  # e.g. "0.4 x batch mean", "own boundary", "fixed 3.21"
    threshold: float  # the score at and above which an episode is called punctured
    labels: np.ndarray  # true: punctured
    scores: np.ndarray
    predicted: np.ndarray
    chamber: np.ndarray
    episode_id: np.ndarray

    @property
    def accuracy(self) -> float:
        return float(metrics.accuracy_score(self.labels, self.predicted))

    def summary(self) -> dict[str, Any]:
        y, p = self.labels, self.predicted
        both = len(np.unique(y)) == 2
        cm = metrics.confusion_matrix(y, p, labels=[False, True])
        per_chamber = {
            int(c): float(metrics.accuracy_score(y[self.chamber == c], p[self.chamber == c]))
            for c in np.unique(self.chamber)
        }
        return {
            "detector": self.key,
            "dataset": self.dataset,
            "rule": self.rule,
            "rule_detail": self.rule_detail,
            "episodes": len(y),
            "accuracy": self.accuracy,
            "precision": float(metrics.precision_score(y, p, zero_division=0)),
            "recall": float(metrics.recall_score(y, p, zero_division=0)),
            "f1": float(metrics.f1_score(y, p, zero_division=0)),
            "roc_auc": float(metrics.roc_auc_score(y, self.scores)) if both else None,
            "confusion": {
                "tn": int(cm[0, 0]),
                "fp": int(cm[0, 1]),
                "fn": int(cm[1, 0]),
                "tp": int(cm[1, 1]),
            },
            "accuracy_per_chamber": per_chamber,
            "mean_score_working": float(self.scores[~y].mean()) if (~y).any() else None,
            "mean_score_punctured": float(self.scores[y].mean()) if y.any() else None,
        }


def evaluate_detectors(
    trained: list[TrainedDetector],
    datasets: dict[str, EpisodeSet],
    config: TrainConfig,
    paper_thresh: Mapping[str, float] | None = None,
    progress: ProgressLike = None,
) -> list[DetectionResult]:
    """Every detector on every dataset, by both threshold rules where they apply.

    `paper_thresh` gives the paper rule's `thresh` per dataset (see `EvaluationTarget`);
    a dataset it does not name gets `DEFAULT_PAPER_THRESH`. `progress` counts the
    (dataset, detector) scorings.
    """
    out: list[DetectionResult] = []
    bar = as_progress(progress).task("scored", len(datasets) * len(trained), "detectors")
    for name, episodes in datasets.items():
        views = feature_views(episodes, config)
        thresh = (paper_thresh or {}).get(name, DEFAULT_PAPER_THRESH)
        for t in trained:
            scores = t.detector.anomaly_score(t.inputs(views))
            for rule, detail, threshold in _rules(t, scores, thresh):
                out.append(
                    DetectionResult(
                        key=t.key,
                        dataset=name,
                        rule=rule,
                        rule_detail=detail,
                        threshold=threshold,
                        labels=episodes.is_punctured,
                        scores=scores,
                        predicted=scores >= threshold,
                        chamber=episodes.chamber,
                        episode_id=episodes.episode_id,
                    )
                )
            bar.advance()
    bar.close()
    return out


def _rules(t: TrainedDetector, scores: np.ndarray, thresh: float) -> list[tuple[Rule, str, float]]:
    """(rule, description, score threshold) of each rule that applies to a detector."""
    rules = []
    if t.detector.own_boundary:
        rules.append((Rule.PAPER, "own decision boundary", t.detector.anomaly_threshold()))
    elif t.feature_set == FeatureSet.PAPER60:
        rules.append(
            (Rule.PAPER, f"{thresh:g} x batch mean", batch_relative_threshold(scores, thresh))
        )
        if thresh != DEFAULT_PAPER_THRESH:  # Dataset 3: also the untuned 0.4
            rules.append(
                (
                    Rule.PAPER_AT_DEFAULT_THRESH,
                    f"{DEFAULT_PAPER_THRESH:g} x batch mean",
                    batch_relative_threshold(scores, DEFAULT_PAPER_THRESH),
                )
            )
    if t.threshold is not None:
        rules.append((Rule.DEPLOYABLE, f"fixed {t.threshold:.4g} (training data)", t.threshold))
    return rules


@dataclass
class SeverityResult:
    dataset: str
    episode_id: np.ndarray
    diameter_mm: np.ndarray
    alpha: np.ndarray  # labels from pressure
    predicted: np.ndarray  # from the IMU
    features: np.ndarray = field(repr=False)  # the model's standardised inputs, for the PCA figure

    def summary(self) -> dict[str, Any]:
        per_d = {
            f"{d:g}": {
                "alpha_mean": float(self.alpha[self.diameter_mm == d].mean()),
                "predicted_mean": float(self.predicted[self.diameter_mm == d].mean()),
            }
            for d in np.unique(self.diameter_mm)
        }
        return {
            "dataset": self.dataset,
            "episodes": len(self.alpha),
            "mse": float(np.mean((self.predicted - self.alpha) ** 2)),
            "per_diameter": per_d,
        }


def evaluate_severity(
    model: SeverityModel, episodes: EpisodeSet, config: TrainConfig, name: str
) -> SeverityResult:
    features = paper_features(episodes, config)
    z = (features[:, list(model.selection.indices)] - model.mean_) / model.scale_
    return SeverityResult(
        name,
        episodes.episode_id,
        episodes.diameter_mm,
        model.labels(episodes),
        model.predict(features),
        z,
    )
