"""`punctures recordings ...`: look at recorded sessions and campaigns."""

from __future__ import annotations

from pathlib import Path

import typer

from punctures.cli.options import echo_json
from punctures.errors import EXIT_DAMAGED

app = typer.Typer(
    help="Describe and check recorded sessions and campaign folders.", no_args_is_help=True
)


@app.command()
def check(
    path: Path = typer.Argument(..., help="A session .mcap file or a campaign folder."),
    json: bool = typer.Option(
        False, "--json", help="Print the report as JSON on stdout (a summary; see --episodes)."
    ),
    episodes: bool = typer.Option(
        False, "--episodes", help="With --json: list every episode id, not counts and ranges."
    ),
) -> None:
    """Report complete and incomplete episodes, dropped or duplicated samples, gaps and rate.

    Reads whole and truncated files (a truncated file is normal after a crash). Exits 1
    when anything is damaged that no later session re-recorded.
    """
    from punctures.recorder.check import check_path, format_report

    report = check_path(path)
    if json:
        echo_json(report.to_dict(episodes=episodes))
    else:
        typer.echo(format_report(report))
    if not report.ok:
        raise typer.Exit(EXIT_DAMAGED)


@app.command()
def info(
    path: Path = typer.Argument(..., help="A session .mcap file or a campaign folder."),
    json: bool = typer.Option(False, "--json", help="Print the description as JSON on stdout."),
) -> None:
    """Describe a recording as `mcap info` does: size, compression, start, end and
    duration, messages per topic, episodes. Reads cut files up to the cut."""
    from punctures.recorder.info import format_info, recording_info

    described = recording_info(path)
    if json:
        echo_json(described.to_dict())
    else:
        typer.echo(format_info(described))


@app.command()
def layout(
    path: Path | None = typer.Argument(
        None, help="A recording or campaign folder to fit the layout to (its chamber count)."
    ),
    out: Path | None = typer.Option(None, "--out", help="Write the layout here (default: stdout)."),
    as_json: bool = typer.Option(
        False, "--json", help="With --out: print what was written as JSON on stdout."
    ),
) -> None:
    """Write the Foxglove layout for recordings: IMU in SI units, pressure, tip force,
    valves and episodes (import it in Foxglove or Lichtblick; docs/viewer.md)."""
    from punctures.datasets.catalog import write_atomic
    from punctures.errors import InvalidInput
    from punctures.recorder.kinds import N_CHAMBERS
    from punctures.viewer.foxglove import chambers_of, layout_json

    chambers = chambers_of(path) if path is not None else N_CHAMBERS
    text = layout_json(chambers)
    if out is None:
        typer.echo(text, nl=False)  # the layout is JSON already, with or without --json
        return
    if not out.parent.is_dir():
        raise InvalidInput("--out", f"{out.parent} is not a folder; create it or give another path")
    write_atomic(out, text.encode())
    if as_json:
        echo_json({"layout": str(out), "chambers": chambers, "bytes": len(text.encode())})
    else:
        typer.echo(f"wrote {out}", err=True)


@app.command()
def ros2(
    path: Path = typer.Argument(..., help="A session .mcap file."),
    out: Path = typer.Option(..., "--out", help="The ROS 2 copy to write (a new .mcap file)."),
    as_json: bool = typer.Option(
        False, "--json", help="Print the copy's path and messages per topic as JSON on stdout."
    ),
) -> None:
    """Write a copy of a session in ROS 2 messages and SI units (sensor_msgs Imu,
    FluidPressure, JointState), which `rerun mcap convert` and Foxglove plot as they are."""
    from punctures.errors import InvalidInput
    from punctures.viewer.ros2 import export

    if not path.is_file():
        raise InvalidInput(str(path), "no such session file; give a session-NNNN.mcap")
    counts = export(path, out)
    if as_json:
        echo_json({"copy": str(out), "messages": dict(counts)})
    else:
        typer.echo(f"wrote {out}: " + ", ".join(f"{t} {n}" for t, n in counts.items()), err=True)
