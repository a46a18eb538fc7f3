"""The sweep-timing study: what shorter perturbation timings cost in accuracy.

The paper times its localisation protocol "empirically" (20 ms inflation, 500 ms delay,
20 ms deflation) and never measures what a faster sweep costs; a diagnosis of the seven
chambers takes 7 x 540 ms of valve activity. This study records the paper's Dataset 1-3
conditions (the built-in plans `paper-dataset1/2/3`, their protocol replaced) on the
simulated rig at every timing of a grid, trains every detector on that timing's own
Dataset 1 training split (a detector trained at 500 ms delay does not transfer to 50 ms),
scores Datasets 1 (test split), 2 and 3 with the deployable threshold, and puts each
timing's accuracy against its time to verdict.

One timing is the pulse length (inflation and deflation alike, as the paper's), the delay
between them and the tail recorded after the deflation (the features' segment ends
there, at most the default 0.3 s after it). Time to verdict is `Protocol.sweep_s`: the sweep
recorded back to back, one baseline and then, per chamber, the perturbation and its tail
(the next chamber's inflation cannot start before the previous segment ends), plus
nothing for compute (milliseconds, `Diagnosis.compute_s`).

Seeds come in two roles. The recommendation rule (`recommend`) sees only the validation
seeds' campaigns (other rig units, other episodes): the fastest timing whose validation
accuracy is at most `max_loss` below the paper timing's; the held-out test seeds then
report what it costs and whether it meets the budget (`budget_met`). Nothing is tuned on
the scores it reports.

With `groups`, every grid timing is also run perturbing each group at once. The sweep
then says which group holds a puncture; its time to verdict adds localising one
punctured group chamber by chamber (`Protocol.sweep_s`), and its accuracy is the sweep's own,
a group called punctured when its chamber under test is.

Results are simulator results, not measurements on a real actuator.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from punctures.cluster import ClusterSpec, Engine, open_engine
from punctures.errors import InvalidInput
from punctures.pipeline.signals import Preparation
from punctures.recorder.kinds import N_CHAMBERS
from punctures.recorder.protocols import LOCALISATION, MAX_PHASE_MS, Protocol, check_groups
from punctures.validate import check_int, check_range

# The ranges: pulses of 5-20 ms (the valves open in ~5-10 ms, so a shorter
# command hardly passes gas), delays of 50-500 ms.
PULSE_RANGE_MS = (5.0, 20.0)
DELAY_RANGE_MS = (50.0, 500.0)
PLANS = ("paper-dataset1", "paper-dataset2", "paper-dataset3")
DATASETS = ("dataset1", "dataset2", "dataset3")
PAPER_KEY = "paper"
ROLES = ("validation", "test")
SCORE_COLUMNS = (
    "timing", "seed", "role", "dataset", "detector", "chamber", "punctured", "score", "threshold"
)  # fmt: skip


@dataclass(frozen=True)
class Timing:
    """One point of the grid: pulse, delay and tail (ms), and the baseline before them."""

    pulse_ms: float
    delay_ms: float
    tail_ms: float
    baseline_ms: float
    groups: tuple[tuple[int, ...], ...] = ()

    @property
    def key(self) -> str:
        grouped = "-g" + ".".join("".join(map(str, g)) for g in self.groups) if self.groups else ""
        return f"p{self.pulse_ms:g}-d{self.delay_ms:g}-t{self.tail_ms:g}{grouped}"

    def protocol(self) -> Protocol:
        return dataclasses.replace(
            LOCALISATION,
            baseline_ms=self.baseline_ms,
            inflate_ms=self.pulse_ms,
            delay_ms=self.delay_ms,
            deflate_ms=self.pulse_ms,
            tail_ms=self.tail_ms,
            groups=self.groups,
        )


def preparation(protocol: Protocol) -> Preparation:
    """The features' segment ends at the default 0.3 s after the deflation or at the end
    of the recorded tail, whichever comes first."""
    return Preparation(tail_s=min(Preparation().tail_s, protocol.tail_ms * 1e-3))


@dataclass(frozen=True)
class TimingSettings:
    """The grid, the seeds and the size of the study; the defaults took 16 minutes on two
    cores shared under a load average of 25 (`FULL` is the full-size study)."""

    pulse_ms: tuple[float, ...] = (15.0, 20.0)
    delay_ms: tuple[float, ...] = (50.0, 100.0, 200.0)
    tail_ms: tuple[float, ...] = (100.0, 200.0)
    baseline_ms: float = 100.0
    # every grid timing is also run with these groups perturbed at once (() : not)
    groups: tuple[tuple[int, ...], ...] = ((1, 4, 7), (2, 5), (3, 6))
    validation_seeds: tuple[int, ...] = (100,)
    test_seeds: tuple[int, ...] = (0,)
    fraction: float = 0.25  # of paper-dataset1's repetitions
    fraction_23: float = 1.0  # of paper-dataset2's and -3's (about 100 episodes each)
    profile: str = "paper-calibrated"
    detectors: tuple[str, ...] = ("response-ratio", "ocsvm", "iforest")
    detector: str = "response-ratio"  # the one the front and the rule use (diagnose's default)
    budget_s: float = 1.5
    max_loss: float = 0.01  # accuracy (a fraction) the rule may give up against the paper

    def __post_init__(self) -> None:
        for name, values, (low, high) in (
            ("pulse_ms", self.pulse_ms, PULSE_RANGE_MS),
            ("delay_ms", self.delay_ms, DELAY_RANGE_MS),
            ("tail_ms", self.tail_ms, (0.0, MAX_PHASE_MS)),
        ):
            if not values:
                raise InvalidInput(name, "give at least one value")
            for v in values:
                check_range(name, v, low, high, low_inclusive=name != "tail_ms", unit="ms")
        check_range("baseline_ms", self.baseline_ms, 0.0, MAX_PHASE_MS, unit="ms")
        object.__setattr__(self, "groups", check_groups("groups", self.groups))
        for c in {c for g in self.groups for c in g}:
            check_int("groups", c, 1, N_CHAMBERS)
        if not self.validation_seeds or not self.test_seeds:
            raise InvalidInput("seeds", "give at least one validation and one test seed")
        for s in (*self.validation_seeds, *self.test_seeds):
            check_int("seeds", s, 0, 2**32 - 1)
        if set(self.validation_seeds) & set(self.test_seeds):
            raise InvalidInput(
                "seeds", "validation and test seeds must differ (the rule never sees test data)"
            )
        check_range("fraction", self.fraction, 0.0, 1.0, low_inclusive=False)
        check_range("fraction_23", self.fraction_23, 0.0, 1.0, low_inclusive=False)
        if self.detector not in self.detectors:
            raise InvalidInput("detector", f"{self.detector!r} is not one of {self.detectors}")
        check_range("budget_s", self.budget_s, 0.0, 600.0, low_inclusive=False, unit="s")
        check_range("max_loss", self.max_loss, 0.0, 1.0)

    def timings(self) -> dict[str, Protocol]:
        """The paper's protocol first, then the grid, by key."""
        out = {PAPER_KEY: LOCALISATION}
        for p in self.pulse_ms:
            for d in self.delay_ms:
                for t in self.tail_ms:
                    for groups in ((), self.groups) if self.groups else ((),):
                        timing = Timing(float(p), float(d), float(t), self.baseline_ms, groups)
                        out[timing.key] = timing.protocol()
        return out

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


FULL = TimingSettings(
    pulse_ms=(5.0, 10.0, 15.0, 20.0),
    delay_ms=(50.0, 100.0, 200.0, 500.0),
    tail_ms=(100.0, 200.0, 300.0),
    validation_seeds=(100, 101, 102),
    test_seeds=(0, 1, 2, 3, 4),
    fraction=1.0,
    detectors=("response-ratio", "ocsvm", "iforest", "autoencoder"),
)


@dataclass(frozen=True)
class TimingTask:
    """One campaign set: Datasets 1-3 recorded with one protocol on one seeded rig."""

    key: str
    protocol: Protocol
    seed: int
    role: str
    settings: TimingSettings


@dataclass(frozen=True)
class Point:
    """One timing on the front: its time to verdict and accuracies (fractions)."""

    timing: str
    protocol: dict[str, Any]
    sweep_s: float  # to a verdict on every chamber (`Protocol.sweep_s`)
    screen_s: float  # the sweep alone (with groups: which group holds a puncture)
    perturbation_s: float  # the sweep's valve activity alone (the paper's 7 x 540 ms)
    validation_accuracy: float
    test_accuracy: float
    test_accuracy_by_dataset: dict[str, float]
    on_front: bool


@dataclass(frozen=True)
class TimingResult:
    """What the study found: every timing, the front, the rule's pick (None: no timing
    keeps the accuracy), whether the pick meets the budget, and the files written."""

    points: tuple[Point, ...]
    front: tuple[str, ...]
    recommended: str | None
    budget_met: bool  # the pick's time to verdict within `budget_s`, its held-out
    # accuracy at most `max_loss` below the paper timing's
    detector: str
    accuracy: dict[str, dict[str, float]]  # timing -> detector -> held-out accuracy
    files: dict[str, str] = field(default_factory=dict)

    def point(self, key: str) -> Point:
        return next(p for p in self.points if p.timing == key)


def run_task(task: TimingTask) -> list[tuple[Any, ...]]:
    """Record, train and score one campaign set; its per-episode scores as rows of
    `SCORE_COLUMNS` (a pure function of the task, so any engine gives the same rows)."""
    from sklearn.model_selection import train_test_split

    from punctures.apps.diagnosis_core import score_episodes
    from punctures.apps.reproduce import scaled
    from punctures.pipeline.episodes import EpisodeSet, from_streams
    from punctures.pipeline.model_store import ModelSet
    from punctures.pipeline.training import TrainConfig, train_detectors
    from punctures.recorder.plans import load_plan
    from punctures.recorder.rig import EpisodeRequest
    from punctures.recorder.sim import SimulatedRig
    from punctures.recorder.sim.profiles import load_profile

    s = task.settings
    rig = SimulatedRig(task.seed, profile=load_profile(s.profile))
    sets: dict[str, EpisodeSet] = {}
    for plan_name, name in zip(PLANS, DATASETS, strict=True):
        plan = scaled(load_plan(plan_name), s.fraction if name == "dataset1" else s.fraction_23)
        requests = [EpisodeRequest(task.protocol, e.chamber, e.condition) for e in plan.episodes()]
        sets[name] = from_streams(list(rig.run_many(requests)), name=name)
    d1 = sets["dataset1"]
    strata = np.array([f"{c}-{p}" for c, p in zip(d1.chamber, d1.is_punctured, strict=True)])
    train_idx, test_idx = train_test_split(
        np.arange(len(d1)), test_size=0.3, stratify=strata, random_state=task.seed
    )
    config = TrainConfig(
        preparation=preparation(task.protocol),
        detectors=tuple(s.detectors),
        seed=task.seed,
    )
    models = ModelSet(
        config, train_detectors(d1.subset(_mask(len(d1), train_idx)), config), None, {}
    )
    sets["dataset1"] = d1.subset(_mask(len(d1), test_idx))
    rows: list[tuple[Any, ...]] = []
    for name, episodes in sets.items():
        scores = score_episodes(models, episodes)
        for key, values in scores.scores.items():
            thr = scores.thresholds[key]
            for c, p, v in zip(episodes.chamber, episodes.is_punctured, values, strict=True):
                rows.append(
                    (task.key, task.seed, task.role, name, key, int(c), bool(p), float(v), thr)
                )
    return rows


def _mask(n: int, idx: np.ndarray) -> np.ndarray:
    mask = np.zeros(n, dtype=bool)
    mask[idx] = True
    return mask


def tasks(settings: TimingSettings) -> list[TimingTask]:
    seeds = [(s, "validation") for s in settings.validation_seeds]
    seeds += [(s, "test") for s in settings.test_seeds]
    return [
        TimingTask(key, protocol, seed, role, settings)
        for key, protocol in settings.timings().items()
        for seed, role in seeds
    ]


def accuracies(rows: Iterable[dict[str, Any]]) -> dict[tuple[str, str, str, str], float]:
    """Mean accuracy over seeds per (timing, role, detector, dataset), from score rows:
    an episode is called punctured when its score is at or above its threshold."""
    per_seed: dict[tuple[str, str, str, str, int], list[bool]] = {}
    for r in rows:
        k = (
            str(r["timing"]),
            str(r["role"]),
            str(r["detector"]),
            str(r["dataset"]),
            int(r["seed"]),
        )
        called = float(r["score"]) >= float(r["threshold"])
        per_seed.setdefault(k, []).append(called == _bool(r["punctured"]))
    grouped: dict[tuple[str, str, str, str], list[float]] = {}
    for (timing, role, det, ds, _seed), hits in per_seed.items():
        grouped.setdefault((timing, role, det, ds), []).append(float(np.mean(hits)))
    return {k: float(np.mean(v)) for k, v in sorted(grouped.items())}


def _bool(value: Any) -> bool:
    return value if isinstance(value, bool) else str(value).strip().lower() in ("true", "1")


def summarise(rows: Iterable[dict[str, Any]], settings: TimingSettings) -> TimingResult:
    """The front and the rule's pick from per-episode score rows (also what a stored
    `episode_scores.csv` recomputes to)."""
    acc = accuracies(rows)
    timings = settings.timings()

    def mean(timing: str, role: str, det: str) -> float:
        return float(np.mean([acc[(timing, role, det, ds)] for ds in DATASETS]))

    det = settings.detector
    keyed = {
        k: (p.sweep_s(N_CHAMBERS), mean(k, "validation", det), mean(k, "test", det))
        for k, p in timings.items()
    }
    front = pareto_front({k: (v[0], v[2]) for k, v in keyed.items()})
    points = tuple(
        Point(
            timing=k,
            protocol=p.to_dict(),
            sweep_s=round(keyed[k][0], 6),
            screen_s=round(p.screen_s(N_CHAMBERS), 6),
            perturbation_s=round(len(p.sweep_chambers(N_CHAMBERS)) * p.perturbation_ms * 1e-3, 6),
            validation_accuracy=keyed[k][1],
            test_accuracy=keyed[k][2],
            test_accuracy_by_dataset={ds: acc[(k, "test", det, ds)] for ds in DATASETS},
            on_front=k in front,
        )
        for k, p in timings.items()
    )
    detectors = sorted({d for (_t, _r, d, _ds) in acc})
    pick = recommend({k: (v[0], v[1]) for k, v in keyed.items()}, settings)
    met = pick is not None and (
        keyed[pick][0] <= settings.budget_s
        and keyed[pick][2] >= keyed[PAPER_KEY][2] - settings.max_loss - 1e-12
    )
    return TimingResult(
        points=points,
        front=tuple(sorted(front, key=lambda k: keyed[k][0])),
        recommended=pick,
        budget_met=met,
        detector=det,
        accuracy={k: {d: mean(k, "test", d) for d in detectors} for k in timings},
    )


def pareto_front(points: dict[str, tuple[float, float]]) -> set[str]:
    """The keys of the (time, accuracy) points no other point beats on both: no slower
    and no less accurate, better on one."""
    return {
        k
        for k, (t, a) in points.items()
        if not any(
            t2 <= t and a2 >= a and (t2 < t or a2 > a) for k2, (t2, a2) in points.items() if k2 != k
        )
    }


def recommend(points: dict[str, tuple[float, float]], settings: TimingSettings) -> str | None:
    """The rule (validation data only): the fastest grid timing whose validation accuracy
    is at most `max_loss` below the paper timing's (ties: the more accurate); None when
    none is. Whether it meets `budget_s` is reported beside it, not used to pick."""
    paper = points[PAPER_KEY][1]
    ok = [
        (t, -a, k)
        for k, (t, a) in points.items()
        if k != PAPER_KEY and a >= paper - settings.max_loss - 1e-12
    ]
    return min(ok)[2] if ok else None


def run_timing_study(
    settings: TimingSettings,
    out: Path,
    *,
    engine: Engine | None = None,
    spec: ClusterSpec | None = None,
    say: Callable[[str], None] | None = None,
) -> TimingResult:
    """Run every task on `engine` (or one opened from `spec`; neither: this process),
    write `episode_scores.csv`, `timing.json` and `timing-front.png` into `out` (a new or
    empty folder) and return the result."""
    from punctures.apps.benchmark.timing_files import write_outputs
    from punctures.validate import check_output_dir

    check_output_dir("out", out)
    out.mkdir(parents=True, exist_ok=True)
    todo = tasks(settings)
    own = engine is None
    eng = engine or open_engine(spec or ClusterSpec(workers=1), say)
    rows: list[dict[str, Any]] = []
    try:
        for i, task_rows in enumerate(_map(eng, todo)):
            rows += [dict(zip(SCORE_COLUMNS, r, strict=True)) for r in task_rows]
            if say is not None:
                say(f"timing {todo[i].key} seed {todo[i].seed}: done ({i + 1}/{len(todo)})")
    finally:
        if own:
            eng.close()
    result = summarise(rows, settings)
    files = write_outputs(out, rows, result, settings)
    return dataclasses.replace(result, files=files)


def _map(engine: Engine, todo: list[TimingTask]) -> Iterator[list[tuple[Any, ...]]]:
    return engine.map(run_task, todo)


def result_json(result: TimingResult, settings: TimingSettings) -> str:
    """`timing.json`: the settings, every timing's point, the front and the pick."""
    data = {
        "simulated": True,
        "note": "simulator results, not measurements on a real actuator",
        "settings": settings.to_dict(),
        "detector": result.detector,
        "front": list(result.front),
        "recommended": result.recommended,
        "budget_met": result.budget_met,
        "points": [dataclasses.asdict(p) for p in result.points],
        "accuracy": result.accuracy,
    }
    return json.dumps(data, indent=2, sort_keys=True) + "\n"
