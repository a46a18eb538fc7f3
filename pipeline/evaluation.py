"""Scoring trained models on dataset splits: detection metrics and severity error."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from sklearn import metrics

from punctures.pipeline.episodes import EpisodeSet
from punctures.pipeline.response import response_ratios
from punctures.pipeline.severity import SeverityModel
from punctures.pipeline.thresholds import batch_relative, fixed, paper_thresh_for
from punctures.pipeline.training import TrainConfig, TrainedDetector, paper_features


@dataclass
class DetectionResult:
    """One detector, one dataset, one threshold rule."""

    key: str
    dataset: str
    rule: str  # "paper" or "deployable"
    rule_detail: str  # e.g. "0.4 x batch mean", "own boundary", "fixed 3.21"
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
    trained: list[TrainedDetector], datasets: dict[str, EpisodeSet], config: TrainConfig
) -> list[DetectionResult]:
    """Every detector on every dataset, by both threshold rules where they apply."""
    out: list[DetectionResult] = []
    for name, episodes in datasets.items():
        paper60 = paper_features(episodes, config)
        response = response_ratios(episodes, config.preparation)
        for t in trained:
            scores = t.detector.decision_function(t.inputs(paper60, response))
            common = {
                "key": t.key,
                "dataset": name,
                "labels": episodes.is_punctured,
                "scores": scores,
                "chamber": episodes.chamber,
                "episode_id": episodes.episode_id,
            }
            boundary = getattr(t.detector, "boundary_", None)
            if boundary is not None:
                out.append(
                    DetectionResult(
                        rule="paper",
                        rule_detail="own decision boundary",
                        predicted=fixed(scores, boundary),
                        **common,
                    )
                )
            elif t.feature_set == "paper60":
                thresh = paper_thresh_for(name)
                out.append(
                    DetectionResult(
                        rule="paper",
                        rule_detail=f"{thresh:g} x batch mean",
                        predicted=batch_relative(scores, thresh),
                        **common,
                    )
                )
            out.append(
                DetectionResult(
                    rule="deployable",
                    rule_detail=f"fixed {t.threshold:.4g} (training data)",
                    predicted=fixed(scores, t.threshold),
                    **common,
                )
            )
    return out


@dataclass
class SeverityResult:
    dataset: str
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
        name, episodes.diameter_mm, model.labels(episodes), model.predict(features), z
    )
