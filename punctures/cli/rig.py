"""`punctures rig ...`: look at a rig and run single episodes on it."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import TYPE_CHECKING

import typer

from punctures.cli.options import condition_from_options, echo_json, parse_settings
from punctures.recorder.conditions import check_chamber
from punctures.recorder.kinds import N_CHAMBERS

if TYPE_CHECKING:
    from punctures.recorder.streams import EpisodeStream

app = typer.Typer(
    help="Describe a rig and run single perturbation episodes on it.", no_args_is_help=True
)

RIG = typer.Option(
    "sim", "--rig", help="'sim', 'sim:profile=NAME|FILE' (a rig profile) or 'serial:PORT'."
)
SEED = typer.Option(0, "--seed", help="Seed of the simulated rig (same seed, same data).", min=0)
JSON = typer.Option(False, "--json", help="Print a machine-readable result on stdout.")


@app.command()
def describe(rig: str = RIG, seed: int = SEED, json: bool = JSON) -> None:
    """Print the rig's chambers, sensors, rates and simulator or firmware version."""
    from punctures.recorder.rigs import open_rig

    with open_rig(rig, seed=seed) as r:
        d = r.describe()
    if json:
        echo_json(d.to_dict())
        return
    typer.echo(f"rig {d.rig_id} ({d.kind}, version {d.version}): {d.n_chambers} chambers")
    typer.echo(
        f"IMU MPU-6050 at {d.imu.rate_hz:g} Hz, +-{d.imu.accel_full_scale_g} g, "
        f"+-{d.imu.gyro_full_scale_dps} deg/s, low-pass {d.imu.dlpf_hz} Hz"
    )
    typer.echo(f"pressure sensors: {f'{d.pressure_rate_hz:g} Hz' if d.has_pressure else 'none'}")
    typer.echo(f"tip-force sensor: {f'{d.force_rate_hz:g} Hz' if d.has_force else 'none'}")
    typer.echo(f"nominal pre-inflation pressure: {d.nominal_pressure_kpa:g} kPa")
    if isinstance(profile := d.parameters.get("profile"), dict):
        unit = "stated by the profile" if isinstance(d.parameters.get("unit"), dict) else "seed"
        typer.echo(f"rig profile: {profile['name']} (sha256 {profile['sha256']}); rig unit: {unit}")


@app.command()
def run(
    chamber: int = typer.Option(
        ...,
        "--chamber",
        help=f"Chamber under test, 1 to the rig's chamber count ({N_CHAMBERS} on the paper's).",
    ),
    protocol: str = typer.Option(
        "localisation", "--protocol", help="Built-in name or a YAML file."
    ),
    settings: list[str] = typer.Option([], "--set", help="Override a protocol field: FIELD=VALUE."),
    puncture: list[str] = typer.Option(
        [], "--puncture", help="Simulated puncture CHAMBER:DIAMETER_MM."
    ),
    contact: bool = typer.Option(False, "--contact", help="Tip rests on a fixed object."),
    rig: str = RIG,
    seed: int = SEED,
    json: bool = JSON,
) -> None:
    """Run one protocol on one chamber and summarise what the sensors saw."""
    from punctures.recorder.protocols import load_protocol
    from punctures.recorder.rigs import open_rig

    proto = load_protocol(protocol, parse_settings(settings))
    condition = condition_from_options(puncture, contact)
    check_chamber("--chamber", chamber)  # before a serial rig is opened: a number at all
    with open_rig(rig, seed=seed) as r:
        n_chambers = r.describe().n_chambers
        chamber = check_chamber("--chamber", chamber, n_chambers)
        for c in condition.failed_chambers:
            check_chamber("--puncture chamber", c, n_chambers)
        r.apply_condition(condition)
        r.pre_inflate()
        stream = r.run(proto, chamber)
    summary = summarise(stream)
    if json:
        echo_json(summary)
        return
    for key, value in summary.items():
        typer.echo(f"{key:>24}: {value}")


def summarise(stream: EpisodeStream) -> dict[str, object]:
    """A few numbers that show whether a perturbation moved the tip."""
    import numpy as np

    accel = stream.imu.accel_si
    gyro = np.rad2deg(stream.imu.gyro_si)
    out: dict[str, object] = {
        "protocol": stream.protocol.name,
        "chamber": stream.chamber,
        "punctures_mm": {str(k): v for k, v in stream.condition.punctures.items()},
        "contact": stream.condition.contact,
        "duration_s": round((stream.end_ns - stream.start_ns) * 1e-9, 6),
        "imu_samples": len(stream.imu),
        "valve_events": len(stream.valves),
        "accel_mean_m_s2": [round(float(x), 4) for x in accel.mean(axis=0)],
        "accel_std_m_s2": [round(float(x), 4) for x in accel.std(axis=0)],
        "gyro_peak_deg_s": [
            round(float(x), 3) for x in np.abs(gyro - gyro.mean(axis=0)).max(axis=0)
        ],
    }
    if stream.pressure is not None:
        kpa = stream.pressure.kpa[:, stream.chamber - 1]
        out["pressure_start_kpa"] = round(float(kpa[0]), 2)
        out["pressure_peak_kpa"] = round(float(kpa.max()), 2)
        out["pressure_end_kpa"] = round(float(kpa[-1]), 2)
    if stream.force is not None:
        out["tip_force_mean_n"] = round(float(stream.force.newton.mean()), 4)
    return out


@app.command()
def emulate(
    seed: int = SEED,
    avr: bool = typer.Option(
        False,
        "--avr",
        help="Run the AVR image itself (the .elf of `make firmware`) cycle by cycle in simavr, "
        "not the host build.",
    ),
    elf: Path | None = typer.Option(
        None, "--elf", help="With --avr: this ATmega2560 image instead of `make firmware`'s."
    ),
    json: bool = typer.Option(
        False,
        "--json",
        help="Print the rig spec, port and firmware as one JSON object on the first line.",
    ),
) -> None:
    """Run the firmware on a pseudo-terminal, fed by the simulator: its host build, or with
    --avr the AVR image in simavr (docs/firmware.md).

    Prints `serial:/dev/pts/N` on its first line (with --json, one line of JSON holding
    it as `rig`); pass it to `--rig` in another shell. Serves until stopped (Ctrl-C).
    """
    import json as json_module
    import signal
    import threading

    from punctures.errors import InvalidInput
    from punctures.recorder.serial.emulator import Emulator

    if elf is not None and not avr:
        raise InvalidInput("--elf", "an image runs only in simavr: add --avr")
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    with Emulator(seed=seed, avr=avr, image=elf) as emu:
        what = "AVR image in simavr" if avr else "firmware host build"
        if json:  # one line, flushed: a script reads it while the emulator serves
            described = {"rig": emu.spec, "port": emu.port, "firmware": what, "seed": seed}
            typer.echo(json_module.dumps(described))
        else:
            typer.echo(emu.spec)
        sys.stdout.flush()
        typer.echo(f"{what} on {emu.port} (seed {seed}); Ctrl-C stops it", err=True)
        try:
            while not stop.wait(0.2) and emu.alive():
                pass
        except KeyboardInterrupt:
            pass
