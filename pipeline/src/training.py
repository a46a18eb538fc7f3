"""Training: features of the Dataset 1 training split, selections, detectors, thresholds.

Detectors are fitted on the working episodes of the training split only. For each
feature selection (the paper's t-test ranking and the working-only one) each detector
on the sixty features is trained once; the response-ratio and innovation-ratio
detectors use their own features (each detector class declares the features it reads,
`Detector.feature_set`; `OWN_FEATURES` names each set's columns).
The deployable threshold of every detector is the `quantile` of out-of-fold
scores of the working training episodes (`folds`-fold, stratified by chamber). Each
detector knows its features' names (`feature_names_in_`) and comes with the training
split's metrics at that threshold (`TRAINING_METRICS`), which its model card shows.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np
from sklearn.model_selection import StratifiedKFold

from punctures.errors import InvalidInput
from punctures.pipeline.detectors import Detector, DetectorKind, detector_class
from punctures.pipeline.episodes import EpisodeSet
from punctures.pipeline.features import FEATURE_NAMES, FeatureConventions, extract
from punctures.pipeline.innovation import INNOVATION_FEATURE_NAMES, innovation_ratios
from punctures.pipeline.kinds import FeatureSet
from punctures.pipeline.response import RESPONSE_FEATURE_NAMES, response_ratios
from punctures.pipeline.selection import (
    Selection,
    SelectionMethod,
    ttest_ranking,
    working_only_selection,
)
from punctures.pipeline.signals import Preparation, lowpass, segments
from punctures.pipeline.thresholds import deployable_threshold
from punctures.progress import ProgressLike, as_progress
from punctures.validate import check_int, check_range

PAPER_DETECTORS = (DetectorKind.OCSVM, DetectorKind.IFOREST, DetectorKind.AUTOENCODER)
# the detectors beyond the paper, each on its own features
OWN_FEATURE_DETECTORS = (DetectorKind.RESPONSE_RATIO, DetectorKind.INNOVATION_RATIO)
# the columns of every feature set a detector reads whole (no selection)
OWN_FEATURES: dict[FeatureSet, tuple[str, ...]] = {
    FeatureSet.RESPONSE: RESPONSE_FEATURE_NAMES,
    FeatureSet.INNOVATION: INNOVATION_FEATURE_NAMES,
}
SELECTIONS = tuple(SelectionMethod)
# what `TrainedDetector.metrics` holds, at the deployable threshold, on the training split
TRAINING_METRICS = {
    "false_alarm_rate_out_of_fold": "working training episodes at or above the threshold, "
    "each scored by a model fitted without it",
    "detection_rate_training_punctured": "punctured training episodes at or above the "
    "threshold (never fitted on, but the t-test selection saw them)",
}


def detector_key(detector: str, selection: str) -> str:
    """The key of a detector trained on the features of one selection: `autoencoder/ttest`
    (a detector on its own features, as the response ratio, is keyed by its kind alone)."""
    return f"{detector}/{selection}"


@dataclass(frozen=True)
class TrainConfig:
    """Everything that shapes the trained models; recorded in their cards."""

    preparation: Preparation = field(default_factory=Preparation)
    conventions: FeatureConventions = field(default_factory=FeatureConventions)
    n_features: int = 20
    detectors: tuple[str, ...] = (*PAPER_DETECTORS, *OWN_FEATURE_DETECTORS)
    selections: tuple[str, ...] = SELECTIONS
    folds: int = 5
    quantile: float = 0.99
    seed: int = 0
    # False: no deployable threshold, so none of the `folds` out-of-fold fits. For
    # studies that read only the paper's rule (the calibration's every evaluation);
    # such models have no threshold a diagnosis could use and cannot be saved.
    deployable: bool = True

    def __post_init__(self) -> None:
        check_int("n_features", self.n_features, 1, len(FEATURE_NAMES))
        check_int("folds", self.folds, 2, 100)
        check_range("quantile", self.quantile, 0.0, 1.0, low_inclusive=False)
        check_int("seed", self.seed, 0, 2**32 - 1)
        if not isinstance(self.deployable, bool):
            raise InvalidInput("deployable", f"expected true or false, got {self.deployable!r}")
        if not self.detectors:
            raise InvalidInput("detectors", "none given; name at least one detector kind")
        if not self.selections:
            raise InvalidInput("selections", f"none given; known: {', '.join(SELECTIONS)}")
        for name in self.detectors:
            detector_class(name, "detectors")  # an unknown one is refused here
        for name in self.selections:
            if name not in SELECTIONS:
                raise InvalidInput(
                    "selections", f"unknown selection {name!r}; known: {', '.join(SELECTIONS)}"
                )

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


@dataclass
class TrainedDetector:
    """A fitted detector, the features it reads and its deployable threshold."""

    key: str  # "autoencoder/ttest", "response-ratio"
    detector: Detector
    feature_set: FeatureSet  # PAPER60 with `selection`; the detector class's
    selection: Selection | None
    threshold: float | None  # the deployable rule's threshold (None: `TrainConfig.deployable` off)
    metrics: dict[str, float | None] = field(default_factory=dict)  # TRAINING_METRICS

    def inputs(self, views: FeatureViews) -> np.ndarray:
        if self.feature_set != FeatureSet.PAPER60:
            return views.own(self.feature_set)
        assert self.selection is not None
        return views.paper60[:, list(self.selection.indices)]

    @property
    def feature_names(self) -> tuple[str, ...]:
        """The columns it reads: its selection's, or its whole feature set's."""
        return self.selection.names if self.selection else OWN_FEATURES[self.feature_set]


def deployable_thresholds(detectors: list[TrainedDetector]) -> dict[str, float]:
    """Each detector's deployable threshold by key: what a diagnosis and a saved models
    folder need, so detectors trained without one (`TrainConfig.deployable` off) are refused."""
    out: dict[str, float] = {}
    for t in detectors:
        if t.threshold is None:
            raise InvalidInput(
                t.key,
                "was trained without a deployable threshold (deployable: false); "
                "train with deployable: true to save or diagnose with it",
            )
        out[t.key] = t.threshold
    return out


@dataclass(frozen=True)
class FeatureViews:
    """Every feature set of some episodes, from one pass of the low-pass filter."""

    paper60: np.ndarray  # (N, 60), FEATURE_NAMES
    response: np.ndarray  # (N, 2), RESPONSE_FEATURE_NAMES
    innovation: np.ndarray  # (N, 1), INNOVATION_FEATURE_NAMES

    def own(self, feature_set: FeatureSet) -> np.ndarray:
        """The columns of a feature set read whole (`OWN_FEATURES`)."""
        if feature_set == FeatureSet.RESPONSE:
            return self.response
        if feature_set == FeatureSet.INNOVATION:
            return self.innovation
        raise InvalidInput(
            "feature set", f"{feature_set!r} is not read whole; it needs a selection"
        )


def feature_views(episodes: EpisodeSet, config: TrainConfig) -> FeatureViews:
    filtered = lowpass(episodes, config.preparation)
    seg, mask = segments(episodes, config.preparation, filtered)
    return FeatureViews(
        extract(seg, mask, config.conventions),
        response_ratios(episodes, config.preparation, filtered=filtered),
        innovation_ratios(episodes, config.preparation, filtered=filtered),
    )


def paper_features(episodes: EpisodeSet, config: TrainConfig) -> np.ndarray:
    """The sixty features alone (the severity model and the t-test ranking use them)."""
    seg, mask = segments(episodes, config.preparation)
    return extract(seg, mask, config.conventions)


def make_detector(name: str, seed: int) -> Detector:
    """A detector of kind `name` with its defaults, seeded where it draws random numbers
    (scikit-learn's convention: a `random_state` parameter)."""
    detector = detector_class(name)()
    if "random_state" in detector.get_params():
        detector.set_params(random_state=seed)
    return detector


def _fit_with_threshold(
    name: str,
    X: np.ndarray,
    chambers: np.ndarray,
    config: TrainConfig,
    names: tuple[str, ...],
    punctured: np.ndarray,
) -> tuple[Detector, float | None, dict[str, float | None]]:
    """Fit on working `X` (columns `names`); the deployable threshold from out-of-fold
    scores; the training metrics at it (`punctured`: the punctured episodes' features)."""
    if not config.deployable:
        detector = make_detector(name, config.seed)
        return detector.fit(X, np.zeros(len(X), bool), feature_names=names), None, {}
    folds = StratifiedKFold(n_splits=config.folds, shuffle=True, random_state=config.seed)
    oof = np.empty(len(X))
    for fit_idx, held_idx in folds.split(X, chambers):
        oof[held_idx] = (
            make_detector(name, config.seed)
            .fit(X[fit_idx], np.zeros(len(fit_idx), bool))
            .anomaly_score(X[held_idx])
        )
    detector = make_detector(name, config.seed).fit(X, np.zeros(len(X), bool), feature_names=names)
    threshold = deployable_threshold(oof, config.quantile)
    detected = detector.anomaly_score(punctured) >= threshold if len(punctured) else None
    metrics = {
        "false_alarm_rate_out_of_fold": float(np.mean(oof >= threshold)),
        "detection_rate_training_punctured": None if detected is None else float(detected.mean()),
    }
    return detector, threshold, metrics


def train_detectors(
    train: EpisodeSet, config: TrainConfig, progress: ProgressLike = None
) -> list[TrainedDetector]:
    """Fit every configured detector on the working episodes of `train`; `progress`
    counts the fits (`punctures.progress`)."""
    working = ~train.is_punctured
    if working.sum() < 2 * config.folds:
        raise InvalidInput(
            train.name or "training split",
            f"needs at least {2 * config.folds} working episodes, has {int(working.sum())}",
        )
    views = feature_views(train, config)
    features = views.paper60
    selections: dict[str, Selection] = {}
    for name in config.selections:
        if name == SelectionMethod.TTEST:
            selections[name] = ttest_ranking(features, train.is_punctured, config.n_features)
        else:
            selections[name] = working_only_selection(features[working], config.n_features)
    chambers = train.chamber[working]
    out: list[TrainedDetector] = []
    fits = sum(
        1 if detector_class(n).feature_set != FeatureSet.PAPER60 else len(selections)
        for n in config.detectors
    )
    with as_progress(progress).task("trained", fits, "detectors") as bar:
        for name in config.detectors:
            own = detector_class(name).feature_set
            if own != FeatureSet.PAPER60:
                data = views.own(own)
                X, P = data[working], data[~working]
                fit = _fit_with_threshold(name, X, chambers, config, OWN_FEATURES[own], P)
                det, thr, metrics = fit
                out.append(TrainedDetector(name, det, own, None, thr, metrics))
                bar.advance()
                continue
            for sel_name, sel in selections.items():
                columns = list(sel.indices)
                X, P = features[working][:, columns], features[~working][:, columns]
                det, thr, metrics = _fit_with_threshold(name, X, chambers, config, sel.names, P)
                key = detector_key(name, sel_name)
                out.append(TrainedDetector(key, det, FeatureSet.PAPER60, sel, thr, metrics))
                bar.advance()
    return out
