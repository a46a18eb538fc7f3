"""`punctures record PLAN --out DIR`: run a campaign plan on a rig into MCAP files."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import typer

from punctures.cli.options import (
    VIEW_OPTION,
    VIEW_TO_OPTION,
    condition_from_options,
    echo_json,
    live_note,
    live_target,
    live_view,
)
from punctures.errors import InvalidInput
from punctures.progress import open_progress
from punctures.recorder.plans import BUILTIN_PLANS, load_plan


def record(
    plan: str = typer.Argument(
        ..., help=f"A plan YAML file or a built-in plan: {', '.join(BUILTIN_PLANS)}."
    ),
    out: Path = typer.Option(
        ..., "--out", help="Campaign folder: plan, manifest and session files."
    ),
    rig: str = typer.Option(
        "sim", "--rig", help="'sim', 'sim:profile=NAME|FILE' (a rig profile) or 'serial:PORT'."
    ),
    seed: int | None = typer.Option(
        None,
        "--seed",
        min=0,
        help="Seed of the simulated rig (default 0; on --resume, the campaign's).",
    ),
    resume: bool = typer.Option(
        False, "--resume", help="Continue the campaign in --out in a new file."
    ),
    realtime: bool = typer.Option(
        False, "--realtime", help="Pace the simulated rig at wall-clock speed, as hardware runs."
    ),
    puncture: list[str] = typer.Option(
        [], "--puncture", help="CHAMBER:DIAMETER_MM for blocks that set no condition (repeatable)."
    ),
    contact: bool = typer.Option(
        False, "--contact", help="Tip contact for blocks that set no condition."
    ),
    limit: int | None = typer.Option(
        None, "--limit", min=1, help="Stop after this many episodes (resume later with --resume)."
    ),
    view: bool = VIEW_OPTION,
    view_to: str | None = VIEW_TO_OPTION,
    json: bool = typer.Option(False, "--json", help="Print a machine-readable summary on stdout."),
) -> None:
    """Run a campaign plan, writing one MCAP file per session into --out with the plan beside it.

    With --view the episodes appear in rerun as they are written, laid out as `punctures
    view` lays out the finished folder; recording never waits for the viewer."""
    from punctures.recorder.campaign_dir import read_manifest
    from punctures.recorder.runner import record_campaign

    p = load_plan(plan)
    if puncture or contact:
        if not p.open_conditions:
            raise InvalidInput(
                "--puncture" if puncture else "--contact",
                f"every block of plan {p.name!r} sets its own condition; drop the option or "
                "remove `condition` from the blocks it should apply to",
            )
        p = p.with_condition(condition_from_options(puncture, contact))
    else:
        p = p.with_condition(None)
    target = live_target(view, view_to)
    if seed is None:
        manifest = read_manifest(out) if resume and out.is_dir() else None
        seed = int(manifest["seed"]) if manifest else 0
    with open_progress() as shown, live_view(target, p.name) as live:
        result = record_campaign(
            p,
            out,
            rig_spec=rig,
            seed=seed,
            resume=resume,
            realtime=realtime,
            limit=limit,
            progress=shown,
            observer=live.offer if live else None,
        )
    complete = result.done_before + result.recorded
    summary: dict[str, Any] = {
        "folder": str(result.folder),
        "session_file": str(result.session_file) if result.session_file else None,
        "planned": result.planned,
        "complete": complete,
        "recorded_now": result.recorded,
        "interrupted": result.interrupted,
        "imu_messages": result.imu_messages,
        "elapsed_s": round(result.elapsed_s, 3),
    }
    if result.pace is not None:
        summary["realtime_max_late_ms"] = round(result.pace.max_late_ms, 3)
        summary["realtime_scheduling"] = result.pace.scheduling
    if live is not None:
        summary["live_view"] = live.stats.to_dict()
    if json:
        echo_json(summary)
    else:
        left = result.planned - complete
        typer.echo(
            f"{complete} of {result.planned} episodes complete in {result.folder}"
            + (f"; {left} left, continue with --resume" if left else "")
        )
        if live is not None:
            typer.echo(live_note(live), err=True)
    if result.interrupted:
        raise typer.Exit(130)
