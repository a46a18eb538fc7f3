"""Option parsing shared by several commands."""

from __future__ import annotations

import contextlib
import json
from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any

import typer

from punctures.errors import InvalidInput, excerpt
from punctures.recorder.conditions import Condition, parse_puncture
from punctures.yamlio import parse_yaml

if TYPE_CHECKING:
    from punctures.viewer.live import LiveTarget, LiveView


def parse_settings(items: list[str], option: str = "--set") -> dict[str, Any]:
    """`FIELD=VALUE` pairs; values are read as YAML scalars (numbers, true/false, text),
    through the bounded loader; a value that is no YAML stays text."""
    out: dict[str, Any] = {}
    for item in items:
        key, sep, raw = item.partition("=")
        if not sep or not key:
            raise InvalidInput(
                option, f"{excerpt(item)} is not FIELD=VALUE, for example delay_ms=400"
            )
        try:
            out[key] = parse_yaml(raw, option)
        except InvalidInput:
            out[key] = raw
    return out


def condition_from_options(punctures: list[str], contact: bool) -> Condition:
    """The `--puncture CHAMBER:DIAMETER_MM` (repeatable) and `--contact` options."""
    holes: dict[int, float] = {}
    for spec in punctures:
        chamber, diameter = parse_puncture(spec)
        if chamber in holes:
            raise InvalidInput("--puncture", f"chamber {chamber} is given twice")
        holes[chamber] = diameter
    return Condition(punctures=holes, contact=contact)


def echo_json(data: Any) -> None:
    typer.echo(json.dumps(data, indent=2, sort_keys=False))


# The execution layer's options (punctures/cluster.py), the same on every command that
# runs tasks in parallel.
WORKERS_OPTION = typer.Option(
    None,
    "--workers",
    help="Workers of a local Dask cluster (default: one per core; 1 runs in this process).",
)
CLUSTER_OPTION = typer.Option(
    None, "--cluster", help="Address of a running Dask scheduler, e.g. tcp://HOST:8786."
)
SCHEDULER_FILE_OPTION = typer.Option(
    None, "--scheduler-file", help="The scheduler file of a running Dask cluster."
)


def cluster_spec(workers: int | None, cluster: str | None, scheduler_file: Path | None) -> Any:
    """The `ClusterSpec` of `--workers`, `--cluster` and `--scheduler-file` (checked)."""
    from punctures.cluster import ClusterSpec

    return ClusterSpec(workers=workers, address=cluster, scheduler_file=scheduler_file)


# `record --view` and `diagnose --view`: the campaign live in a rerun viewer.
VIEW_OPTION = typer.Option(
    False, "--view", help="Show the episodes live in a rerun viewer while they are recorded."
)
VIEW_TO_OPTION = typer.Option(
    None,
    "--view-to",
    metavar="FILE.rrd|URL",
    help="Stream the live view into FILE.rrd, or to a running viewer at "
    "rerun+http://HOST:PORT/proxy, instead of a viewer of its own.",
)


def live_target(view: bool, view_to: str | None) -> LiveTarget | None:
    """The `--view`/`--view-to` target (checked before anything records), or None."""
    if not view and not view_to:
        return None  # rerun is not imported when nothing is viewed
    from punctures.viewer.live import LiveTarget

    return LiveTarget.from_options(view, view_to)


@contextlib.contextmanager
def live_view(target: LiveTarget | None, title: str) -> Iterator[LiveView | None]:
    """The live view at `target` while the `with` runs (None: no view); closed after,
    so the queued episodes reach the viewer before the command prints its result."""
    if target is None:
        yield None
        return
    from punctures.viewer.live import open_live

    live = open_live(target, title)
    try:
        yield live
    finally:
        live.close()


def live_note(live: LiveView) -> str:
    s = live.stats
    text = f"live view: {s.shown} of {s.offered} episodes shown"
    if s.dropped:
        text += f", {s.dropped} left out while the viewer lagged (all are on disk)"
    if live.error is not None:
        text += f"; the viewer stopped taking data ({live.error})"
    return text
