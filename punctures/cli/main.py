"""Entry point of the `punctures` command.

Sub-commands live in their own modules and are added here. A `PuncturesError` raised
anywhere below becomes one line on stderr and its exit code (docs/design.md, "Conventions").
"""

from __future__ import annotations

import sys

import typer
from typer._click import exceptions as click_errors  # typer 0.29 vendors click

from punctures.cli import (
    benchmark,
    datasets,
    diagnose,
    models,
    record,
    recordings,
    reproduce,
    rig,
    sim,
    sweep,
)
from punctures.cli import view as view_cmd
from punctures.errors import PuncturesError

app = typer.Typer(
    name="punctures",
    help="Record, publish, detect and inspect punctures in multi-chamber pneumatic soft actuators.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    context_settings={"help_option_names": ["-h", "--help"]},
)
app.add_typer(rig.app, name="rig")
app.add_typer(datasets.app, name="datasets")
app.command(name="reproduce")(reproduce.reproduce)
app.command(name="train")(models.train)
app.command(name="evaluate")(models.evaluate)
app.command(name="record")(record.record)
app.command(name="sweep")(sweep.sweep)
app.command(name="benchmark")(benchmark.benchmark)
app.add_typer(recordings.app, name="recordings")
app.add_typer(sim.app, name="sim")
app.command(name="view")(view_cmd.view)
app.command(name="diagnose")(diagnose.diagnose)
app.command(name="recover")(diagnose.recover)


def _version(value: bool) -> None:
    if value:
        from punctures import __version__

        typer.echo(f"punctures {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    version: bool = typer.Option(
        False, "--version", callback=_version, is_eager=True, help="Print the version and exit."
    ),
) -> None:
    """Record, publish, detect and inspect punctures in multi-chamber pneumatic soft actuators."""


def main(argv: list[str] | None = None) -> None:
    """Run the CLI; user mistakes end as `error: <what>: <why>` and exit 1 or 2.

    Usage mistakes (a missing option, a value of the wrong type, an unknown command) are
    click's; they get the same one line, naming the command's `--help`, instead of
    click's boxed usage text."""
    try:
        code = app(args=argv, prog_name="punctures", standalone_mode=False)
    except PuncturesError as err:
        typer.echo(f"error: {err}", err=True)
        sys.exit(err.exit_code)
    except click_errors.NoArgsIsHelpError as err:
        typer.echo(err.format_message(), err=True)
        sys.exit(2)
    except click_errors.UsageError as err:
        command = err.ctx.command_path if err.ctx is not None else "punctures"
        typer.echo(f"error: {err.format_message()} (see `{command} --help`)", err=True)
        sys.exit(err.exit_code)
    except click_errors.ClickException as err:
        typer.echo(f"error: {err.format_message()}", err=True)
        sys.exit(err.exit_code)
    except OSError as err:  # a path no earlier check caught: still one line, exit 2
        where = f"{err.filename}: " if err.filename else ""
        typer.echo(f"error: {where}{err.strerror or err}; check the path", err=True)
        sys.exit(2)
    except typer.Abort:
        typer.echo("error: interrupted", err=True)
        sys.exit(130)
    sys.exit(code if isinstance(code, int) else 0)


if __name__ == "__main__":
    main()
