"""Many trainings at once (`punctures train --configs FILE --seeds 0-4`): a study of
detector configurations and seeds, one training per task on the execution layer.

    OUT/<config>-seed0003/      one models folder per (configuration, seed), as
                                `punctures train` writes (manifest.json, cards, weights)
    OUT/.partial/               trainings being written (gone when the study ends)

A configuration file names the configurations, each the fields of `TrainConfig` that
differ from the defaults (the paper's):

    configs:
      paper: {}
      ten-features: {n_features: 10}
      forest-only: {detectors: [iforest], selections: [ttest], quantile: 0.995}

Each task trains one (configuration, seed) and writes its models folder under
`.partial/`, renamed into place only when every file is written, so a folder in OUT is
whole and a task Dask runs again never leaves two. A training is a function of the
dataset's bytes, the configuration and the seed alone (the autoencoder trains on one
thread with torch's deterministic algorithms, skops files carry no addresses or times),
so OUT holds the same bytes on one worker, on two, or on a cluster.
"""

from __future__ import annotations

import os
import re
import shutil
import socket
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from punctures.cluster import ClusterSpec, Engine, open_engine
from punctures.datasets.catalog import default_catalog_path, verified_split_path
from punctures.errors import InvalidInput
from punctures.pipeline.features import FeatureConventions
from punctures.pipeline.signals import Preparation
from punctures.pipeline.training import TrainConfig, deployable_thresholds
from punctures.progress import ProgressLike, as_progress
from punctures.validate import PARTIAL, check_output_dir, from_mapping, task_folder
from punctures.yamlio import load_yaml

DEFAULT_CONFIG = "default"
_NAME = re.compile(r"[a-z0-9][a-z0-9._-]{0,63}")


def train_config_from(data: Any, where: str) -> TrainConfig:
    """A `TrainConfig` from a mapping of its fields (unknown ones refused, naming them);
    `preparation` and `conventions` are mappings of their own fields."""
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise InvalidInput(where, f"expected a mapping of TrainConfig fields, got {data!r}")
    fields = dict(data)
    if "deployable" in fields:
        raise InvalidInput(
            f"{where}.deployable",
            "a study saves its models, which need their deployable threshold; remove the field",
        )
    for key, cls in (("preparation", Preparation), ("conventions", FeatureConventions)):
        if key in fields:
            fields[key] = from_mapping(cls, fields[key], f"{where}.{key}")
    for key in ("detectors", "selections"):
        if key in fields:
            value = fields[key]
            if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
                raise InvalidInput(f"{where}.{key}", f"expected a list of names, got {value!r}")
            fields[key] = tuple(value)
    return from_mapping(TrainConfig, fields, where)


def load_train_configs(path: Path) -> dict[str, TrainConfig]:
    """The named configurations of a `configs:` file (module docstring), in file order."""
    data = load_yaml(path)
    where = str(path)
    if not isinstance(data, dict) or set(data) != {"configs"}:
        raise InvalidInput(
            where, "expected one key, `configs:`, mapping names to TrainConfig fields"
        )
    configs = data["configs"]
    if not isinstance(configs, dict) or not configs:
        raise InvalidInput(f"{where}: configs", "expected names mapped to TrainConfig fields")
    out: dict[str, TrainConfig] = {}
    for name, fields in configs.items():
        if not isinstance(name, str) or not _NAME.fullmatch(name):
            raise InvalidInput(
                f"{where}: configs",
                f"{name!r} is not a configuration name: lower-case letters, digits, . _ -",
            )
        if isinstance(fields, dict) and "seed" in fields:
            raise InvalidInput(
                f"{where}: configs.{name}.seed",
                "give the seeds with --seeds, not in a configuration",
            )
        out[name] = train_config_from(fields, f"{where}: configs.{name}")
    return out


@dataclass(frozen=True)
class TrainTask:
    """One training of a study: what a worker needs to write `out/name`."""

    detection_ref: str
    severity_ref: str | None
    catalog: Path
    config: TrainConfig
    out: Path
    name: str


@dataclass(frozen=True)
class TrainDone:
    name: str
    seed: int
    thresholds: dict[str, float]  # detector key -> deployable threshold
    seconds: float
    worker: str = ""


def train_task(task: TrainTask) -> TrainDone:
    """Train one (configuration, seed) into `.partial/`, then rename it into place."""
    from punctures.apps.workflow import train
    from punctures.pipeline.model_store import save_models

    me = f"{socket.gethostname()}:{os.getpid()}"
    t0 = time.perf_counter()
    with task_folder(task.out, task.name, "manifest.json") as partial:
        models = train(task.detection_ref, task.severity_ref, task.catalog, task.config, None)
        save_models(models, partial)
    thresholds = deployable_thresholds(models.detectors)
    return TrainDone(task.name, task.config.seed, thresholds, time.perf_counter() - t0, me)


@dataclass
class TrainStudy:
    """What `run_study` did: the trainings that landed, in (configuration, seed) order."""

    folder: Path
    trainings: int
    done: list[TrainDone]
    interrupted: bool = False
    workers: int = 1
    where: str = "this process"

    def to_dict(self) -> dict[str, Any]:
        return {
            "folder": str(self.folder),
            "trainings": self.trainings,
            "complete": len(self.done),
            "interrupted": self.interrupted,
            "workers": self.workers,
            "where": self.where,
            "models": {
                d.name: {"seed": d.seed, "deployable_thresholds": d.thresholds} for d in self.done
            },
        }


def study_tasks(
    detection_ref: str,
    severity_ref: str | None,
    catalog: Path | None,
    configs: dict[str, TrainConfig],
    seeds: tuple[int, ...],
    out: Path,
) -> list[TrainTask]:
    """One task per (configuration, seed), configuration by configuration; the datasets
    are checked here, in this process, before anything is written or sent."""
    path = (catalog or default_catalog_path()).absolute()
    verified_split_path(detection_ref, path, "train")
    if severity_ref:
        verified_split_path(severity_ref, path, "train")
    tasks = []
    for name, config in configs.items():
        for seed in seeds:
            run = replace(config, seed=seed)
            tasks.append(
                TrainTask(detection_ref, severity_ref, path, run, out, f"{name}-seed{seed:04d}")
            )
    return tasks


def run_study(
    tasks: list[TrainTask],
    out: Path,
    spec: ClusterSpec,
    *,
    say: ProgressLike = None,
    engine: Engine | None = None,
) -> TrainStudy:
    """Every training of `tasks` into `out` (new or empty) on the engine `spec` names (or
    the open `engine` given); Ctrl-C keeps the trainings that landed, whole."""
    shown = as_progress(say)
    tell = shown.say
    check_output_dir("--out", out)
    own = engine is None
    eng = engine or open_engine(spec, tell)
    study = TrainStudy(out, len(tasks), [], workers=eng.workers, where=eng.where)
    try:
        out.mkdir(parents=True, exist_ok=True)
        with shown.task("trained", len(tasks), "models") as bar:
            for done in eng.map(train_task, tasks):
                study.done.append(done)
                tell(
                    f"training {len(study.done)}/{len(tasks)} complete: {done.name} "
                    f"({len(done.thresholds)} detectors, {done.seconds:.1f} s)"
                )
                bar.advance()
    except KeyboardInterrupt:
        study.interrupted = True
    finally:
        if own:
            eng.close()
        shutil.rmtree(out / PARTIAL, ignore_errors=True)
    return study
