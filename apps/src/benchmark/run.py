"""`punctures benchmark SUITE --out DIR`: record, build, train once, score every condition.

    OUT/benchmark.yaml           what ran last: the suite (every default filled in), the
                                 seeds, the creation time kept from the first run
    OUT/campaigns/<plan>-<id>-seed0003/  one campaign folder per (plan, rig, seed), named by
                                 its identity: the same plan content, rig and seed always
                                 land in the same folder, so a rerun (or another suite
                                 sharing a campaign) reuses it instead of recording again
    OUT/catalog.yaml, OUT/<dataset>/     the datasets built from them (`datasets` functions)
    OUT/models/<train>-<config>-seed0003/  one training per seed on the nominal data only
    OUT/leaderboard/             scores, leaderboard.json/.md and figures (leaderboard.py),
                                 replaced whole by each run

The stages, each on the execution layer where it has many tasks:

1. record every campaign missing (the training campaign and each condition's, per seed)
   as the sweep does it (`recorder.sweep.record_task`: into `.partial/`, renamed whole);
2. build the training data and each condition's test split (`datasets.build`);
3. train every detector once per seed on the training data's `train` split
   (`apps.train_runs.train_task`: `apps.workflow.train`, models renamed into place whole);
4. score every condition with every seed's models at their deployable threshold, fixed
   from the training data (`apps.workflow.evaluate`), never set on a scored condition;
5. write the leaderboard from the scores.

A seed is the simulated rig's seed of every campaign of that run (the same rig unit for
training and conditions, as one actuator would meet them) and the training's seed.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from punctures.apps.benchmark.leaderboard import COLUMNS as _COLUMNS
from punctures.apps.benchmark.leaderboard import write_leaderboard
from punctures.apps.benchmark.suite import Campaign, Suite
from punctures.apps.train_runs import TrainTask
from punctures.cluster import ClusterSpec, Engine, open_engine
from punctures.errors import DamagedData, InvalidInput
from punctures.pipeline.training import TrainConfig
from punctures.recorder.campaign_dir import LOCK_FILE, MANIFEST, lock_folder
from punctures.recorder.sweep import CampaignTask, check_rigs, record_task
from punctures.timestamps import created_utc
from punctures.validate import PARTIAL, folder_in_place
from punctures.yamlio import dump_yaml, load_yaml

STATE_FILE = "benchmark.yaml"
STATE_FORMAT = "punctures-benchmark-run/1"
VERSION = "1.0.0"
QUICK_FRACTION = 0.1


@dataclass(frozen=True)
class ScoreTask:
    """Score every condition's test split with one seed's models."""

    models: Path
    catalog: Path
    seed: int
    targets: tuple[tuple[str, str], ...]  # (condition, NAME@VERSION:split)


def score_task(task: ScoreTask) -> dict[str, list[Any]]:
    """The deployable rule's rows of every detector on every condition (leaderboard.COLUMNS)."""
    from punctures.apps.workflow import evaluate
    from punctures.pipeline.evaluation import EvaluationTarget
    from punctures.pipeline.model_store import load_models
    from punctures.pipeline.thresholds import Rule

    models = load_models(task.models)
    rows: dict[str, list[Any]] = {k: [] for k in _COLUMNS}
    for condition, ref in task.targets:
        evaluation = evaluate(models, [EvaluationTarget(ref)], task.catalog, progress=None)
        for r in evaluation.detection:
            if r.rule != Rule.DEPLOYABLE:
                continue
            n = len(r.labels)
            rows["condition"] += [condition] * n
            rows["seed"] += [task.seed] * n
            rows["detector"] += [r.key] * n
            rows["episode_id"] += [str(e) for e in r.episode_id]
            rows["chamber"] += [int(c) for c in r.chamber]
            rows["score"] += [float(s) for s in r.scores]
            rows["threshold"] += [float(r.threshold)] * n
            rows["predicted_punctured"] += [bool(p) for p in r.predicted]
            rows["is_punctured"] += [bool(y) for y in r.labels]
    return rows


@dataclass
class BenchmarkResult:
    """What a run did: campaigns recorded and reused, trainings done and reused."""

    folder: Path
    campaigns: int = 0
    recorded: int = 0
    trained: int = 0
    models_reused: int = 0
    workers: int = 1
    where: str = "this process"
    seconds: dict[str, float] = field(default_factory=dict)
    board: dict[str, Any] = field(default_factory=dict)
    timing: Any = None

    @property
    def leaderboard(self) -> Path:
        return self.folder / "leaderboard"

    def to_dict(self) -> dict[str, Any]:
        return {
            "folder": str(self.folder),
            "leaderboard": str(self.leaderboard),
            "campaigns": self.campaigns,
            "recorded_now": self.recorded,
            "reused": self.campaigns - self.recorded,
            "trained_now": self.trained,
            "models_reused": self.models_reused,
            "workers": self.workers,
            "where": self.where,
            "seconds": {k: round(v, 3) for k, v in self.seconds.items()},
            "at_least_95_percent_everywhere": self.board.get("at_least_95_percent_everywhere"),
        }


def _digest(data: Any) -> str:
    return hashlib.sha256(json.dumps(data, sort_keys=True).encode()).hexdigest()[:10]


def config_digest(config: TrainConfig) -> str:
    """A training configuration's part of its models folder's name: the fields that
    differ from `TrainConfig()`'s, so a field the pipeline adds later with its default
    keeps the name (`_trained` compares the whole configuration before reusing one)."""
    default = json.loads(json.dumps(TrainConfig().to_dict()))
    mine = json.loads(json.dumps(replace(config, seed=0).to_dict()))
    return _digest({k: v for k, v in mine.items() if default.get(k) != v})


def _trained(task: TrainTask, tell: Callable[[str], None]) -> bool:
    """Whether `task`'s models folder is there, trained on the same dataset with the same
    configuration; a folder of other models (a default changed since) is removed."""
    from punctures.pipeline.model_store import load_models

    folder = task.out / task.name
    if not (folder / "manifest.json").is_file():
        return False
    models = load_models(folder)
    if models.config == task.config and models.dataset.get("ref") == task.detection_ref:
        return True
    tell(f"models {folder} were trained otherwise; training them again")
    shutil.rmtree(folder)
    return False


def _prepare(out: Path) -> str:
    """OUT is new, empty, or an earlier benchmark's folder; returns its creation time."""
    if out.exists() and not out.is_dir():
        raise InvalidInput("--out", f"{out} is a file; give a new folder")
    state = out / STATE_FILE
    if state.is_file():
        data = load_yaml(state)
        if not isinstance(data, dict) or data.get("format") != STATE_FORMAT:
            raise DamagedData(f"{state}: not a benchmark's state file ({STATE_FORMAT})")
        return str(data["created_utc"])
    if out.is_dir() and any(p.name != LOCK_FILE for p in out.iterdir()):
        raise InvalidInput(
            "--out",
            f"{out} is not empty and holds no benchmark; give a new folder or one an earlier "
            "`punctures benchmark` made",
        )
    return created_utc()


def run_benchmark(
    suite: Suite,
    out: Path,
    spec: ClusterSpec,
    *,
    say: Callable[[str], None] | None = None,
    engine: Engine | None = None,
) -> BenchmarkResult:
    """Run `suite` into `out` (module docstring) on the engine `spec` names (or the open
    `engine`); bad input is refused before anything is written."""
    tell = say or (lambda _text: None)
    rigs = tuple(
        dict.fromkeys([suite.training.campaign.rig, *(c.campaign.rig for c in suite.conditions)])
    )
    check_rigs(rigs)
    stamp = _prepare(out)
    result = BenchmarkResult(out)
    own = engine is None
    eng = engine or open_engine(spec, tell)
    result.workers, result.where = eng.workers, eng.where
    try:
        out.mkdir(parents=True, exist_ok=True)
        with lock_folder(out, "benchmark"):
            _write_state(out, suite, stamp)
            _run(suite, out, stamp, eng, tell, result)
    finally:
        if own:
            eng.close()
        shutil.rmtree(out / "campaigns" / PARTIAL, ignore_errors=True)
        shutil.rmtree(out / "models" / PARTIAL, ignore_errors=True)
    return result


def _write_state(out: Path, suite: Suite, stamp: str) -> None:
    text = dump_yaml({"format": STATE_FORMAT, "created_utc": stamp, "suite": suite.to_dict()})
    tmp = out / f"{STATE_FILE}.tmp"
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, out / STATE_FILE)


def _campaign_tasks(suite: Suite, out: Path, stamp: str) -> dict[str, CampaignTask]:
    """One task per distinct campaign folder: conditions sharing a campaign share it."""
    tasks: dict[str, CampaignTask] = {}
    campaigns = [suite.training.campaign, *(c.campaign for c in suite.conditions)]
    for seed in suite.seeds:
        for campaign in campaigns:
            scaled = campaign.scaled(suite.fraction)
            key = scaled.key(seed)
            tasks.setdefault(
                key, CampaignTask(scaled.plan, out / "campaigns", key, scaled.rig, seed, stamp)
            )
    return tasks


def _run(
    suite: Suite,
    out: Path,
    stamp: str,
    eng: Engine,
    tell: Callable[[str], None],
    result: BenchmarkResult,
) -> None:
    from punctures.apps.reproduce import scaled_recipe
    from punctures.apps.train_runs import train_task
    from punctures.datasets.build import build_dataset
    from punctures.datasets.catalog import code_version

    t0 = time.perf_counter()
    version = code_version()  # before the run: what a later edit of the tree cannot change
    tasks = _campaign_tasks(suite, out, stamp)
    unique = list(tasks.values())

    def folder(campaign: Campaign, seed: int) -> str:
        return campaign.scaled(suite.fraction).key(seed)

    (out / "campaigns").mkdir(exist_ok=True)
    shutil.rmtree(out / "campaigns" / PARTIAL, ignore_errors=True)  # what a stopped run left
    todo = [t for t in unique if not (out / "campaigns" / t.name / MANIFEST).is_file()]
    result.campaigns = len(unique)
    tell(
        f"campaigns: {len(unique) - len(todo)} of {len(unique)} already complete in {out / 'campaigns'}"
    )
    for k, done in enumerate(eng.map(record_task, todo), start=1):
        result.recorded += int(done.recorded)
        tell(
            f"campaign {k}/{len(todo)} recorded: {done.name} ({done.episodes} episodes, {done.seconds:.1f} s)"
        )
    result.seconds["record"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    catalog = out / "catalog.yaml"

    built_refs: dict[str, str] = {}

    def build(recipe: Any, task: CampaignTask) -> str:
        """The dataset of `recipe` on one campaign, built once (named by both)."""
        recipe = scaled_recipe(recipe) if suite.fraction < 1.0 else recipe
        name = f"{recipe.name[:50]}-{_digest([task.name, recipe.sha256()])}"
        if name not in built_refs:
            built = build_dataset(
                recipe, [out / "campaigns" / task.name], VERSION, catalog, name=name
            )
            tell(f"dataset {built.entry.ref}: {built.entry.rows} episodes ({built.status})")
            built_refs[name] = built.entry.ref
        return built_refs[name]

    train_refs = {
        s: build(suite.training.recipe, tasks[folder(suite.training.campaign, s)])
        for s in suite.seeds
    }
    test_refs = {
        (c.name, s): f"{build(c.recipe, tasks[folder(c.campaign, s)])}:{c.split}"
        for s in suite.seeds
        for c in suite.conditions
    }
    result.seconds["datasets"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    config_id = config_digest(suite.train_config)
    train_tasks = [
        TrainTask(
            train_refs[s],
            None,
            catalog.absolute(),
            replace(suite.train_config, seed=s),
            out / "models",
            f"{train_refs[s].split('@')[0]}-{config_id}-seed{s:04d}",
        )
        for s in suite.seeds
    ]
    (out / "models").mkdir(exist_ok=True)
    shutil.rmtree(out / "models" / PARTIAL, ignore_errors=True)
    missing = [t for t in train_tasks if not _trained(t, tell)]
    result.models_reused = len(train_tasks) - len(missing)
    for trained in eng.map(train_task, missing):
        result.trained += 1
        tell(
            f"training {result.trained}/{len(missing)} complete: {trained.name} "
            f"({trained.seconds:.1f} s)"
        )
    result.seconds["train"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    score_tasks = [
        ScoreTask(
            t.out / t.name,
            catalog.absolute(),
            s,
            tuple((c.name, test_refs[(c.name, s)]) for c in suite.conditions),
        )
        for s, t in zip(suite.seeds, train_tasks, strict=True)
    ]
    columns: dict[str, list[Any]] = {k: [] for k in _COLUMNS}
    for rows in eng.map(score_task, score_tasks):
        for column in _COLUMNS:
            columns[column] += rows[column]
    detector_keys = list(dict.fromkeys(columns["detector"]))
    meta = {
        "suite": suite.to_dict(),
        "seeds": list(suite.seeds),
        "conditions": [c.name for c in suite.conditions],
        "detector_keys": detector_keys,
        "code_version": version,
        "created_utc": stamp,
        "campaigns": {
            c.name: {str(s): tasks[folder(c.campaign, s)].name for s in suite.seeds}
            for c in suite.conditions
        },
        "training": {
            str(s): {"dataset": train_refs[s], "models": t.name}
            for s, t in zip(suite.seeds, train_tasks, strict=True)
        },
    }
    result.seconds["score"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    result.board = _land_leaderboard(out, columns, meta)
    result.seconds["leaderboard"] = time.perf_counter() - t0
    if suite.timing is not None:
        result.timing = _timing(suite, out, eng, tell)


def _land_leaderboard(
    out: Path, columns: dict[str, list[Any]], meta: dict[str, Any]
) -> dict[str, Any]:
    """Write the leaderboard into a hidden folder, then swap it for the old one whole."""
    final = out / "leaderboard"
    tmp = out / f".leaderboard.new-{os.getpid()}"
    old = out / f".leaderboard.old-{os.getpid()}"
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir()
    try:
        board = write_leaderboard(tmp, columns, meta)
        if final.exists():
            os.rename(final, old)
        os.rename(tmp, final)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
        shutil.rmtree(old, ignore_errors=True)
    return board


def _timing(suite: Suite, out: Path, eng: Engine, tell: Callable[[str], None]) -> Any:
    """Hand the suite's `timing:` section to the sweep-timing study, into OUT/timing/
    (written whole); one already there with the same settings (its timing.json) is kept."""
    import importlib

    from punctures.apps.benchmark.suite import TIMING_MODULE, timing_settings

    final = out / "timing"
    settings = timing_settings(suite.timing)
    done = final / "timing.json"
    wanted = json.loads(json.dumps(settings.to_dict()))
    if done.is_file() and json.loads(done.read_text(encoding="utf-8")).get("settings") == wanted:
        tell(f"sweep-timing study: {final} already complete with these settings")
        return None
    shutil.rmtree(final, ignore_errors=True)
    study = importlib.import_module(TIMING_MODULE)
    with folder_in_place(final, "timing") as tmp:
        return study.run_timing_study(settings, tmp, engine=eng, say=tell)
