"""One evaluation of a candidate rig: the toolkit's own chain, from simulation to statistics.

For a candidate `SimParams` the target's campaign is recorded on the simulated rig
(through a rig profile, as `--rig sim:profile=FILE` records), its dataset built with the
target's recipe, the paper's three detectors trained on the training split as `reproduce`
trains them, and the test split scored by the paper's rule: the functions `punctures
reproduce` runs, not a second pipeline. Every evaluation uses the same seed (common
random numbers), so a candidate's statistics are a deterministic function of its
parameters and two candidates differ only by what their parameters change.

A `ChainJob` is a plain value and `run_job` a function of it alone, so an execution
engine may run jobs in any process and any order with the same results.
"""

from __future__ import annotations

import shutil
import tempfile
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
from sklearn.base import clone

from punctures.apps import workflow
from punctures.apps.calibration.targets import CalibrationTarget, Statistic, get_target
from punctures.apps.reproduce import VERSION, scaled, scaled_recipe
from punctures.datasets.build import build_dataset
from punctures.datasets.recipes import load_recipe
from punctures.pipeline.data import open_episodes
from punctures.pipeline.episodes import EpisodeSet
from punctures.pipeline.evaluation import DetectionResult, EvaluationTarget, evaluate_detectors
from punctures.pipeline.kinds import DetectorKind
from punctures.pipeline.model_store import ModelSet
from punctures.pipeline.selection import SelectionMethod
from punctures.pipeline.thresholds import Rule
from punctures.pipeline.training import (
    PAPER_DETECTORS,
    TrainConfig,
    TrainedDetector,
    detector_key,
    feature_views,
)
from punctures.recorder.plans import load_plan
from punctures.recorder.runner import record_campaign
from punctures.recorder.sim.params import SimParams
from punctures.recorder.sim.profiles import RigProfile, save_profile

# The paper's three detectors on the paper's t-test selection, otherwise `reproduce`'s
# training configuration. The objective reads the paper's rule only, which the
# deployable threshold does not touch: training without one leaves every trained
# detector and paper-rule statistic as it is and saves the out-of-fold fits (two of
# the autoencoder's three trainings, the larger part of an evaluation's time).
CHAIN_CONFIG = TrainConfig(
    detectors=PAPER_DETECTORS, selections=(SelectionMethod.TTEST,), deployable=False
)

# The paper does not publish its one-class SVM's settings: `nu`, the bound on the share of
# training episodes left outside the boundary, and the RBF kernel's width. Those settings
# rather than the rig set the detector's false alarms: at the pipeline's `nu` 0.05 and
# scikit-learn's "scale" width about one working test episode in twenty is flagged, so
# the paper's precision of 1.0 is beyond any rig. The objective therefore profiles both
# out (`objective.terms`): a candidate's one-class SVM statistics are those of the
# setting of this grid that comes closest to the paper's. The width is a multiple of the
# "scale" width the trained detector resolved (1 / (features x variance)); a multiple
# below 1 is a wider kernel, a smoother boundary. It never changes a rig parameter or
# what `reproduce` trains.
OCSVM_NU_GRID = (0.002, 0.005, 0.01, 0.02, 0.05, 0.1, 0.2)
OCSVM_GAMMA_GRID = (0.1, 0.2, 0.35, 0.5, 0.7, 1.0)


@dataclass(frozen=True, order=True)
class OcsvmSetting:
    """One one-class SVM setting of the profiled grid: `nu`, and the kernel's `gamma` as
    a multiple of the trained detector's "scale" value."""

    nu: float
    gamma_scale: float = 1.0

    def describe(self) -> str:
        return f"nu {self.nu:g}, gamma {self.gamma_scale:g} x scale"


OCSVM_SETTINGS = tuple(OcsvmSetting(nu, g) for g in OCSVM_GAMMA_GRID for nu in OCSVM_NU_GRID)


@dataclass(frozen=True)
class ChainJob:
    """Everything one evaluation needs, as plain values."""

    target: str  # a calibration target's name
    params: dict[str, Any]  # the candidate's `SimParams.to_dict()`
    seed: int
    fraction: float = 1.0  # the campaign scaled (tests); 1.0 is the paper's
    workdir: str | None = None  # where the scratch folder goes (default: the system's)


@dataclass(frozen=True)
class ChainResult:
    """A candidate's statistics on the target's test split, by `TargetStatistic.name`,
    the split's counts and how many campaigns they pool (what the objective's standard
    errors use)."""

    statistics: dict[str, float]
    episodes: int  # over every campaign pooled
    punctured: int
    mean_errors: tuple[float, float] = field(default=(float("nan"), float("nan")))
    # the one-class SVM's statistics at each of `OCSVM_SETTINGS` (setting -> name -> value)
    ocsvm_by_setting: dict[OcsvmSetting, dict[str, float]] = field(default_factory=dict)
    campaigns: int = 1  # the campaigns whose statistics these are the mean of (`pooled`)


# an execution engine's map (`cluster.Engine.map`): results in the jobs' order
Mapper = Callable[[Callable[[ChainJob], ChainResult], Sequence[ChainJob]], Iterable[ChainResult]]


def _statistic(result: DetectionResult, statistic: Statistic) -> float:
    s = result.summary()
    if statistic == Statistic.ERROR_RATIO:
        working, punctured = s["mean_score_working"], s["mean_score_punctured"]
        if working is None or punctured is None or working <= 0:
            return float("nan")
        return float(punctured / working)
    return float(s[str(statistic)])


def _paper_rule(results: list[DetectionResult], key: str) -> DetectionResult:
    return next(r for r in results if r.key == key and r.rule == Rule.PAPER)


def statistics_of(
    target: CalibrationTarget,
    results: list[DetectionResult],
    ocsvm_results: dict[OcsvmSetting, DetectionResult] | None = None,
) -> ChainResult:
    """The target's statistics from the paper-rule results of its test split, and the
    one-class SVM's at each setting in `ocsvm_results` (setting -> its paper-rule result)."""
    found: dict[DetectorKind, DetectionResult] = {}
    for kind in {s.detector for s in target.statistics}:
        found[kind] = _paper_rule(results, detector_key(kind, SelectionMethod.TTEST))
    values = {s.name: _statistic(found[s.detector], s.statistic) for s in target.statistics}
    ocsvm = [s for s in target.statistics if s.detector == DetectorKind.OCSVM]
    by_setting = {
        setting: {s.name: _statistic(r, s.statistic) for s in ocsvm}
        for setting, r in (ocsvm_results or {}).items()
    }
    ae = found[DetectorKind.AUTOENCODER]
    labels = ae.labels.astype(bool)
    means = (float(np.mean(ae.scores[~labels])), float(np.mean(ae.scores[labels])))
    return ChainResult(values, len(labels), int(labels.sum()), means, by_setting)


def pooled(target: CalibrationTarget, results: Sequence[ChainResult]) -> ChainResult:
    """One candidate's statistics over several campaigns (seeds): each statistic's mean
    over them (the error ratio's geometric mean, as it is a ratio), the mean errors'
    means, the test splits' counts summed and the campaigns counted (the objective's
    standard errors take both)."""
    if len(results) == 1:
        return results[0]
    ratios = {s.name for s in target.statistics if s.statistic == Statistic.ERROR_RATIO}

    def mean(name: str, values: list[float]) -> float:
        if name in ratios:
            return float(np.exp(np.mean(np.log(values))))
        return float(np.mean(values))

    first = results[0]
    statistics = {n: mean(n, [r.statistics[n] for r in results]) for n in first.statistics}
    by_setting = {
        setting: {n: mean(n, [r.ocsvm_by_setting[setting][n] for r in results]) for n in stats}
        for setting, stats in first.ocsvm_by_setting.items()
    }
    working, punctured = np.mean([r.mean_errors for r in results], axis=0)
    return ChainResult(
        statistics,
        sum(r.episodes for r in results),
        sum(r.punctured for r in results),
        (float(working), float(punctured)),
        by_setting,
        sum(r.campaigns for r in results),
    )


_OCSVM_KEY = detector_key(DetectorKind.OCSVM, SelectionMethod.TTEST)


def _ocsvm_results(
    models: ModelSet, train: EpisodeSet, test: EpisodeSet
) -> dict[OcsvmSetting, DetectionResult]:
    """The trained one-class SVM refitted at each of `OCSVM_SETTINGS` on the same
    training features, and scored by the paper's rule (its own boundary) on `test`: one
    scoring of every variant, so the test features are computed once."""
    fitted = models.detector(_OCSVM_KEY)
    assert fitted.selection is not None
    working = ~train.is_punctured
    X = feature_views(train, models.config).paper60[working][:, list(fitted.selection.indices)]
    scale = fitted.detector.gamma_  # the width "scale" resolved to on these features
    variants: dict[str, tuple[OcsvmSetting, TrainedDetector]] = {}
    for setting in OCSVM_SETTINGS:
        detector = clone(fitted.detector).set_params(
            nu=setting.nu, gamma=setting.gamma_scale * scale
        )
        detector.fit(X, np.zeros(len(X), bool), feature_names=fitted.selection.names)
        key = f"{_OCSVM_KEY} at {setting.describe()}"
        variants[key] = (setting, replace(fitted, key=key, detector=detector))
    scored = evaluate_detectors(
        [variant for _, variant in variants.values()], {test.name: test}, models.config
    )
    return {setting: _paper_rule(scored, key) for key, (setting, _) in variants.items()}


def run_job(job: ChainJob) -> ChainResult:
    """Record, build, train and score one candidate in a scratch folder (then removed)."""
    target = get_target(job.target)
    params = SimParams.from_dict(job.params, "params")
    scratch = Path(tempfile.mkdtemp(prefix="calibration-", dir=job.workdir))
    try:
        profile = save_profile(
            RigProfile("calibration-candidate", params=params), scratch / "candidate.yaml"
        )
        plan = load_plan(target.plan)
        recipe = load_recipe(target.recipe)
        if job.fraction != 1.0:
            plan, recipe = scaled(plan, job.fraction), scaled_recipe(recipe)
        folder = scratch / "recordings"
        record_campaign(plan, folder, rig_spec=f"sim:profile={profile.source}", seed=job.seed)
        catalog = scratch / "catalog.yaml"
        build_dataset(recipe, [folder], VERSION, catalog)
        ref = f"{recipe.name}@{VERSION}"
        models = workflow.train(ref, None, catalog, config=CHAIN_CONFIG, progress=None)
        evaluation = workflow.evaluate(
            models, [EvaluationTarget(ref)], catalog, simulated=True, progress=None
        )
        train, _ = open_episodes(ref, catalog, default_split="train")
        test, _ = open_episodes(ref, catalog)
        by_setting = _ocsvm_results(models, train, test)
        return statistics_of(target, evaluation.detection, by_setting)
    finally:
        shutil.rmtree(scratch, ignore_errors=True)


def run_in_process(
    fn: Callable[[ChainJob], ChainResult], jobs: Sequence[ChainJob]
) -> Iterator[ChainResult]:
    """The `Mapper` without an engine: the jobs one by one in this process, each result
    yielded as it is done (so a log shows each)."""
    for job in jobs:
        yield fn(job)
