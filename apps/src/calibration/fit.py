"""The calibration: a bounded, derivative-free search over the fitted parameters (`space`).

The objective (`objective.objective`) is deterministic (common random numbers, see
`chain`) but a step function of the parameters where a test episode changes sides, and
each evaluation runs the whole chain, so the search must be derivative-free and frugal:
scipy's COBYLA (Powell's linear-approximation trust-region method, bounds as
constraints) on the log coordinates of `space` (each physical range is [0, 1]), from the
base rig's values, with a first trust radius of a quarter of each range. After the first
`dimension + 1` evaluations it has a linear model of the objective's terms and steps
along it, which reaches the paper's statistics in far fewer evaluations than a simplex
search would. A point it tries outside the bounds is evaluated at the bound: every
simulated rig lies inside the documented physical ranges.

Evaluations go through an execution engine (`Mapper`). COBYLA asks for one point at a
time, but its first design is known before it runs: the start and one trust radius
along each coordinate (after a step that lowers the objective it steps on from there,
so those of its points are not all known; the batch's others are then evaluations it
did not ask for, still candidates inside the ranges). That design runs as one batch, in
parallel on an engine of several workers; every later point runs alone. Results never
depend on the engine: each evaluation is a function of its candidate alone, and the
search sees them in its order.

A fit may start from a rig profile (`start`, default the uncalibrated rig): a fit of a
few parameters from an earlier calibration's result continues it (the log names the
profile and its sha256).

The search has converged when the best objective has fallen by less than `tolerance`
(one unit of chi-square: a difference a test split of this size cannot tell) over the
last `dimension + 1` evaluations, counted from the end of COBYLA's first design (which
only probes each coordinate: a start that no single-coordinate step improves is where
COBYLA's own steps begin, not where they end), or when COBYLA's trust radius has shrunk
to its end (`FINAL_RADIUS`). If the budget runs out first, or the objective never fell, it has not:
`CalibrationFailed`, and nothing is written.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from scipy.optimize import minimize

from punctures.apps.calibration.chain import (
    ChainJob,
    ChainResult,
    Mapper,
    OcsvmSetting,
    pooled,
    run_in_process,
    run_job,
)
from punctures.apps.calibration.history import History
from punctures.apps.calibration.objective import Term, describe_terms, score
from punctures.apps.calibration.space import ParameterSpace, calibration_space
from punctures.apps.calibration.targets import PAPER_DATASET1, get_target
from punctures.datasets.catalog import code_version
from punctures.errors import EXIT_DAMAGED, InvalidInput, PuncturesError
from punctures.recorder.sim.params import SimParams
from punctures.recorder.sim.profiles import RigProfile, load_profile
from punctures.validate import check_int, check_range

OPTIMISER = "scipy.optimize.minimize(method='COBYLA') with bounds, on log parameters"
INITIAL_RADIUS = 0.25  # of each coordinate's [0, 1]: a quarter of the log range
FINAL_RADIUS = 0.01
TOLERANCE = 1.0  # chi-square units
MAX_BUDGET = 10_000
MAX_CAMPAIGNS = 20


class CalibrationFailed(PuncturesError):
    """The fit did not converge within its budget; nothing was written. Exit 1."""

    exit_code = EXIT_DAMAGED


@dataclass(frozen=True)
class CalibrationSettings:
    """What a calibration run is asked to do (the command line's options)."""

    target: str = PAPER_DATASET1
    seed: int = 0
    budget: int = 60  # evaluations of the chain, at most
    fraction: float = 1.0  # of the target's campaign (tests use a small one)
    tolerance: float = TOLERANCE
    fit: tuple[str, ...] = ()  # the parameter keys to fit (`space.fittable`); empty: every one
    workdir: str | None = None  # scratch folders of the evaluations
    start: str = ""  # the rig profile (built-in name or file) the fit starts from; "": defaults
    history: str = ""  # the evaluations' JSON-lines file (`history`); "": none kept
    # campaigns per evaluation, of seeds seed, seed + 1, ...: their statistics pooled
    # (`chain.pooled`), so one campaign's draw of rig unit and episodes weighs less
    campaigns: int = 1

    def __post_init__(self) -> None:
        get_target(self.target)  # an unknown or blind target is refused here
        check_int("--seed", self.seed, 0, 2**63 - 1)
        check_int("--budget", self.budget, 1, MAX_BUDGET)
        check_int("--campaigns", self.campaigns, 1, MAX_CAMPAIGNS)
        check_range("fraction", self.fraction, 0.0, 1.0, low_inclusive=False)
        check_range("--tolerance", self.tolerance, 0.0, 1e9, low_inclusive=False)
        calibration_space(keys=self.fit)  # an unknown or unfittable key is refused here
        if self.start:
            load_profile(self.start)  # an unknown or invalid profile is refused here


@dataclass(frozen=True)
class Evaluated:
    """One evaluation: its number, the candidate's values, objective and terms."""

    index: int
    point: tuple[float, ...]  # the optimiser's coordinates
    values: dict[str, float]
    objective: float
    terms: list[Term]
    ocsvm: OcsvmSetting | None = None  # the profiled one-class SVM setting (`objective`)


@dataclass
class CalibrationResult:
    """The fitted parameters and how the fit went."""

    settings: CalibrationSettings
    space: ParameterSpace
    params: SimParams
    start: Evaluated
    best: Evaluated
    history: list[Evaluated] = field(default_factory=list)
    converged: bool = False
    stop_reason: str = ""
    code_version: str = ""  # of the code that ran the evaluations, taken at the start

    @property
    def evaluations(self) -> int:
        return len(self.history)


class _Stop(Exception):
    """Raised inside the objective to end the search (converged or out of budget)."""


class _Search:
    """The objective as scipy calls it: cached, counted, logged, and stopped in time."""

    def __init__(
        self,
        settings: CalibrationSettings,
        space: ParameterSpace,
        mapper: Mapper,
        log: Callable[[str], None] | None,
        history: History | None = None,
    ) -> None:
        self.settings, self.space, self.mapper, self.log = settings, space, mapper, log
        self.history_file = history
        self.target = get_target(settings.target)
        self.cache: dict[tuple[float, ...], Evaluated] = {}
        self.history: list[Evaluated] = []
        self.stop_reason = ""
        self.converged = False

    def _jobs(self, u: np.ndarray) -> list[ChainJob]:
        """One chain job per campaign of the candidate `u`."""
        s = self.settings
        params = self.space.params_at(u).to_dict()
        return [
            ChainJob(s.target, params, s.seed + i, s.fraction, s.workdir)
            for i in range(s.campaigns)
        ]

    def evaluate_many(self, points: Sequence[np.ndarray]) -> list[Evaluated]:
        """Evaluate the points not yet evaluated as one batch, in the given order."""
        keys = [tuple(float(x) for x in np.clip(p, 0.0, 1.0)) for p in points]
        todo = list(dict.fromkeys(k for k in keys if k not in self.cache))
        room = self.settings.budget - len(self.history)
        if len(todo) > room:
            todo = todo[:room]
        known = self.history_file.known if self.history_file else {}
        run = [k for k in todo if k not in known]
        jobs = [job for k in run for job in self._jobs(np.array(k))]
        results = iter(self.mapper(run_job, jobs) if run else [])
        for key in todo:  # as the mapper yields them (in `run`'s order), so each is logged
            replayed = key in known
            result = (
                known[key]
                if replayed
                else pooled(self.target, [next(results) for _ in range(self.settings.campaigns)])
            )
            if self.history_file:
                self.history_file.add(key, result)
            self._record(key, result, replayed)
        if any(k not in self.cache for k in keys):
            self.stop_reason = f"the budget of {self.settings.budget} evaluations ran out"
            raise _Stop
        return [self.cache[k] for k in keys]

    def _record(self, key: tuple[float, ...], result: ChainResult, replayed: bool) -> None:
        values = self.space.values(self.space.params_at(np.array(key)))
        s = score(self.target, result)
        done = Evaluated(len(self.history) + 1, key, values, s.objective, s.terms, s.ocsvm)
        self.cache[key] = done
        self.history.append(done)
        if self.log:
            self.log(self._line(done) + (" (from the history)" if replayed else ""))

    def _line(self, e: Evaluated) -> str:
        best = min(h.objective for h in self.history)
        return (
            f"evaluation {e.index}/{self.settings.budget}: objective {e.objective:.2f} "
            f"(best {best:.2f}); " + describe_terms(e.terms, e.ocsvm)
        )

    def __call__(self, u: np.ndarray) -> float:
        value = self.evaluate_many([u])[0].objective
        self._check_converged()
        return value

    def _check_converged(self) -> None:
        window = self.space.dimension + 1
        n = len(self.history)
        if n < 2 * window:  # the first design, then as many of COBYLA's own steps
            return
        best_now = min(h.objective for h in self.history)
        best_before = min(h.objective for h in self.history[: n - window])
        if best_before - best_now < self.settings.tolerance:
            self.converged = True
            self.stop_reason = (
                f"the best objective fell by {best_before - best_now:.2f} (< "
                f"{self.settings.tolerance:g}) over the last {window} evaluations"
            )
            raise _Stop


def first_points(start: np.ndarray, radius: float = INITIAL_RADIUS) -> list[np.ndarray]:
    """COBYLA's first design as far as it is known before it runs: the start and one
    trust radius along each coordinate from it."""
    points = [start]
    for j in range(len(start)):
        step = start.copy()
        step[j] += radius
        points.append(step)
    return points


def calibrate(
    settings: CalibrationSettings,
    *,
    base: SimParams | None = None,
    mapper: Mapper | None = None,
    log: Callable[[str], None] | None = None,
) -> CalibrationResult:
    """Fit the parameters of `space.calibration_space` of `base` (default: the uncalibrated rig's values) to
    the target's statistics; `CalibrationFailed` when the fit does not converge."""
    if base is None and settings.start:
        base = load_profile(settings.start).params
    space = calibration_space(base, settings.fit)
    version = code_version()  # before the run: what a later edit of the tree cannot change
    history = (
        History(Path(settings.history), _identity(settings, space, version))
        if settings.history
        else None
    )
    search = _Search(settings, space, mapper or run_in_process, log, history)
    start = space.start()
    try:
        search.evaluate_many(first_points(start))  # one batch: in parallel on an engine
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            out = minimize(
                search,
                start,
                method="COBYLA",
                bounds=space.bounds(),
                options={
                    "rhobeg": INITIAL_RADIUS,
                    "tol": FINAL_RADIUS,
                    "maxiter": settings.budget,
                },
            )
        if out.success:
            search.converged = True
            search.stop_reason = f"COBYLA's trust radius reached {FINAL_RADIUS:g}"
        elif not search.stop_reason:
            search.stop_reason = str(out.message)
    except _Stop:
        pass
    return _result(settings, space, search, version)


def _identity(settings: CalibrationSettings, space: ParameterSpace, version: str) -> dict[str, Any]:
    """What a history must match to be replayed: everything an evaluation's result or
    COBYLA's path depends on (not the budget or tolerance, which only say when to stop)."""
    profile = start_profile(settings)
    return {
        "target": settings.target,
        "seed": settings.seed,
        # only when more than one, so a history of one campaign per evaluation stays valid
        **({"campaigns": settings.campaigns} if settings.campaigns > 1 else {}),
        "fraction": settings.fraction,
        "parameters": list(space.keys),
        "start": profile.sha256 if profile else "uncalibrated defaults",
        "code_version": version,
    }


def start_profile(settings: CalibrationSettings) -> RigProfile | None:
    """The rig profile the fit starts from (None: the uncalibrated rig's defaults)."""
    return load_profile(settings.start) if settings.start else None


def _result(
    settings: CalibrationSettings, space: ParameterSpace, search: _Search, version: str
) -> CalibrationResult:
    history = search.history
    if not history:
        raise InvalidInput("--budget", "no evaluation ran; give a budget of at least 1")
    start, best = history[0], min(history, key=lambda h: (h.objective, h.index))
    result = CalibrationResult(
        settings,
        space,
        space.params_at(np.array(best.point)),
        start,
        best,
        history,
        search.converged,
        search.stop_reason,
        version,
    )
    if not result.converged or not best.objective < start.objective:
        why = search.stop_reason or "the search ended"
        if result.converged:
            why = "the objective never fell below its start"
        raise CalibrationFailed(
            f"the calibration did not converge: {why} (objective {start.objective:.2f} at "
            f"the start, best {best.objective:.2f} after {len(history)} evaluations); "
            "nothing was written; raise --budget or check the target"
        )
    return result
