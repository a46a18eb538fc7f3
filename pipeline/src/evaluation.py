"""Scoring trained models on dataset splits: detection metrics and severity error."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from sklearn import metrics  # type: ignore[import-untyped]  # scikit-learn ships no hints

from punctures.pipeline.episodes import EpisodeSet
from punctures.pipeline.severity import SeverityModel
from punctures.pipeline.thresholds import (
    DEFAULT_PAPER_THRESH,
    batch_relative_threshold,
    paper_thresh_for,
)
from punctures.pipeline.training import TrainConfig, TrainedDetector, feature_views, paper_features


@dataclass
class DetectionResult:
    """One detector, one dataset, one threshold rule."""

    key: str
    dataset: str
    rule: str  # "paper" or "deployable"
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

    def summary(self) -> dict:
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
    paper_thresh: dict[str, float] | None = None,
) -> list[DetectionResult]:
    """Every detector on every dataset, by both threshold rules where they apply.

    `paper_thresh` gives the paper rule's `thresh` per dataset (a recipe's
    `parameters.paper_thresh`); by default it follows the dataset's name.
    """
    out: list[DetectionResult] = []
    for name, episodes in datasets.items():
        views = feature_views(episodes, config)
        for t in trained:
            scores = t.detector.anomaly_score(t.inputs(views))
            common = {
                "key": t.key,
                "dataset": name,
                "labels": episodes.is_punctured,
                "scores": scores,
                "chamber": episodes.chamber,
                "episode_id": episodes.episode_id,
            }
            for rule, detail, threshold in _rules(
                t, scores, (paper_thresh or {}).get(name, paper_thresh_for(name))
            ):
                out.append(
                    DetectionResult(
                        rule=rule,
                        rule_detail=detail,
                        threshold=threshold,
                        predicted=scores >= threshold,
                        **common,
                    )
                )
    return out


def _rules(t: TrainedDetector, scores: np.ndarray, thresh: float) -> list[tuple[str, str, float]]:
    """(rule, description, score threshold) of each rule that applies to a detector."""
    rules = []
    if t.detector.own_boundary:
        rules.append(("paper", "own decision boundary", t.detector.anomaly_threshold()))
    elif t.feature_set == "paper60":
        rules.append(
            ("paper", f"{thresh:g} x batch mean", batch_relative_threshold(scores, thresh))
        )
        if thresh != DEFAULT_PAPER_THRESH:  # Dataset 3: also the untuned 0.4
            rules.append(
                (
                    f"paper-{DEFAULT_PAPER_THRESH:g}",
                    f"{DEFAULT_PAPER_THRESH:g} x batch mean",
                    batch_relative_threshold(scores, DEFAULT_PAPER_THRESH),
                )
            )
    rules.append(("deployable", f"fixed {t.threshold:.4g} (training data)", float(t.threshold)))
    return rules


@dataclass
class SeverityResult:
    dataset: str
    episode_id: np.ndarray
    diameter_mm: np.ndarray
    alpha: np.ndarray  # labels from pressure
    predicted: np.ndarray  # from the IMU
    features: np.ndarray = field(repr=False)  # the model's standardised inputs, for the PCA figure

    def summary(self) -> dict:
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
