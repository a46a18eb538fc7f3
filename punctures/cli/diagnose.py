"""`punctures diagnose` and `punctures recover`: the online diagnosis and failure recovery."""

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
from punctures.pipeline.kinds import DetectorKind
from punctures.progress import open_progress
from punctures.validate import check_output_dir


def diagnose(
    rig: str = typer.Option(
        "sim", "--rig", help="'sim', 'sim:profile=NAME|FILE' (a rig profile) or 'serial:PORT'."
    ),
    models: Path = typer.Option(..., "--models", help="A models folder from `punctures train`."),
    detector: str = typer.Option(
        DetectorKind.RESPONSE_RATIO.value, "--detector", help="Detector key to decide with."
    ),
    severity_source: str = typer.Option(
        "auto", "--severity-source", help="auto (pressure when the rig has it), pressure or imu."
    ),
    puncture: list[str] = typer.Option(
        [],
        "--puncture",
        help="CHAMBER:DIAMETER_MM (repeatable): applied on the simulated rig and the serial "
        "emulator; on a real rig, what the operator declares it has (the recorded sweep's labels).",
    ),
    contact: bool = typer.Option(False, "--contact", help="Tip on the object (as --puncture)."),
    protocol: str = typer.Option(
        "localisation",
        "--protocol",
        help="localisation (the paper's timing), fast (the sweep-timing study's pick; needs "
        "models trained on its episodes) or a protocol YAML file.",
    ),
    out: Path | None = typer.Option(None, "--out", help="Record the sweep as a campaign here."),
    seed: int = typer.Option(0, "--seed", help="Simulated rig seed."),
    view: bool = VIEW_OPTION,
    view_to: str | None = VIEW_TO_OPTION,
    as_json: bool = typer.Option(False, "--json", help="Print the result as JSON."),
) -> None:
    """Sweep the seven chambers and report each: working or punctured, severity, keep/exclude.

    With --view each chamber's episode appears in rerun as the rig returns it."""
    from punctures.apps.diagnosis import diagnose as run
    from punctures.pipeline.model_store import load_models
    from punctures.recorder.protocols import load_protocol
    from punctures.recorder.rigs import open_rig

    condition = condition_from_options(puncture, contact)
    sweep = load_protocol(protocol)
    target = live_target(view, view_to)
    model_set = load_models(models)
    with open_rig(rig, seed=seed) as r, open_progress() as shown:
        r.apply_condition(condition)
        desc = r.describe()
        bar = shown.task("swept", desc.n_chambers, "chambers")
        with live_view(target, SWEEP_NAME) as live:
            label = _SweepLabels(desc, condition, out, sweep)

            def each(stream: Any) -> None:
                bar.advance()
                if live is not None:
                    live.offer(label.written(stream))

            result, _ = run(
                r,
                model_set,
                condition=condition,
                detector=detector,
                severity_source=severity_source,
                record_to=out,
                seed=seed,
                rig_spec=rig,
                protocol=sweep,
                each=each,
            )
        bar.close()
    if as_json:
        echo_json(result.to_dict() | ({"live_view": live.stats.to_dict()} if live else {}))
    else:
        typer.echo(result.table())
        if out is not None:
            typer.echo(f"sweep recorded in {out}")
        if live is not None:
            typer.echo(live_note(live), err=True)


SWEEP_NAME = "diagnosis-sweep"  # the sweep plan's name: its episodes' `campaign` label


class _SweepLabels:
    """The labels a sweep episode gets when `--out` records it (`diagnosis.sweep_plan`,
    `session.episode_labels`), so the live view shows the same episodes, under the same
    entity paths, as `punctures view OUT` afterwards."""

    def __init__(self, desc: Any, condition: Any, out: Path | None, protocol: Any) -> None:
        from punctures.apps.diagnosis import sweep_plan, sweep_protocol
        from punctures.recorder.campaign_dir import session_path

        chambers = range(1, desc.n_chambers + 1)
        plan = sweep_plan(condition, sweep_protocol(desc, protocol), list(chambers))
        self.planned = {e.chamber: e for e in plan.episodes()}
        self.desc = desc
        self.session = session_path(out or Path(SWEEP_NAME), 1)

    def written(self, stream: Any) -> Any:
        from punctures.recorder.runner import WrittenEpisode
        from punctures.recorder.session import episode_labels

        labels = episode_labels(self.planned[stream.chamber], self.desc.rig_id, SWEEP_NAME)
        labels.update(start_ns=stream.start_ns, end_ns=stream.end_ns, rig_kind=self.desc.kind)
        return WrittenEpisode(stream, labels, self.session)


def recover(
    rig: str = typer.Option(
        "sim", "--rig", help="'sim' or 'sim:profile=NAME|FILE': the closed-loop experiment."
    ),
    scenario: str = typer.Option(
        ..., "--scenario", help="severe, two-punctures, minor, unrecoverable."
    ),
    out: Path = typer.Option(..., "--out", help="Folder for recovery.mcap, .png, summary.json."),
    models: Path = typer.Option(
        ..., "--models", help="A models folder from `punctures train` or `reproduce --quick`."
    ),
    config: Path | None = typer.Option(None, "--config", help="RecoveryConfig YAML."),
    seed: int = typer.Option(0, "--seed", help="Simulated rig seed."),
    as_json: bool = typer.Option(False, "--json", help="Print the summary as JSON."),
) -> None:
    """Run a failure-recovery scenario on the simulated rig and write its record and plot."""
    from punctures.apps.recovery import RecoveryConfig, RecoveryController, get_scenario
    from punctures.apps.recovery_outputs import write_outputs
    from punctures.pipeline.model_store import load_models
    from punctures.recorder.rigs import open_rig, sim_profile_name
    from punctures.yamlio import load_yaml

    chosen = get_scenario(scenario)
    cfg = (
        RecoveryConfig.from_dict(load_yaml(config) or {}, "config") if config else RecoveryConfig()
    )
    if sim_profile_name(rig) is None:
        raise InvalidInput(
            "--rig",
            "recovery scenarios run on the simulated rig only (--rig sim or sim:profile=NAME|FILE)",
        )
    model_set = load_models(models)
    check_output_dir("--out", out)
    with open_rig(rig, seed=seed) as r:
        controller = RecoveryController(r, model_set, cfg, record_dir=out, seed=seed, rig_spec=rig)
        result = controller.run(chosen)
    paths = write_outputs(result, out)
    if as_json:
        echo_json(result.to_dict())
        return
    for e in result.timeline.events:
        typer.echo(f"{result.timeline.t_s(e.t_ns):7.2f} s  {e.text}")
    if result.diagnosis:
        typer.echo(result.diagnosis.table())
    typer.echo(
        f"outcome: {result.outcome}: {result.message}; f_ref {result.f_ref_n:.4f} N, "
        f"final {result.final_force_n:.4f} N"
    )
    typer.echo(f"wrote {', '.join(str(p) for p in paths.values())}")
