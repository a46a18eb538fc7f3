"""Scoring episodes with trained models: the per-episode path of an online diagnosis.

`score_episodes` runs the whole chain for a handful of episodes straight from a rig
(filter, segment, the sixty features, the response ratios, every detector, severity),
with no disk and no batch statistics, so it can run on a robot after each sweep.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from punctures.pipeline.episodes import EpisodeSet
from punctures.pipeline.model_store import ModelSet
from punctures.pipeline.training import deployable_thresholds, feature_views


@dataclass(frozen=True)
class EpisodeScores:
    """Per detector key: anomaly scores and deployable thresholds; severity predictions
    or None."""

    scores: dict[str, np.ndarray]
    thresholds: dict[str, float]
    severity: np.ndarray | None

    def punctured(self, key: str) -> np.ndarray:
        return self.scores[key] >= self.thresholds[key]


def score_episodes(models: ModelSet, episodes: EpisodeSet) -> EpisodeScores:
    views = feature_views(episodes, models.config)
    scores = {t.key: t.detector.anomaly_score(t.inputs(views)) for t in models.detectors}
    thresholds = deployable_thresholds(models.detectors)
    severity = models.severity.predict(views.paper60) if models.severity is not None else None
    return EpisodeScores(scores, thresholds, severity)
