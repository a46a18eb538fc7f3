"""`punctures sim ...`: fit the simulated rig to recordings (`fit`) or to published
statistics (`calibrate`)."""

from __future__ import annotations

import math
import time
from pathlib import Path

import typer

from punctures.cli.options import (
    CLUSTER_OPTION,
    SCHEDULER_FILE_OPTION,
    WORKERS_OPTION,
    cluster_spec,
    echo_json,
)

app = typer.Typer(
    help="Fit the simulated rig: rig profiles from recorded campaigns or published statistics.",
    no_args_is_help=True,
)


@app.command()
def fit(
    recordings: list[Path] = typer.Argument(
        ..., help="Campaign folders or session .mcap files (for example of the calibration plan)."
    ),
    out: Path = typer.Option(..., "--out", help="The rig profile YAML to write."),
    name: str | None = typer.Option(
        None, "--name", help="The profile's name (default: the file's name without .yaml)."
    ),
    base: str = typer.Option(
        "uncalibrated",
        "--base",
        help="Profile (name or file) giving every value the recordings do not determine.",
    ),
    seed: int = typer.Option(0, "--seed", min=0, help="Seed of the spread estimate's simulations."),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace an existing --out file."),
    json: bool = typer.Option(False, "--json", help="Print a machine-readable summary on stdout."),
) -> None:
    """System identification: fit a rig profile to recorded episodes.

    Fits each chamber's bending moment per kPa, valve orifices and delays, the rig's
    stiffness and damping, the IMU part's offsets and mounting, and the episode-to-episode
    variation and sensor noise, to the intact, free-hanging episodes of one protocol
    (docs/simulator.md, "Fitting a profile to your rig"). Writes nothing when the fit
    does not converge or a value leaves its physical range.
    """
    from punctures.errors import InvalidInput
    from punctures.recorder.sim.fit.identify import fit_profile
    from punctures.recorder.sim.fit.solver import IMU_AXES
    from punctures.recorder.sim.profiles import load_profile, save_profile

    if out.exists() and not overwrite:
        raise InvalidInput(str(out), "already exists; choose another file or give --overwrite")
    if out.suffix not in (".yaml", ".yml"):
        raise InvalidInput("--out", f"{str(out)!r} is not a .yaml file")
    if not out.parent.is_dir():
        raise InvalidInput("--out", f"{out.parent} is not a folder; create it first")
    report = fit_profile(
        recordings,
        name=name or out.stem,
        base=load_profile(base),
        seed=seed,
        progress=lambda line: typer.echo(line, err=True),
    )
    saved = save_profile(report.profile, out, overwrite=overwrite)
    sol = report.solution
    summary = {
        "profile": str(out),
        "name": saved.name,
        "sha256": saved.sha256,
        "episodes": report.recorded.episodes,
        "chambers": list(report.recorded.chambers_recorded),
        "pressure": report.recorded.has_pressure,
        "evaluations": sol.iterations,
        "episodes_simulated": report.episodes_simulated,
        "residual_rms": sol.residual_rms,
        "imu_rms": [float(v) for v in sol.imu_rms],
        "imu_floor": [float(v) for v in sol.imu_floor],
        "imu_noise_floor": [float(v) for v in report.imu_noise_floor],
        "pressure_rms_kpa": sol.pressure_rms,
        "spread": report.spread.magnitudes,
        "spread_standard_error": report.spread.standard_error,
        "spread_kept": list(report.spread.kept),
    }
    if json:
        echo_json(summary)
        return
    typer.echo(
        f"fitted {report.recorded.episodes} episodes in {sol.iterations} evaluations "
        f"({report.episodes_simulated} episodes simulated); residual RMS "
        f"{sol.residual_rms:.2f} standard errors of the recorded means"
    )
    typer.echo(
        "IMU mean-trace RMS (SI) against the recorded means' standard error and the IMU "
        "noise alone: "
        + ", ".join(
            f"{axis} {rms:.3g} ({floor:.3g}, {noise:.3g})"
            for axis, rms, floor, noise in zip(
                IMU_AXES, sol.imu_rms, sol.imu_floor, report.imu_noise_floor, strict=True
            )
        )
    )
    typer.echo(f"wrote {out} (profile {saved.name!r}, sha256 {saved.sha256})")
    typer.echo(f"use it with: --rig sim:profile={out}")


@app.command()
def calibrate(
    target: str = typer.Option(
        ..., "--target", help="What to fit to: 'paper-dataset1' (the paper's Dataset 1 statistics)."
    ),
    out: Path = typer.Option(..., "--out", help="The rig profile YAML to write (a new file)."),
    seed: int = typer.Option(0, "--seed", help="Seed of every evaluation's simulated campaign."),
    budget: int = typer.Option(60, "--budget", help="At most this many evaluations of the chain."),
    campaigns: int = typer.Option(
        1,
        "--campaigns",
        help="Campaigns per evaluation, of seeds --seed, --seed + 1, ...: their statistics pooled.",
    ),
    name: str = typer.Option("paper-calibrated", "--name", help="The profile's name."),
    fit: list[str] = typer.Option(
        [],
        "--fit",
        help="Fit only this parameter, e.g. mechanics.damping_s (repeatable; default: all).",
    ),
    tolerance: float = typer.Option(
        1.0, "--tolerance", help="Converged when the best objective falls less than this."
    ),
    start: str = typer.Option(
        "",
        "--start",
        help="Start from this rig profile (built-in name or file; default: uncalibrated).",
    ),
    history: Path | None = typer.Option(
        None,
        "--history",
        help="Keep every evaluation in this JSON-lines file; run again with it to resume.",
    ),
    workers: int | None = WORKERS_OPTION,
    cluster: str | None = CLUSTER_OPTION,
    scheduler_file: Path | None = SCHEDULER_FILE_OPTION,
    fraction: float = typer.Option(
        1.0, "--fraction", help="Simulate this fraction of the campaign (smoke tests)."
    ),
    json: bool = typer.Option(
        False, "--json", help="Print the written profile and the fit's outcome as JSON."
    ),
) -> None:
    """Fit the simulated rig's variation and estimated physics to a target's published
    statistics and write the fitted rig profile; the log (stderr) shows the objective."""
    from punctures.apps import workflow
    from punctures.apps.calibration.fit import CalibrationSettings, calibrate
    from punctures.apps.calibration.profile import write_profile
    from punctures.cluster import open_engine
    from punctures.errors import InvalidInput

    settings = CalibrationSettings(
        target,
        seed,
        budget,
        fraction,
        tolerance,
        tuple(fit),
        start=start,
        history=str(history) if history else "",
        campaigns=campaigns,
    )
    if out.exists():
        raise InvalidInput("--out", f"{out} already exists; give a new file for the profile")
    if not out.parent.is_dir():
        raise InvalidInput("--out", f"{out.parent} is not a folder")
    # COBYLA asks for one candidate at a time: without an option the evaluations run in
    # this process rather than on a local cluster whose workers would mostly wait
    alone = workers is None and cluster is None and scheduler_file is None
    spec = cluster_spec(1 if alone else workers, cluster, scheduler_file)
    t0 = time.perf_counter()
    with open_engine(spec, say=workflow.stderr) as engine:
        result = calibrate(settings, mapper=engine.map, log=workflow.stderr)
    profile = write_profile(result, out, name)
    if json:
        echo_json(
            {
                "profile": str(out),
                "name": profile.name,
                "sha256": profile.sha256,
                "target": target,
                "objective_start": result.start.objective,
                "objective_best": result.best.objective,
                "evaluations": result.evaluations,
                "converged": result.converged,
                "stop_reason": result.stop_reason,
                "seconds": round(time.perf_counter() - t0, 3),
            }
        )
        return
    typer.echo(
        f"wrote {out} (profile {profile.name}, sha256 {profile.sha256[:12]}): objective "
        f"{result.start.objective:.2f} -> {result.best.objective:.2f} in "
        f"{result.evaluations} evaluations, {time.perf_counter() - t0:.0f} s"
    )


@app.command()
def score(
    target: str = typer.Option(
        ..., "--target", help="What to score against: 'paper-dataset1' (the paper's Dataset 1)."
    ),
    profile: str = typer.Option(
        "paper-calibrated", "--profile", help="The rig profile to score (built-in name or file)."
    ),
    seeds: str = typer.Option(
        "0-4", "--seeds", help="The campaigns' seeds: 0-4, 3 or 0,2,5-9 (each seed a campaign)."
    ),
    workers: int | None = WORKERS_OPTION,
    cluster: str | None = CLUSTER_OPTION,
    scheduler_file: Path | None = SCHEDULER_FILE_OPTION,
    fraction: float = typer.Option(
        1.0, "--fraction", help="Simulate this fraction of the campaign (smoke tests)."
    ),
    json: bool = typer.Option(False, "--json", help="Print the scores as JSON."),
) -> None:
    """Score a rig profile against a target on several campaigns: each seed's statistics
    and objective (what `calibrate` evaluates), their pool and their spread."""
    from punctures.apps import workflow
    from punctures.apps.calibration.objective import Scored, Term, describe_terms
    from punctures.apps.calibration.score import score_profile
    from punctures.apps.calibration.targets import Statistic, get_target
    from punctures.cluster import open_engine
    from punctures.recorder.sim.profiles import load_profile
    from punctures.recorder.sweep import parse_seeds
    from punctures.validate import check_range

    statistics = get_target(target).statistics  # an unknown or blind target is refused here
    check_range("--fraction", fraction, 0.0, 1.0, low_inclusive=False)
    chosen = parse_seeds(seeds)
    rig = load_profile(profile)
    spec = cluster_spec(workers, cluster, scheduler_file)
    with open_engine(spec, say=workflow.stderr) as engine:
        result = score_profile(target, rig.params, chosen, mapper=engine.map, fraction=fraction)
    spread = result.spread()
    kinds = {s.name: s.statistic for s in statistics}

    def as_json(s: Scored) -> dict[str, object]:
        return {
            "objective": s.objective,
            "statistics": {t.name: t.measured for t in s.terms},
            "ocsvm_setting": (
                {"nu": s.ocsvm.nu, "gamma_scale": s.ocsvm.gamma_scale} if s.ocsvm else None
            ),
            "mean_errors": list(s.result.mean_errors),
            "episodes": s.result.episodes,
            "punctured": s.result.punctured,
        }

    if json:
        echo_json(
            {
                "target": target,
                "profile": rig.name,
                "sha256": rig.sha256,
                "seeds": list(chosen),
                "campaigns": [
                    {"seed": seed, **as_json(s)}
                    for seed, s in zip(chosen, result.campaigns, strict=True)
                ],
                "pooled": as_json(result.pooled),
                "spread": spread,
                "paper": {t.name: t.paper for t in result.pooled.terms},
            }
        )
        return
    typer.echo(f"{target} on rig profile {rig.name!r} (sha256 {rig.sha256[:12]}):")
    for seed, s in zip(chosen, result.campaigns, strict=True):
        typer.echo(
            f"  seed {seed}: objective {s.objective:.2f}; {describe_terms(s.terms, s.ocsvm)}"
        )
    p = result.pooled
    if len(chosen) > 1:
        typer.echo(
            f"  pooled ({len(chosen)} campaigns): objective {p.objective:.2f}; "
            + describe_terms(p.terms, p.ocsvm)
        )
    paper = [Term(t.name, t.paper, t.paper, 0.0) for t in p.terms]
    typer.echo(f"  paper: {describe_terms(paper, None)}")
    if len(chosen) > 1:
        typer.echo(
            "  spread across the campaigns (standard deviation, in points; the error "
            "ratio's as a factor): "
            + "; ".join(
                f"{name} x{math.exp(sd):.2f}"
                if kinds[name] == Statistic.ERROR_RATIO
                else f"{name} {100 * sd:.2f}"
                for name, sd in spread.items()
            )
        )
    typer.echo("simulator results, not a real actuator's")
