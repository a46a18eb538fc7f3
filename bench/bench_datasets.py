"""Building datasets from MCAP (issue 5): throughput on one core, and memory that streams.

1. MCAP -> Parquet: `dataset1` built from the paper's Dataset 1 campaign (1,388 episodes,
   1.7 M IMU samples) pinned to one core; IMU samples read per second of the whole build
   (reading, validation, windowing, splitting, Parquet writing, hashing), by CPU time and
   by wall time. Target: at least 1,000,000 samples per CPU-second.
2. Against the stock per-message path: the `mcap` package's reader with the
   `mcap-protobuf-support` decoder over the same file's IMU messages, one decoded message
   at a time (timed on the first 100,000 messages), and the ratio.
3. Memory: peak RSS of a build in a fresh subprocess, for the paper's campaign and for
   one ten times larger (13,880 episodes). Target: the larger below twice the smaller.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import yaml

TARGET_RATE = 1_000_000
STOCK_MESSAGES = 100_000

_BUILD_CHILD = """
import json, resource, sys, time
from pathlib import Path
import pyarrow as pa
pa.set_cpu_count(1); pa.set_io_thread_count(1)
from punctures.datasets.build import build_dataset
from punctures.datasets.recipes import load_recipe
r = build_dataset(load_recipe("dataset1"), [Path(sys.argv[1])], sys.argv[2], Path(sys.argv[3]))
print(json.dumps({"rss_kb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss,
                  "rows": r.entry.rows, "samples": r.imu_samples_read, "seconds": r.seconds}))
"""


def _record(plan_spec: str | Path, out: Path) -> None:
    from punctures.recorder.plans import load_plan
    from punctures.recorder.runner import record_campaign

    record_campaign(load_plan(plan_spec), out, progress=None)


def _x10_plan(folder: Path) -> Path:
    from punctures.recorder.plans import builtin_plan_text

    plan = yaml.safe_load(builtin_plan_text("paper-dataset1"))
    plan["name"] = "paper-dataset1-x10"
    for block in plan["blocks"]:
        reps = block["repetitions"]
        block["repetitions"] = (
            {k: 10 * v for k, v in reps.items()} if isinstance(reps, dict) else 10 * reps
        )
    path = folder / "paper-dataset1-x10.yaml"
    path.write_text(yaml.safe_dump(plan, sort_keys=False))
    return path


def _build_rate(campaign: Path, work: Path, runs: int = 3) -> tuple[float, float, int]:
    """Best samples/s of in-process builds pinned to one core, by wall time and by the
    process's CPU time (the same on an idle machine; CPU time is not inflated by other
    processes sharing the core), and the samples read."""
    import pyarrow as pa

    from punctures.datasets.build import build_dataset
    from punctures.datasets.recipes import load_recipe

    pa.set_cpu_count(1)
    pa.set_io_thread_count(1)
    wall, cpu = [], []
    samples = 0
    for i in range(runs):
        c0, w0 = time.process_time(), time.perf_counter()
        result = build_dataset(
            load_recipe("dataset1"), [campaign], f"1.0.{i}", work / f"rate-{i}" / "catalog.yaml"
        )
        c1, w1 = time.process_time(), time.perf_counter()
        samples = result.imu_samples_read
        wall.append(samples / (w1 - w0))
        cpu.append(samples / (c1 - c0))
    return max(wall), max(cpu), samples


def _stock_rate(session: Path) -> float:
    """IMU samples/s through the stock reader and protobuf decoder, one message at a time."""
    from mcap.reader import make_reader
    from mcap_protobuf.decoder import DecoderFactory

    n = 0
    values: list[tuple[float, ...]] = []
    start = time.perf_counter()
    with open(session, "rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        for _, _, message, decoded in reader.iter_decoded_messages(topics=["/imu"]):
            values.append(
                (
                    message.log_time,
                    decoded.accel_x * decoded.accel_scale,
                    decoded.accel_y * decoded.accel_scale,
                    decoded.accel_z * decoded.accel_scale,
                    decoded.gyro_x * decoded.gyro_scale,
                    decoded.gyro_y * decoded.gyro_scale,
                    decoded.gyro_z * decoded.gyro_scale,
                )
            )
            n += 1
            if n >= STOCK_MESSAGES:
                break
    return n / (time.perf_counter() - start)


def _child_build(campaign: Path, catalog: Path) -> dict:
    env = dict(os.environ)
    out = subprocess.run(
        [sys.executable, "-c", _BUILD_CHILD, str(campaign), "1.0.0", str(catalog)],
        capture_output=True,
        text=True,
        check=True,
        env=env,
        cwd=catalog.parent.parent,
    )
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> bool:
    affinity = os.sched_getaffinity(0)
    work = Path(tempfile.mkdtemp(prefix="bench-datasets-"))
    try:
        t0 = time.perf_counter()
        paper = work / "rec" / "paper-dataset1"
        _record("paper-dataset1", paper)
        print(f"   recorded the paper's Dataset 1 campaign in {time.perf_counter() - t0:.1f} s")
        os.sched_setaffinity(0, {min(affinity)})
        try:
            wall, cpu, samples = _build_rate(paper, work)
            stock = _stock_rate(paper / "session-0001.mcap")
        finally:
            os.sched_setaffinity(0, affinity)
        ok_rate = cpu >= TARGET_RATE
        print(
            f"   MCAP -> Parquet, dataset1 ({samples:,} IMU samples), one core, best of 3: "
            f"{cpu:,.0f} samples per CPU-second, {wall:,.0f} per wall-second "
            f"(target >= {TARGET_RATE:,}): {'ok' if ok_rate else 'BELOW TARGET'}"
        )
        print(
            f"   stock mcap reader + protobuf decoder, per message: {stock:,.0f} samples/s "
            f"(wall); the build is {wall / stock:.0f}x faster"
        )
        t1 = time.perf_counter()
        big = work / "rec" / "paper-dataset1-x10"
        _record(_x10_plan(work), big)
        print(f"   recorded a campaign 10x the paper's in {time.perf_counter() - t1:.1f} s")
        small_run = _child_build(paper, work / "mem-1" / "catalog.yaml")
        big_run = _child_build(big, work / "mem-10" / "catalog.yaml")
        ratio = big_run["rss_kb"] / small_run["rss_kb"]
        ok_mem = ratio < 2.0
        print(
            f"   peak RSS of a build: paper {small_run['rss_kb'] / 1024:.0f} MiB "
            f"({small_run['rows']} episodes), 10x {big_run['rss_kb'] / 1024:.0f} MiB "
            f"({big_run['rows']} episodes, {big_run['samples']:,} samples in "
            f"{big_run['seconds']:.1f} s): ratio {ratio:.2f} (target < 2): "
            f"{'ok' if ok_mem else 'ABOVE TARGET'}"
        )
        return ok_rate and ok_mem
    finally:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    sys.exit(0 if main() else 1)
