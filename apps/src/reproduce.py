"""`punctures reproduce`: the paper's whole job on the simulated rig, end to end.

1. record the four built-in plans (`paper-dataset1`, `-dataset2`, `-dataset3`,
   `-severity`) on the simulated rig into `DIR/recordings/<plan>/`;
2. build the four built-in recipes into the catalog `DIR/catalog.yaml` as version 1.0.0;
3. train the detectors on Dataset 1's training split and the severity model on the
   severity set's, into `DIR/models/`;
4. evaluate on the test splits, each with the paper's threshold multiplier its recipe
   carries (`parameters.paper_thresh`), and write `DIR/report/` (report.md,
   metrics.json, figures).

The simulated rig runs on one rig profile (`profile`, a built-in name or a YAML file;
`paper-calibrated` by default, `uncalibrated` for the simulator's own values), which the
recordings, the catalog and the report name with its sha256. Rerunning into the same DIR reuses what is complete (recordings resume with
the same seed and profile, identical dataset builds are recognised). `quick` scales every plan to a tenth (at least one
episode per chamber and case) and lowers the recipes' required counts accordingly.
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path

from punctures.apps import workflow
from punctures.apps.report import Evaluation, write_report
from punctures.datasets.build import build_dataset
from punctures.datasets.recipes import Recipe, Requirements, load_recipe
from punctures.errors import InvalidInput
from punctures.pipeline.evaluation import EvaluationTarget
from punctures.pipeline.model_store import save_models
from punctures.progress import Progress, ProgressLike, Task, as_progress
from punctures.recorder.plans import Plan, load_plan
from punctures.recorder.runner import record_campaign
from punctures.recorder.sim.profiles import load_profile

PLANS = ("paper-dataset1", "paper-dataset2", "paper-dataset3", "paper-severity")
# the built-in recipes built from the plans, in the plans' order; each detection recipe
# carries the paper's `thresh` for its test split (`parameters.paper_thresh`)
RECIPES = ("dataset1", "dataset2", "dataset3", "severity")
# what a reproduce folder holds: rerunning into one reuses it, anything else is refused
_OWN = {"recordings", "catalog.yaml", "catalog.yaml.lock", "models", "report", *RECIPES}
VERSION = "1.0.0"
# the rig profile `reproduce` records on unless told (a built-in name): the one fitted to
# the paper's Dataset 1 statistics (`punctures sim calibrate`, docs/simulator.md section
# 11), so Datasets 2, 3 and severity are the calibrated simulator's blind predictions;
# `uncalibrated` (DEFAULT_PROFILE, what `--rig sim` is) keeps the simulator's own values
REPRODUCE_PROFILE = "paper-calibrated"
QUICK_FRACTION = 0.1


def scaled(plan: Plan, fraction: float) -> Plan:
    """The plan with every block's repetitions scaled (at least one per chamber)."""
    blocks = tuple(
        dataclasses.replace(
            b, repetitions={c: max(1, round(n * fraction)) for c, n in b.repetitions.items()}
        )
        for b in plan.blocks
    )
    return dataclasses.replace(plan, blocks=blocks)


def scaled_recipe(recipe: Recipe) -> Recipe:
    """The recipe with its required counts lowered for a scaled plan (one episode)."""
    return dataclasses.replace(recipe, require=Requirements(min_episodes=1))


def reproduce(
    out: Path,
    *,
    quick: bool = False,
    seed: int = 0,
    profile: str | None = None,
    progress: ProgressLike = workflow.stderr,
) -> tuple[Evaluation, Path, dict[str, float]]:
    """Run the four stages; returns the evaluation, the report path and stage times (s).
    `progress` counts the stages and, inside each, what the stage counts."""
    shown = as_progress(progress)
    profile = profile or REPRODUCE_PROFILE
    load_profile(profile)  # a bad profile is refused before anything is written
    rig_spec = f"sim:profile={profile}"
    if out.is_dir():
        foreign = sorted(
            p.name for p in out.iterdir() if p.name not in _OWN and not p.name.startswith(".")
        )
        if foreign:
            raise InvalidInput(
                "--out",
                f"{out} holds {', '.join(foreign[:3])}, which `reproduce` did not write; "
                "give a new folder or one an earlier `reproduce` made",
            )
    elif out.exists():
        raise InvalidInput("--out", f"{out} is a file; give a new folder")
    out.mkdir(parents=True, exist_ok=True)
    with shown.task("reproduce", 4, "stages") as stages:
        return _stages(out, quick, seed, rig_spec, shown, stages)


def _stages(
    out: Path, quick: bool, seed: int, rig_spec: str, shown: Progress, stages: Task
) -> tuple[Evaluation, Path, dict[str, float]]:
    times: dict[str, float] = {}
    start = time.perf_counter()
    folders = []
    for name in PLANS:
        plan = load_plan(name)
        if quick:
            plan = scaled(plan, QUICK_FRACTION)
        folder = out / "recordings" / name
        record_campaign(
            plan,
            folder,
            seed=seed,
            rig_spec=rig_spec,
            resume=(folder / "campaign.yaml").exists(),
            progress=shown,
        )
        folders.append(folder)
    times["record"] = time.perf_counter() - start
    stages.advance()

    start = time.perf_counter()
    catalog = out / "catalog.yaml"
    for recipe_name, folder in zip(RECIPES, folders, strict=True):
        recipe = load_recipe(recipe_name)
        if quick:
            recipe = scaled_recipe(recipe)
        result = build_dataset(recipe, [folder], VERSION, catalog, progress=shown)
        shown.say(f"dataset {result.entry.ref}: {result.entry.rows} episodes ({result.status})")
    times["datasets"] = time.perf_counter() - start
    stages.advance()

    start = time.perf_counter()
    models = workflow.train(f"dataset1@{VERSION}", f"severity@{VERSION}", catalog, progress=shown)
    save_models(models, out / "models")
    times["train"] = time.perf_counter() - start
    stages.advance()

    start = time.perf_counter()
    targets = [EvaluationTarget(f"{r}@{VERSION}") for r in RECIPES]
    evaluation = workflow.evaluate(models, targets, catalog, progress=shown)
    if quick:
        evaluation.caveat = (
            "A quick run (`--quick`): every campaign is a tenth of the paper's, so these numbers "
            "are a smoke test on a few episodes, not a reproduction; run without --quick for that."
        )
    report = write_report(evaluation, out / "report")
    times["evaluate"] = time.perf_counter() - start
    stages.advance()
    return evaluation, report, times
