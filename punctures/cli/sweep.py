"""`punctures sweep PLAN --seeds 0-7 --out DIR`: many simulated campaigns, in parallel."""

from __future__ import annotations

from pathlib import Path

import typer

from punctures.cli.options import (
    CLUSTER_OPTION,
    SCHEDULER_FILE_OPTION,
    WORKERS_OPTION,
    cluster_spec,
    echo_json,
)
from punctures.recorder.plans import BUILTIN_PLANS, load_plan


def sweep(
    plan: str = typer.Argument(
        ..., help=f"A plan YAML file or a built-in plan: {', '.join(BUILTIN_PLANS)}."
    ),
    seeds: str = typer.Option(
        ..., "--seeds", help="Seeds of the simulated rig: 0-7, 3 or 0,2,5-9 (one campaign each)."
    ),
    out: Path = typer.Option(
        ..., "--out", help="Sweep folder: sweep.yaml and one campaign folder per task."
    ),
    rig: list[str] = typer.Option(
        ["sim"], "--rig", help="Simulated rig spec (repeatable: every seed on every spec)."
    ),
    resume: bool = typer.Option(
        False, "--resume", help="Record the campaigns a stopped sweep in --out has not finished."
    ),
    workers: int | None = WORKERS_OPTION,
    cluster: str | None = CLUSTER_OPTION,
    scheduler_file: Path | None = SCHEDULER_FILE_OPTION,
    json: bool = typer.Option(False, "--json", help="Print a machine-readable summary on stdout."),
) -> None:
    """Record PLAN once per seed and rig spec: one campaign per task, on a Dask cluster.

    Campaign folders land whole; their bytes do not depend on the workers."""
    from punctures.progress import open_progress
    from punctures.recorder.sweep import Sweep, parse_seeds, run_sweep

    spec = cluster_spec(workers, cluster, scheduler_file)
    p = load_plan(plan).with_condition(None)
    with open_progress() as shown:
        result = run_sweep(
            Sweep(p, parse_seeds(seeds), tuple(rig)), out, spec, resume=resume, say=shown
        )
    if json:
        echo_json(result.to_dict())
    else:
        left = result.campaigns - len(result.done)
        typer.echo(
            f"{len(result.done)} of {result.campaigns} campaigns complete in {out}"
            + (f"; {left} left, continue with --resume" if left else "")
        )
    if result.interrupted:
        raise typer.Exit(130)
