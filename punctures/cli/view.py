"""`punctures view SOURCE (--save FILE.rrd | --spawn | --serve)`: look at episodes in rerun."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

import typer

from punctures.cli.options import echo_json
from punctures.errors import InvalidInput
from punctures.progress import open_progress


def view(
    source: str = typer.Argument(
        ...,
        help="An .mcap file or campaign folder, a dataset split NAME@VERSION[:split] "
        "(split defaults to test), a .parquet split file, or a report folder.",
    ),
    save: Path | None = typer.Option(None, "--save", help="Write the view to FILE.rrd."),
    spawn: bool = typer.Option(False, "--spawn", help="Open it in the native rerun viewer."),
    serve: bool = typer.Option(
        False, "--serve", help="Serve it over gRPC with the web viewer; prints the address."
    ),
    chamber: list[int] = typer.Option(
        [], "--chamber", help="Only this chamber under test (repeatable)."
    ),
    working: bool = typer.Option(False, "--working", help="Only working episodes."),
    punctured: bool = typer.Option(False, "--punctured", help="Only punctured episodes."),
    diameter: list[float] = typer.Option(
        [], "--diameter", help="Only this puncture diameter in mm (repeatable; 0: none)."
    ),
    contact: bool | None = typer.Option(
        None, "--contact/--no-contact", help="Only episodes with (without) tip contact."
    ),
    episode: list[str] = typer.Option(
        [],
        "--episode",
        help="Only this episode id, or its last parts such as session-0001/17 (repeatable).",
    ),
    limit: int | None = typer.Option(None, "--limit", help="At most N episodes, in source order."),
    overlay: int = typer.Option(
        25, "--overlay", help="Episodes per class overlaid in each chamber tab."
    ),
    catalog: Path | None = typer.Option(
        None,
        "--catalog",
        help="Dataset catalog (default: catalog.yaml here, else the repository's; a report uses the one beside it).",
    ),
    web_port: int = typer.Option(9090, "--web-port", help="--serve: HTTP port of the web viewer."),
    grpc_port: int = typer.Option(
        9876, "--grpc-port", help="--serve: gRPC port of the data server."
    ),
    bind: str = typer.Option(
        "127.0.0.1",
        "--bind",
        metavar="ADDRESS",
        help="--serve: the address both servers listen on (default: this machine only; "
        "0.0.0.0 exposes every recording viewed to the network).",
    ),
    json: bool = typer.Option(
        False, "--json", help="Print what was shown and where as JSON on stdout."
    ),
) -> None:
    """Show episodes in rerun: IMU traces with units, valve pulses as executed, pressure and
    tip force when recorded, labels; working vs punctured overlaid per chamber; for a report,
    every test episode's score against its thresholds, misclassified marked, and severity.

    With no display, --save works everywhere; open the file with `rerun FILE.rrd`.
    """
    from punctures.viewer.filters import EpisodeFilter
    from punctures.viewer.sources import load_source
    from punctures.viewer.view import (
        LOOPBACK,
        RERUN_VERSION,
        Output,
        check_bind,
        is_exposed,
        save_view,
        serve_view,
        spawn_view,
    )

    if working and punctured:
        raise InvalidInput("--working/--punctured", "give one of them, or neither for both")
    if overlay < 1:
        raise InvalidInput("--overlay", f"{overlay} is not a positive number of episodes")
    out = Output(
        save=save, spawn=spawn, serve=serve, web_port=web_port, grpc_port=grpc_port
    ).check()
    if bind != LOOPBACK and not serve:
        raise InvalidInput("--bind", "applies to --serve only")
    check_bind(bind)
    flt = EpisodeFilter(
        chambers=tuple(chamber),
        label="working" if working else "punctured" if punctured else None,
        diameters_mm=tuple(diameter),
        contact=contact,
        episodes=tuple(episode),
        limit=limit,
    )
    data = load_source(source, flt, catalog)
    for note in data.notes:
        typer.echo(f"note: {note}", err=True)
    summary: dict[str, Any] = {
        "source": source,
        "kind": data.kind,
        "title": data.title,
        "episodes": len(data.episodes),
        "notes": data.notes,
        "rerun_version": RERUN_VERSION,
    }
    with open_progress() as shown:
        bar = shown.task("logged", len(data.episodes), "episodes")

        def progress(done: int, total: int) -> None:
            bar.update(done, total)

        if out.save is not None:
            save_view(data, out.save, overlay, progress)
            bar.close()
            summary["saved"] = str(out.save)
        elif out.spawn:
            spawn_view(data, overlay, progress)
            bar.close()
            summary["spawned"] = True
        else:
            if is_exposed(bind):
                shown.say(
                    f"warning: --bind {bind}: the viewer and the data server are reachable from "
                    "other machines, which can read every recording viewed; no password protects them"
                )

            def ready(addresses: dict[str, str]) -> None:
                bar.close()
                shown.close()  # the view is logged; the bars end before serving
                if json:
                    echo_json({**summary, **addresses})
                    sys.stdout.flush()

            say = (lambda line: typer.echo(line, err=True)) if json else typer.echo
            serve_view(
                data,
                say,
                out.web_port,
                out.grpc_port,
                overlay,
                bind=bind,
                progress=progress,
                ready=ready,
            )
            return
    if json:
        echo_json(summary)
    elif out.save is not None:
        typer.echo(f"saved {len(data.episodes)} episodes of {data.title} to {out.save}")
        typer.echo(f"open it with: rerun {out.save}   (rerun viewer {RERUN_VERSION})")
    else:
        typer.echo(f"sent {len(data.episodes)} episodes of {data.title} to the rerun viewer")
