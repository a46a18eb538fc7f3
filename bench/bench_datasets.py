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
4. Reading a split (`split_format.read_split`): the largest split of that build, format 2
   (fixed-size (6, L) `imu`, `label` an index) against the same rows written as format 1
   wrote them (six variable-length axis columns, text labels; the same Parquet writer
   options and row groups), alternately in this
   process on one core, best of 5 by CPU time: IMU samples per CPU-second and the ratio.
   Target: format 2 at least as fast as format 1.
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


def _as_format_1(src: Path, dst: Path) -> None:
    """A format-2 split's rows as format 1 stored them (`split_format.BASE_SCHEMA`)."""
    import numpy as np
    import pyarrow as pa
    import pyarrow.parquet as pq

    from punctures.datasets import split_format as sf
    from punctures.recorder.units import IMU_AXES

    table = pq.read_table(src)
    imu = table.column("imu").combine_chunks()
    length = imu.type.value_type.list_size
    block = imu.flatten().flatten().to_numpy().reshape(len(imu), len(IMU_AXES), length)
    offsets = pa.array(np.arange(len(imu) + 1, dtype=np.int32) * length)
    columns = {}
    for name in sf.BASE_SCHEMA.names:
        kind = sf.BASE_SCHEMA.field(name).type
        if name in IMU_AXES:
            flat = pa.array(block[:, IMU_AXES.index(name), :].reshape(-1))
            columns[name] = pa.ListArray.from_arrays(offsets, flat).cast(kind)
        elif name == "label":
            index = table.column("label").to_numpy()
            columns[name] = pa.array(np.array(sf.LABEL_NAMES, dtype=object)[index], kind)
        elif name in table.column_names:
            columns[name] = table.column(name).combine_chunks().cast(kind)
    meta = dict(table.schema.metadata or {})
    meta[sf.META_FORMAT_VERSION.encode()] = b"1"
    old = pa.table(columns).replace_schema_metadata(meta)
    row_group = pq.ParquetFile(src).metadata.row_group(0).num_rows  # the same row groups
    pq.write_table(old, dst, row_group_size=row_group, **sf.WRITER_OPTIONS)


def _read_split_rates(work: Path, runs: int = 5) -> tuple[float, float, int, int]:
    """Best IMU samples per CPU-second reading the build's largest split as format 2 and
    as format 1 (alternately), its rows and samples."""
    from punctures.datasets.split_format import read_split

    v2 = max(work.glob("rate-0/**/*.parquet"), key=lambda p: p.stat().st_size)
    v1 = work / "split-format-1.parquet"
    _as_format_1(v2, v1)
    best = {v2: 0.0, v1: 0.0}
    rows = samples = 0
    for _ in range(runs):
        for path in (v2, v1):
            c0 = time.process_time()
            split = read_split(path)
            seconds = time.process_time() - c0
            rows, samples = len(split.episode_id), len(split.accel_x.values)
            best[path] = max(best[path], samples / seconds)
    return best[v2], best[v1], rows, samples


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
            read_v2, read_v1, split_rows, split_samples = _read_split_rates(work)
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
        ok_read = read_v2 >= read_v1
        print(
            f"   read_split, {split_rows} rows ({split_samples:,} IMU samples), one core, "
            f"best of 5: format 2 {read_v2:,.0f} samples per CPU-second, format 1 "
            f"{read_v1:,.0f}: {read_v2 / read_v1:.2f}x (target >= 1): "
            f"{'ok' if ok_read else 'BELOW TARGET'}"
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
        return ok_rate and ok_mem and ok_read
    finally:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    sys.exit(0 if main() else 1)
