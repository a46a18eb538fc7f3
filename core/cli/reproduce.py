"""`punctures reproduce`: the paper's whole job on the simulated rig, in one command.

Today it simulates the paper's four campaigns (about 1,840 episodes) and writes what the
IMU saw during the deflation pulse, working against punctured, per block: the paper's key
observation. Recording to MCAP, datasets, detectors and the report are added here as
their parts land.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import typer

from punctures.recorder.campaigns import PAPER_CAMPAIGN
from punctures.recorder.sim import SimulatedRig
from punctures.recorder.streams import EpisodeStream


def reproduce(
    out: Path = typer.Option(..., "--out", help="Folder for everything the run writes."),
    quick: bool = typer.Option(False, "--quick", help="A small version: a tenth of the episodes."),
    seed: int = typer.Option(0, "--seed", min=0, help="Seed of the simulated rig."),
) -> None:
    """Simulate the paper's campaigns on the simulated rig and summarise them."""
    out.mkdir(parents=True, exist_ok=True)
    rig = SimulatedRig(seed=seed)
    lines = [
        "# Simulated paper campaign",
        "",
        "Simulator results, not measurements of a real actuator.",
        "",
        "| dataset | chamber | punctures (mm) | contact | episodes | gyro RMS in deflation (deg/s) |",
        "| --- | --- | --- | --- | --- | --- |",
    ]
    start = time.perf_counter()
    simulated_s = 0.0
    total = 0
    for block in PAPER_CAMPAIGN:
        count = max(1, round(block.count * (0.1 if quick else 1.0)))
        streams = list(rig.run_many(block.requests()[:count]))
        simulated_s += count * block.protocol.duration_ms * 1e-3
        total += count
        rms = np.mean([deflation_gyro_rms(s) for s in streams])
        holes = ", ".join(f"{c}: {d:g}" for c, d in block.condition.punctures.items()) or "none"
        lines.append(
            f"| {block.dataset} | {block.chamber} | {holes} | {block.condition.contact} | {count} | {rms:.2f} |"
        )
        typer.echo(f"simulated {total} episodes", err=True)
    elapsed = time.perf_counter() - start
    lines += [
        "",
        f"{total} episodes, {simulated_s:.0f} s simulated in {elapsed:.1f} s ({simulated_s / elapsed:.0f}x real time).",
    ]
    text = "\n".join(lines) + "\n"
    report = out / "campaign-summary.md"
    report.write_text(text, encoding="utf-8")
    typer.echo(text)
    typer.echo(f"written: {report}")


def deflation_gyro_rms(stream: EpisodeStream, window_ms: float = 200.0) -> float:
    """RMS of the bending-axis rate (deg/s) from the first deflation pulse on, mean removed."""
    first = next(c for c in stream.protocol.commands if c.valve == "exhaust")
    t_ms = (stream.imu.t_ns - stream.start_ns) * 1e-6
    sel = (t_ms >= first.start_ms) & (t_ms < first.start_ms + window_ms)
    rate = np.rad2deg(stream.imu.gyro_si[sel, 1])
    return float(np.sqrt(np.mean((rate - rate.mean()) ** 2)))
