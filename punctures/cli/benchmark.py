"""`punctures benchmark SUITE --out DIR`: the robustness benchmark and its leaderboard."""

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
from punctures.errors import DamagedData, InvalidInput


def benchmark(
    suite: str | None = typer.Argument(
        None, help="A suite YAML file or the built-in suite `robustness`."
    ),
    out: Path | None = typer.Option(
        None, "--out", help="Benchmark folder: campaigns, datasets, models and the leaderboard."
    ),
    seeds: str | None = typer.Option(
        None, "--seeds", help="Seeds instead of the suite's: 0-2, 3 or 0,2,5-9."
    ),
    quick: bool = typer.Option(
        False, "--quick", help="A tenth of every campaign: a smoke test, not a benchmark."
    ),
    recompute: Path | None = typer.Option(
        None,
        "--recompute",
        help="Recompute DIR's leaderboard.json from its stored episode scores and check it.",
    ),
    workers: int | None = WORKERS_OPTION,
    cluster: str | None = CLUSTER_OPTION,
    scheduler_file: Path | None = SCHEDULER_FILE_OPTION,
    json: bool = typer.Option(False, "--json", help="Print a machine-readable summary on stdout."),
) -> None:
    """Record (or reuse) every condition's campaign, train every detector once per seed on
    the nominal training data, score each condition at the deployable threshold and write
    the leaderboard (simulator results)."""
    if recompute is not None:
        if suite is not None or out is not None:
            raise InvalidInput("--recompute", "give either SUITE --out DIR or --recompute DIR")
        _recompute(recompute, json)
        return
    if suite is None or out is None:
        raise InvalidInput("SUITE", "give a suite and --out DIR (or --recompute DIR)")
    from dataclasses import replace

    from punctures.apps.benchmark.suite import load_suite
    from punctures.recorder.sweep import parse_seeds

    spec = cluster_spec(workers, cluster, scheduler_file)
    s = load_suite(suite)
    if seeds is not None:
        s = replace(s, seeds=parse_seeds(seeds))
    if quick:
        from punctures.apps.benchmark.run import QUICK_FRACTION

        s = replace(s, fraction=min(s.fraction, QUICK_FRACTION))
    from punctures.apps.benchmark.leaderboard import MARKDOWN_FILE
    from punctures.apps.benchmark.run import run_benchmark

    result = run_benchmark(s, out, spec, say=lambda text: typer.echo(text, err=True))
    if json:
        echo_json(result.to_dict())
        return
    typer.echo((result.leaderboard / MARKDOWN_FILE).read_text(encoding="utf-8"))
    typer.echo(
        f"leaderboard: {result.leaderboard}; {result.recorded} of {result.campaigns} campaigns "
        f"recorded now, {result.trained} trainings now ({result.models_reused} reused)"
    )


def _recompute(folder: Path, json: bool) -> None:
    from punctures.apps.benchmark.leaderboard import recompute

    stored, again = recompute(folder)
    same = stored == again
    if json:
        echo_json({"folder": str(folder), "matches": same})
    else:
        typer.echo(
            "leaderboard.json matches its stored scores"
            if same
            else "leaderboard.json differs from the one its stored scores give"
        )
    if not same:
        raise DamagedData(f"{folder}: leaderboard.json is not what its episode scores give")
