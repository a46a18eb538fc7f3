"""`punctures train` and `punctures evaluate`: the paper's detectors and severity model."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import typer

from punctures.cli.options import (
    CLUSTER_OPTION,
    SCHEDULER_FILE_OPTION,
    WORKERS_OPTION,
    cluster_spec,
    echo_json,
)
from punctures.errors import InvalidInput
from punctures.progress import open_progress
from punctures.validate import check_output_dir

CATALOG = typer.Option(
    None,
    "--catalog",
    help="catalog.yaml to resolve NAME@VERSION (default: ./catalog.yaml, else the repository's).",
)


def train(
    dataset: str = typer.Argument(
        ..., help="Detection dataset NAME@VERSION (its train split), e.g. dataset1@1.0.0."
    ),
    out: Path = typer.Option(..., "--out", help="Folder for the trained models."),
    severity: str = typer.Option(
        None, "--severity", help="Severity dataset NAME@VERSION for the severity model."
    ),
    catalog: Path = CATALOG,
    configs: Path | None = typer.Option(
        None,
        "--configs",
        help="YAML file of named training configurations (`configs: {NAME: {FIELD: VALUE}}`): "
        "one models folder per configuration and seed in --out.",
    ),
    seeds: str | None = typer.Option(
        None, "--seeds", help="Training seeds, e.g. 0-4 or 0,3: one models folder per seed."
    ),
    workers: int | None = WORKERS_OPTION,
    cluster: str | None = CLUSTER_OPTION,
    scheduler_file: Path | None = SCHEDULER_FILE_OPTION,
    json: bool = typer.Option(False, "--json", help="Print the trained models' summary as JSON."),
) -> None:
    """Train the detectors on working episodes of the train split (and the severity model).

    With --configs or --seeds, one training per (configuration, seed), on a Dask cluster."""
    from punctures.apps import workflow
    from punctures.pipeline.model_store import save_models

    spec = cluster_spec(workers, cluster, scheduler_file)
    if configs is not None or seeds is not None:
        _train_study(dataset, out, severity, catalog, configs, seeds, spec, json)
        return
    if workers is not None or cluster is not None or scheduler_file is not None:
        option = (
            "--workers" if workers is not None else "--cluster" if cluster else "--scheduler-file"
        )
        raise InvalidInput(
            option, "one training runs in this process; give --seeds or --configs to train several"
        )
    check_output_dir("--out", out)
    with open_progress() as shown:
        models = workflow.train(dataset, severity, catalog, progress=shown)
        shown.say(f"saving the models into {out}")
        save_models(models, out)
    summary = {
        "models": str(out),
        "dataset": models.dataset,
        "detectors": {
            t.key: {
                "deployable_threshold": t.threshold,
                "features": list(t.selection.names) if t.selection else "response ratios",
            }
            for t in models.detectors
        },
        "severity": None
        if models.severity is None
        else {"t_min_s": models.severity.t_min_, "t_max_s": models.severity.t_max_},
    }
    if json:
        echo_json(summary)
    else:
        typer.echo(
            f"trained {len(models.detectors)} detectors{' and the severity model' if models.severity else ''} into {out}"
        )


def _train_study(
    dataset: str,
    out: Path,
    severity: str | None,
    catalog: Path | None,
    configs: Path | None,
    seeds: str | None,
    spec: Any,
    json: bool,
) -> None:
    """`train --configs/--seeds`: the trainings of a study (apps/train_runs.py)."""
    from punctures.apps.train_runs import (
        DEFAULT_CONFIG,
        load_train_configs,
        run_study,
        study_tasks,
    )
    from punctures.pipeline.training import TrainConfig
    from punctures.recorder.sweep import parse_seeds

    check_output_dir("--out", out)
    named = load_train_configs(configs) if configs else {DEFAULT_CONFIG: TrainConfig()}
    tasks = study_tasks(
        dataset, severity, catalog, named, parse_seeds(seeds) if seeds else (0,), out
    )
    with open_progress() as shown:
        study = run_study(tasks, out, spec, say=shown)
    if json:
        echo_json(study.to_dict())
    else:
        typer.echo(f"{len(study.done)} of {study.trainings} trainings complete in {out}")
    if study.interrupted:
        raise typer.Exit(130)


def evaluate(
    models: Path = typer.Argument(..., help="Folder written by `punctures train`."),
    on: list[str] = typer.Option(
        ...,
        "--on",
        help="NAME@VERSION[:split][=THRESH] to evaluate on (test split by default); repeat. "
        "THRESH is the paper rule's multiplier of the batch mean (e.g. dataset3@1.0.0=1.6); "
        "without it, the recipe's parameters.paper_thresh, else 0.4.",
    ),
    report: Path = typer.Option(
        ..., "--report", help="Folder for report.md, metrics.json and figures."
    ),
    catalog: Path = CATALOG,
    json: bool = typer.Option(
        False, "--json", help="Print metrics.json's side-by-side table on stdout."
    ),
) -> None:
    """Evaluate trained models and write the report beside the paper's numbers."""
    from punctures.apps import workflow
    from punctures.apps.report import side_by_side, side_by_side_records, write_report
    from punctures.pipeline.evaluation import EvaluationTarget
    from punctures.pipeline.model_store import load_models

    targets = [EvaluationTarget.parse(text) for text in on]
    loaded = load_models(models)
    check_output_dir("--report", report)
    with open_progress() as shown:
        evaluation = workflow.evaluate(loaded, targets, catalog, progress=shown)
        shown.say(f"writing the report into {report}")
        path = write_report(evaluation, report)
    rows = side_by_side(evaluation)
    if json:
        echo_json(side_by_side_records(rows))
        return
    print_table(rows, evaluation.simulated)
    typer.echo(f"report: {path}")


def print_table(rows: list[tuple[str, str, str, str]], simulated: bool) -> None:
    for result, paper, paper_rule, deployable in rows:
        typer.echo(
            f"{result}\n    paper:                 {paper}\n    this run (paper rule): {paper_rule}\n    this run (deployable): {deployable}"
        )
    if simulated:
        typer.echo("Simulated-rig numbers are simulator results, not results of a real actuator.")
