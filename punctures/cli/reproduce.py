"""`punctures reproduce`: record, build, train, evaluate on the simulated rig."""

from __future__ import annotations

from pathlib import Path

import typer

from punctures.cli.models import print_table
from punctures.cli.options import echo_json
from punctures.progress import open_progress


def reproduce(
    out: Path = typer.Option(
        ..., "--out", help="Folder for recordings, catalog, models and report."
    ),
    quick: bool = typer.Option(False, "--quick", help="A small version: a tenth of the episodes."),
    seed: int = typer.Option(0, "--seed", min=0, help="Seed of the simulated rig."),
    profile: str | None = typer.Option(
        None,
        "--profile",
        help="Rig profile of the simulated rig: a built-in name or a YAML file "
        "(default: `paper-calibrated`, fitted to the paper's Dataset 1; `uncalibrated` is "
        "the simulator's own values).",
    ),
    json: bool = typer.Option(
        False,
        "--json",
        help="Print the report's side-by-side table, its folder and the stage times as JSON.",
    ),
) -> None:
    """The paper's whole job on the simulated rig, and its table beside the paper's."""
    from punctures.recorder.sim.profiles import load_profile

    if profile is not None:
        load_profile(profile)  # refused at once, before the pipeline (torch) is imported
    from punctures.apps.report import side_by_side, side_by_side_records
    from punctures.apps.reproduce import reproduce as run

    with open_progress() as shown:
        evaluation, report, times = run(
            out, quick=quick, seed=seed, profile=profile, progress=shown
        )
    rows = side_by_side(evaluation)
    if json:
        echo_json(
            {
                "out": str(out),
                "report": str(report),
                "quick": quick,
                "seed": seed,
                "simulated": evaluation.simulated,
                "stage_seconds": {k: round(v, 3) for k, v in times.items()},
                "results": side_by_side_records(rows),
            }
        )
        return
    print_table(rows, evaluation.simulated)
    typer.echo(f"report: {report}")
    typer.echo("stage times: " + ", ".join(f"{k} {v:.1f} s" for k, v in times.items()))
