"""Pass 1 of `datasets build`: one task per recording file, merged in file order.

Each task (`read_file`) reads one session file, keeps the episodes the recipe selects and
whose window fits, writes their rows to its own Arrow IPC file (under a temporary name,
renamed when whole) and hands back only what splitting needs: each kept episode's stratum
and label, and the file's report. `select_rows` runs the tasks on an execution-layer
engine (`punctures.cluster`) and merges their results in the order one reader reading
the files in turn would have found them; `batches` reads the rows back in the batches
that reader would have written. So the splits are the same bytes on any engine.

An episode complete in two files of one campaign folder (two `record --resume` at once,
files copied together) is refused (`DamagedData`) unless the build is told which copy to
keep (`Duplicates`); the files holding a copy to drop are then read again without it,
and the dropped copies are left out with the reason.
"""

from __future__ import annotations

import os
from collections import Counter
from collections.abc import Iterator
from dataclasses import dataclass, field, replace
from enum import Enum
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa

from punctures.cluster import Engine
from punctures.datasets import split_format, split_write
from punctures.datasets.reader import (
    Episode,
    FileReport,
    LeftOut,
    ReadReport,
    campaign_files,
    read_session,
    report_missing,
)
from punctures.datasets.recipes import Recipe, Window
from punctures.errors import DamagedData
from punctures.progress import ProgressLike, as_progress
from punctures.recorder.kinds import Valve

BATCH_EPISODES = 64
DUPLICATES_LISTED = 5


class Duplicates(Enum):
    """What a build does with an episode complete in more than one file of a campaign."""

    REFUSE = "refuse"  # stop and say which episodes and files
    FIRST = "first"  # keep the copy in the file that comes first by name (recorded first)
    LAST = "last"  # keep the copy in the file that comes last


def stratum(ep: Episode, keys: tuple[str, ...]) -> tuple[Any, ...]:
    values = {
        "chamber": ep.chamber,
        "label": ep.label,
        "diameter_mm": round(ep.diameter_mm, 6),
        "contact": bool(ep.labels["contact"]),
        "protocol": ep.labels["protocol"],
        "campaign": ep.labels["campaign"],
    }
    return tuple(values[k] for k in keys)


@dataclass
class Selected:
    """What pass 1 keeps in memory: per selected episode its stratum and label."""

    rows_files: list[Path]  # the selected episodes' rows, in reading order (Arrow IPC)
    keys: list[tuple[Any, ...]] = field(default_factory=list)
    labels: list[str] = field(default_factory=list)
    rates: dict[float, list[str]] = field(default_factory=dict)  # IMU rate -> sources
    used: Counter[str] = field(default_factory=Counter)  # source -> episodes kept
    left_out: list[LeftOut] = field(default_factory=list)  # by the recipe, not the reader
    imu_read: int = 0


def window_of(ep: Episode, window: Window) -> tuple[int, int] | str:
    """(first, last + 1) IMU sample indices of the recipe's window, or why it has none:
    `window.samples(rate)` samples from the first at or after the window's start."""
    if window.anchor == "episode_start":
        anchor = ep.start_ns
    else:
        mine = (ep.valve_chamber == ep.chamber) & (ep.valve_kind == Valve.INLET) & ep.valve_open
        if not mine.any():
            return f"no inlet opening of chamber {ep.chamber}: the window cannot be placed"
        anchor = int(ep.valve_t_ns[mine][0])
    t0 = anchor - round(window.before_ms * 1e6)
    t1 = t0 + round(window.length_ms * 1e6)
    end = int(ep.labels["end_ns"])
    if t0 < ep.start_ns or t1 > end:
        return (
            f"the window [{(t0 - ep.start_ns) * 1e-9:.3f}, {(t1 - ep.start_ns) * 1e-9:.3f}] s "
            f"runs outside the episode [0, {(end - ep.start_ns) * 1e-9:.3f}] s"
        )
    i0 = int(np.searchsorted(ep.imu_t_ns, t0, "left"))
    i1 = i0 + window.samples(ep.imu_rate_hz)
    if i1 > len(ep.imu_t_ns) or ep.imu_t_ns[i1 - 1] >= end:
        return (
            f"the window needs {i1 - i0} IMU samples from {(t0 - ep.start_ns) * 1e-9:.3f} s; "
            f"the episode has {int(np.sum(ep.imu_t_ns[i0:] < end))} from there to its end"
        )
    return i0, i1


@dataclass(frozen=True)
class FileTask:
    """Pass 1 for one recording file: read it, write its selected rows to `rows_file`."""

    recipe: Recipe
    path: Path
    source: str  # `<campaign folder>/<file>`, as `reader.read_folders` names it
    rows_file: Path
    skip: dict[int, str] = field(default_factory=dict)  # plan index -> why it is left out


@dataclass
class FilePart:
    """What `read_file` hands back: the file's report and its selected episodes' labels."""

    rows_file: Path
    file: FileReport
    left_out: list[LeftOut]  # by the reader
    declared_rates: list[float]  # per valid episode, the reader's `ReadReport.rates`
    seen: list[int]  # the plan indices of the valid episodes read
    selected: Selected


def read_file(task: FileTask) -> FilePart:
    """Pass 1 on one file (a task of the execution layer). The rows land whole or not at
    all: written to a temporary name and renamed, so a task run twice writes one file."""
    recipe = task.recipe
    report = ReadReport()
    part = FilePart(
        task.rows_file,
        FileReport("", "", 0, False, "", "", 0),
        [],
        [],
        [],
        Selected([task.rows_file]),
    )
    selected = part.selected
    pending: list[tuple[Episode, tuple[int, int]]] = []
    tmp = task.rows_file.with_name(f"{task.rows_file.name}.{os.getpid()}.tmp")
    sink = pa.OSFile(str(tmp), "wb")
    writer = pa.ipc.new_file(sink, split_format.BASE_SCHEMA)
    try:
        for ep in read_session(task.path, report, task.source):
            if ep.index in task.skip:
                selected.left_out.append(
                    LeftOut(ep.episode_id, ep.source, task.skip[ep.index], ep.index)
                )
                continue
            part.seen.append(ep.index)
            part.declared_rates.append(ep.imu_rate_hz)
            selected.imu_read += ep.n_imu
            if not recipe.select.matches(ep.labels, ep.imu_rate_hz):
                continue
            limit = recipe.require.max_dropped_samples
            if limit is not None and ep.dropped_samples > limit:
                selected.left_out.append(
                    LeftOut(
                        ep.episode_id,
                        ep.source,
                        f"{ep.dropped_samples} IMU samples dropped, the recipe allows {limit}",
                        ep.index,
                    )
                )
                continue
            win = window_of(ep, recipe.window)
            if isinstance(win, str):
                selected.left_out.append(LeftOut(ep.episode_id, ep.source, win, ep.index))
                continue
            pending.append((ep, win))
            selected.keys.append(stratum(ep, recipe.splits.stratify))
            selected.labels.append(ep.label)
            selected.rates.setdefault(ep.imu_rate_hz, []).append(ep.source)
            selected.used[ep.source] += 1
            if len(pending) >= BATCH_EPISODES:
                writer.write_batch(split_write.episodes_batch(pending))
                pending = []
        if pending:
            writer.write_batch(split_write.episodes_batch(pending))
    except BaseException:
        writer.close()
        sink.close()
        tmp.unlink(missing_ok=True)
        raise
    writer.close()
    sink.close()
    os.replace(tmp, task.rows_file)
    (part.file,) = report.files
    part.left_out = report.left_out
    return part


def select_rows(
    recipe: Recipe,
    folders: list[Path],
    report: ReadReport,
    rows_dir: Path,
    say: ProgressLike,
    engine: Engine,
    duplicates: Duplicates = Duplicates.REFUSE,
) -> Selected:
    """Pass 1: `read_file` on every file, on `engine`, merged in file order into `report`
    and one `Selected`, as one reader reading the files in turn would have found them.
    Episodes complete in two files of a campaign: see the module docstring."""
    rows_dir.mkdir()
    campaigns = campaign_files(folders)
    tasks = [
        FileTask(recipe, path, source, rows_dir / f"{n:06d}.arrow")
        for n, (path, source) in enumerate(f for _, files in campaigns for f in files)
    ]
    ends = {}  # index of a campaign's last file -> (campaign folder, files)
    k = -1
    for folder, files in campaigns:
        k += len(files)
        if files:
            ends[k] = folder
    parts: list[FilePart] = []
    shown = as_progress(say)
    with shown.task("read", len(tasks), "files") as bar:
        for part in engine.map(read_file, tasks):
            parts.append(part)
            bar.advance()
    again = _drop_duplicates(tasks, parts, ends, duplicates)
    if again:
        shown.say(f"reading {len(again)} files again without the duplicated episodes")
        with shown.task("read again", len(again), "files") as bar:
            for k, part in zip(
                again, engine.map(read_file, [tasks[k] for k in again]), strict=True
            ):
                parts[k] = part
                bar.advance()
    selected = Selected([])
    seen: set[int] = set()
    for n, part in enumerate(parts):
        report.files.append(part.file)
        report.left_out += part.left_out
        for rate in part.declared_rates:
            report.rates.setdefault(rate, []).append(part.file.file)
        seen.update(part.seen)
        got = part.selected
        selected.rows_files.append(part.rows_file)
        selected.keys += got.keys
        selected.labels += got.labels
        for rate, sources in got.rates.items():
            selected.rates.setdefault(rate, []).extend(sources)
        selected.used.update(got.used)
        selected.left_out += got.left_out
        selected.imu_read += got.imu_read
        if n in ends:
            report_missing(ends[n], report, ends[n].parent, seen)
            seen = set()
    return selected


def _drop_duplicates(
    tasks: list[FileTask], parts: list[FilePart], ends: dict[int, Path], policy: Duplicates
) -> list[int]:
    """Find episodes complete in more than one file of a campaign; refuse them, or set
    the `skip` of the tasks whose copy is dropped. Returns the tasks to run again."""
    found: list[tuple[Path, int, list[int]]] = []  # campaign folder, plan index, task numbers
    first = 0
    for last in sorted(ends):
        where: dict[int, list[int]] = {}
        for k in range(first, last + 1):
            for index in parts[k].seen:
                where.setdefault(index, []).append(k)
        found += [(ends[last], i, ks) for i, ks in sorted(where.items()) if len(ks) > 1]
        first = last + 1
    if not found:
        return []
    if policy is Duplicates.REFUSE:
        # what to do first: an error line is cut at `errors.MAX_MESSAGE` characters
        listed = "; ".join(
            f"{folder.name}: episode {i} in {', '.join(tasks[k].path.name for k in ks)}"
            for folder, i, ks in found[:DUPLICATES_LISTED]
        )
        more = (
            f"; and {len(found) - DUPLICATES_LISTED} more" if len(found) > DUPLICATES_LISTED else ""
        )
        raise DamagedData(
            f"{len(found)} episodes are complete in more than one file, and a dataset takes "
            "each episode once: build with --duplicates first or --duplicates last to keep "
            "the copy in the earlier or the later file (`punctures recordings check` the "
            f"folder first): {listed}{more}"
        )
    skips: dict[int, dict[int, str]] = {}
    for _, index, ks in found:
        keep = ks[0] if policy is Duplicates.FIRST else ks[-1]
        why = (
            f"a duplicate: the copy in {tasks[keep].path.name} is kept "
            f"(--duplicates {policy.value})"
        )
        for k in ks:
            if k != keep:
                skips.setdefault(k, {})[index] = why
    for k, skip in skips.items():
        tasks[k] = replace(tasks[k], skip=skip)
    return sorted(skips)


def batches(rows_files: list[Path], size: int) -> Iterator[pa.RecordBatch]:
    """The rows of `rows_files`, in order, in batches of `size` rows (the last shorter):
    the batches one reader writing every file's rows into one file would have made."""
    buf: list[pa.RecordBatch] = []
    held = 0
    for path in rows_files:
        with pa.OSFile(str(path), "rb") as src:
            rows = pa.ipc.open_file(src)
            for b in range(rows.num_record_batches):
                batch = rows.get_batch(b)
                buf.append(batch)
                held += batch.num_rows
                if held < size:
                    continue
                whole = pa.concat_batches(buf) if len(buf) > 1 else buf[0]
                cut = held - held % size
                for start in range(0, cut, size):
                    yield whole.slice(start, size)
                buf = [whole.slice(cut)] if held > cut else []
                held -= cut
    if held:
        yield pa.concat_batches(buf) if len(buf) > 1 else buf[0]
