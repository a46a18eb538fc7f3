"""The pipeline's two jobs as functions: train models, evaluate them into a report.

`punctures train`, `punctures evaluate` and `punctures reproduce` are thin layers over
these, so the command line and the Python API do the same thing.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from punctures.apps.report import Evaluation
from punctures.errors import InvalidInput
from punctures.pipeline.data import open_episodes
from punctures.pipeline.episodes import EpisodeSet
from punctures.pipeline.evaluation import (
    EvaluationTarget,
    evaluate_detectors,
    evaluate_severity,
)
from punctures.pipeline.model_store import ModelSet
from punctures.pipeline.severity import SeverityModel
from punctures.pipeline.training import TrainConfig, paper_features, train_detectors
from punctures.progress import ProgressLike, as_progress


def stderr(text: str) -> None:
    print(text, file=sys.stderr, flush=True)


def train(
    detection_ref: str,
    severity_ref: str | None = None,
    catalog: Path | None = None,
    config: TrainConfig | None = None,
    progress: ProgressLike = stderr,
) -> ModelSet:
    """Train detectors on `NAME@VERSION`'s training split (working episodes only) and,
    with `severity_ref`, the severity model on that dataset's training split; `progress`
    gets the steps and counts the fits (`punctures.progress`)."""
    shown = as_progress(progress)
    config = config or TrainConfig()
    train_set, entry = open_episodes(detection_ref, catalog, default_split="train")
    sev = open_episodes(severity_ref, catalog, default_split="train") if severity_ref else None
    shown.say(
        f"training detectors on {train_set.name}: {len(train_set)} episodes, {int((~train_set.is_punctured).sum())} working",
    )
    detectors = train_detectors(train_set, config, shown)
    info = {
        "ref": entry.ref,
        "split": train_set.name,
        "splits_sha256": {s.name: s.sha256 for s in entry.splits},
        # what the rig must match for an online diagnosis to use these models
        "imu_rate_hz": float(train_set.imu_rate_hz),
        # the protocols it was recorded with: a diagnosis sweep must use one of them
        "protocols": sorted({str(p) for p in train_set.protocol}),
        # the model card says whether its numbers are simulator results
        "rig_kinds": sorted({str(k) for k in train_set.extra.get("rig_kind", [])}),
    }
    severity = None
    if sev is not None:
        sev_set, sev_entry = sev
        shown.say(f"training the severity model on {sev_set.name}: {len(sev_set)} episodes")
        severity = SeverityModel(n_features=config.n_features).fit(
            paper_features(sev_set, config), sev_set
        )
        info["severity"] = {
            "ref": sev_entry.ref,
            "split": sev_set.name,
            "splits_sha256": {s.name: s.sha256 for s in sev_entry.splits},
        }
    return ModelSet(config, detectors, severity, info)


def _is_severity_set(episodes: EpisodeSet) -> bool:
    return episodes.pressure_kpa is not None and len(set(episodes.diameter_mm.tolist())) > 2


def evaluate(
    models: ModelSet,
    targets: Sequence[EvaluationTarget | str],
    catalog: Path | None = None,
    simulated: bool | None = None,
    progress: ProgressLike = stderr,
) -> Evaluation:
    """Evaluate on each target (`NAME@VERSION[:split]`, test split by default, with the
    paper rule's multiplier; a plain string is `EvaluationTarget.parse`d): detection sets
    by every detector, the severity set (pressure, several diameters) by the severity model."""
    if not targets:
        raise InvalidInput("--on", "give at least one dataset version, e.g. --on dataset1@1.0.0")
    shown = as_progress(progress)
    detection: dict[str, EpisodeSet] = {}
    thresh: dict[str, float] = {}
    severity = None
    names: dict[str, str] = {}
    recipes: dict[str, str] = {}  # what the report finds the paper's datasets by
    profiles: dict[str, str] = {}  # rig profile name -> sha256, from the catalog's sources
    simulated_data = False
    for target in targets:
        if isinstance(target, str):
            target = EvaluationTarget.parse(target)
        ref = target.ref
        episodes, entry = open_episodes(ref, catalog)
        names[entry.name] = episodes.name
        if isinstance(recipe_name := entry.recipe.get("name"), str):
            recipes[entry.name] = recipe_name
        profiles |= {s.rig_profile: s.rig_profile_sha256 for s in entry.sources if s.rig_profile}
        kinds = episodes.extra.get("rig_kind")  # unknown provenance counts as simulated
        simulated_data |= kinds is None or bool(np.any(kinds == "sim"))
        if _is_severity_set(episodes):
            if models.severity is None:
                raise InvalidInput(
                    ref,
                    "is a severity set but the models have no severity model; train with --severity",
                )
            if target.paper_thresh is not None:
                raise InvalidInput(
                    ref, "is a severity set; a paper threshold applies to detection sets only"
                )
            shown.say(f"severity model on {episodes.name}: {len(episodes)} episodes")
            severity = evaluate_severity(models.severity, episodes, models.config, episodes.name)
        else:
            detection[entry.name] = episodes
            thresh[entry.name] = target.resolved_thresh(entry.recipe)
    shown.say(f"detectors on {', '.join(detection) or 'nothing'}")
    results = evaluate_detectors(models.detectors, detection, models.config, thresh, shown)
    return Evaluation(
        models,
        results,
        severity,
        names,
        simulated_data if simulated is None else simulated,
        recipes=recipes,
        rig_profiles=dict(sorted(profiles.items())),
    )
