"""Recorder benchmarks: fast-mode write rate, and a real-time 1 kHz run's drops and CPU.

Figures only; nothing here asserts a timing. Targets (issue 3): at least 100,000 IMU
messages per second written in fast mode; zero dropped samples over at least 30 s at
1 kHz in real-time mode, with the recorder's CPU use printed.
"""

from __future__ import annotations

import os
import tempfile
import time
from pathlib import Path

from punctures.recorder.check import check_path
from punctures.recorder.plans import parse_plan
from punctures.recorder.rig import EpisodeRequest
from punctures.recorder.runner import record_campaign
from punctures.recorder.session import SessionInfo, SessionWriter
from punctures.recorder.sim import SimulatedRig


def _plan(n: int):
    return parse_plan(
        {"name": "bench", "blocks": [{"chambers": [1, 2, 3, 4, 5, 6, 7], "repetitions": n}]}
    )


def fast_write(tmp: Path, reps: int = 30) -> tuple[float, float]:
    """(IMU messages/s through the writer alone, IMU messages/s of `record` end to end)."""
    plan = _plan(reps)
    eps = plan.episodes()
    rig = SimulatedRig(seed=0)
    streams = list(rig.run_many([EpisodeRequest(e.protocol, e.chamber, e.condition) for e in eps]))
    info = SessionInfo(
        "bench", "x", plan.sha256(), plan.to_yaml(), 1, 0, len(eps), 0, "sim", False, "bench"
    )
    w = SessionWriter(tmp / "w.mcap", info, rig.describe(), with_pressure=False, with_force=False)
    t0 = time.perf_counter()
    for ep, s in zip(eps, streams, strict=True):
        w.write_episode(s, ep)
    w.close()
    writer_rate = w.imu_messages / (time.perf_counter() - t0)
    result = record_campaign(plan, tmp / "campaign", progress=None)
    return writer_rate, result.imu_messages / result.elapsed_s


def realtime(tmp: Path, min_seconds: float = 30.0) -> dict[str, float]:
    """A real-time campaign of at least `min_seconds` at the IMU's 1 kHz."""
    period_s = 1.24 + 1.0  # default localisation episode plus the simulator's pause between
    reps = int(min_seconds / period_s / 7) + 1
    plan = _plan(reps)
    cpu0, t0 = os.times(), time.monotonic()
    result = record_campaign(plan, tmp / "rt", realtime=True, progress=None)
    wall = time.monotonic() - t0
    cpu1 = os.times()
    cpu = (cpu1.user - cpu0.user) + (cpu1.system - cpu0.system)
    report = check_path(tmp / "rt")
    files = report.files
    dropped = sum(c.dropped for f in files for c in f.channels.values())
    return {
        "seconds": wall,
        "episodes": result.recorded,
        "imu_messages": result.imu_messages,
        "dropped": dropped,
        "gaps": sum(f.imu_gaps for f in files),
        "damaged": len(report.damaged),
        "cpu_percent": 100.0 * cpu / wall,
        "max_late_ms": result.pace.max_late_ms if result.pace else float("nan"),
        "late_ticks": result.pace.late_ticks if result.pace else -1,
    }


def main() -> bool:
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        writer_rate, record_rate = fast_write(tmp)
        print(
            f"fast mode: {writer_rate:,.0f} IMU messages/s written by the session writer "
            f"({writer_rate / 100_000:.1f}x the 100,000/s target)"
        )
        print(f"fast mode: {record_rate:,.0f} IMU messages/s end to end (simulation + writing)")
        rt = realtime(tmp)
        print(
            f"real time 1 kHz: {rt['seconds']:.1f} s, {rt['episodes']} episodes, "
            f"{rt['imu_messages']:,} IMU messages, {rt['dropped']} dropped, {rt['gaps']} gaps, "
            f"{rt['damaged']} damage findings"
        )
        print(
            f"real time 1 kHz: recorder CPU {rt['cpu_percent']:.1f} % of one core (simulation "
            f"included); worst tick {rt['max_late_ms']:.1f} ms late, {rt['late_ticks']} ticks "
            "later than the MPU-6050 FIFO holds (85 ms)"
        )
        return writer_rate >= 100_000 and rt["dropped"] == 0 and rt["seconds"] >= 30
