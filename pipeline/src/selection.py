"""Choosing the features a model uses, and recording why.

`ttest_ranking` is the paper's: a two-sample t-test (equal variances, as MATLAB's
`ttest2`) of each feature between working and punctured training episodes, the 20 with
the largest |t| kept. It needs punctured examples, which a user deploying on a new
actuator may not have, so `working_only_selection` is offered beside it: it ranks
features by how consistent they are across working episodes (median over the scaled
median absolute deviation: a feature that barely varies while the actuator works makes
any change stand out) and drops a candidate that is almost a copy (|r| > 0.95) of one
already kept. It never sees a punctured episode.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum

import numpy as np
from scipy import stats

from punctures.errors import InvalidInput
from punctures.pipeline.features import FEATURE_NAMES


class SelectionMethod(StrEnum):
    """How features were chosen; the value is the name in configurations, cards and the
    detector keys (`autoencoder/ttest`)."""

    TTEST = "ttest"  # `ttest_ranking`, the paper's
    WORKING_ONLY = "working-only"  # `working_only_selection`


@dataclass(frozen=True)
class Selection:
    """Which features (indices into FEATURE_NAMES) a model uses, chosen how."""

    method: SelectionMethod
    indices: tuple[int, ...]
    scores: tuple[float, ...]  # the ranking score of each kept feature

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(FEATURE_NAMES[i] for i in self.indices)

    def to_dict(self) -> dict:
        return {
            "method": self.method,
            "features": list(self.names),
            "indices": list(self.indices),
            "scores": list(self.scores),
        }

    @classmethod
    def from_dict(cls, data: dict) -> Selection:
        names = tuple(data["features"])
        if data["method"] not in set(SelectionMethod):
            raise InvalidInput(
                "method",
                f"unknown selection {data['method']!r}; known: {', '.join(SelectionMethod)}",
            )
        unknown = [n for n in names if n not in FEATURE_NAMES]
        if unknown:
            raise InvalidInput(
                "features", f"unknown features {unknown}: the model is from another feature set"
            )
        return cls(
            SelectionMethod(data["method"]),
            tuple(FEATURE_NAMES.index(n) for n in names),
            tuple(data["scores"]),
        )


def ttest_ranking(features: np.ndarray, punctured: np.ndarray, k: int = 20) -> Selection:
    """The paper's ranking: |t| of working against punctured, top k."""
    punctured = np.asarray(punctured, dtype=bool)
    if punctured.all() or not punctured.any():
        raise InvalidInput(
            "training split", "the t-test ranking needs both working and punctured episodes"
        )
    with np.errstate(invalid="ignore", divide="ignore"):
        t = stats.ttest_ind(features[~punctured], features[punctured], equal_var=True).statistic
    t = np.nan_to_num(np.abs(t), nan=0.0)
    order = np.argsort(-t, kind="stable")[:k]
    return Selection(
        SelectionMethod.TTEST, tuple(int(i) for i in order), tuple(float(t[i]) for i in order)
    )


def working_only_selection(features: np.ndarray, k: int = 20, max_corr: float = 0.95) -> Selection:
    """Consistency ranking with redundancy pruning, from working episodes only."""
    median = np.median(features, axis=0)
    mad = 1.4826 * np.median(np.abs(features - median), axis=0)
    with np.errstate(divide="ignore", invalid="ignore"):
        score = np.abs(median) / mad
    score = np.where(np.isfinite(score) & (mad > 0), score, 0.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = np.nan_to_num(np.corrcoef(features, rowvar=False))
    kept: list[int] = []
    for i in np.argsort(-score, kind="stable"):
        if score[i] <= 0:
            break
        if all(abs(corr[i, j]) <= max_corr for j in kept):
            kept.append(int(i))
        if len(kept) == k:
            break
    return Selection(
        SelectionMethod.WORKING_ONLY, tuple(kept), tuple(float(score[i]) for i in kept)
    )
