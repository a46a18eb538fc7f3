"""`datasets build`: recordings and a recipe in, Parquet splits and a catalog entry out.

Two passes, so the build streams (memory does not grow with the campaign):

1. Read the episodes (`reader.read_folders`), keep those the recipe selects and whose
   window fits, and append their rows to a temporary Arrow IPC file in batches; only the
   labels needed to split stay in memory.
2. Assign splits (`splits.assign`), then read the temporary file back batch by batch and
   write each split's rows, in reading order, with `split_format.SplitWriter`.

Everything is written inside a temporary folder under the catalog's folder; only when
the splits are complete and hashed is the folder renamed to `<name>/<version>/`, and the
catalog is rewritten (atomically, under a lock) as the very last step. A failure at any
point leaves the catalog and every existing version as they were.
"""

from __future__ import annotations

import os
import shutil
import sys
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa

from punctures.datasets import split_format
from punctures.datasets.catalog import (
    LEFT_OUT_LISTED,
    Catalog,
    DatasetEntry,
    SourceFile,
    SplitEntry,
    check_version,
    code_version,
    load_catalog,
    locked,
    save_catalog,
    sha256_file,
)
from punctures.datasets.reader import Episode, LeftOut, ReadReport, read_folders
from punctures.datasets.recipes import Recipe, Window, check_name
from punctures.datasets.splits import assign
from punctures.errors import DamagedData, InvalidInput
from punctures.recorder.campaign_dir import session_files

BATCH_EPISODES = 64


@dataclass
class BuildResult:
    entry: DatasetEntry
    status: str  # "created" or "unchanged"
    report: ReadReport
    left_out: list[LeftOut] = field(default_factory=list)  # every episode not used, and why
    seconds: float = 0.0
    imu_samples_read: int = 0

    def to_dict(self) -> dict[str, Any]:
        return {
            "dataset": self.entry.ref,
            "status": self.status,
            "rows": self.entry.rows,
            "splits": {s.name: {"rows": s.rows, "classes": s.classes} for s in self.entry.splits},
            "left_out": [lo.__dict__ for lo in self.left_out],
            "file_problems": {f.file: f.problems for f in self.report.files if f.problems},
            "seconds": round(self.seconds, 3),
            "imu_samples_read": self.imu_samples_read,
        }


def _stratum(ep: Episode, keys: tuple[str, ...]) -> tuple[Any, ...]:
    values = {
        "chamber": ep.chamber,
        "label": ep.label,
        "diameter_mm": round(ep.diameter_mm, 6),
        "contact": bool(ep.labels["contact"]),
        "protocol": ep.labels["protocol"],
        "campaign": ep.labels["campaign"],
    }
    return tuple(values[k] for k in keys)


def build_dataset(
    recipe: Recipe,
    folders: list[Path],
    version: str,
    catalog_path: Path,
    *,
    name: str | None = None,
    progress: Callable[[str], None] | None = None,
) -> BuildResult:
    """Build `recipe` from `folders` as NAME@VERSION into the catalog (module docstring)."""
    t_start = time.perf_counter()
    name = check_name("--name", name or recipe.name)
    check_version(version)
    catalog = load_catalog(catalog_path, must_exist=False)  # a damaged catalog stops here
    for folder in folders:
        if not folder.is_dir():
            raise InvalidInput("--from", f"{folder} is not a folder of recordings")
        if not session_files(folder, depth=None):
            raise InvalidInput(
                "--from",
                f"{folder} holds no session-*.mcap recordings; record a campaign with "
                "`punctures record` or convert CSV files with `punctures datasets import-csv`",
            )
    root = catalog.root
    root.mkdir(parents=True, exist_ok=True)
    work = root / f".{name}-{version}.build-{os.getpid()}"
    shutil.rmtree(work, ignore_errors=True)
    work.mkdir()
    try:
        result = _build(recipe, folders, name, version, catalog, work, progress)
        result.seconds = time.perf_counter() - t_start
        return result
    finally:
        shutil.rmtree(work, ignore_errors=True)


def window_of(ep: Episode, window: Window) -> tuple[int, int] | str:
    """(first, last + 1) IMU sample indices of the recipe's window, or why it has none."""
    if window.anchor == "episode_start":
        anchor = ep.start_ns
    else:
        mine = (ep.valve_chamber == ep.chamber) & (ep.valve_kind == 0) & ep.valve_open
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
    i1 = int(np.searchsorted(ep.imu_t_ns, t1, "left"))
    return i0, i1


def _build(
    recipe: Recipe,
    folders: list[Path],
    name: str,
    version: str,
    catalog: Catalog,
    work: Path,
    progress: Callable[[str], None] | None,
) -> BuildResult:
    report = ReadReport()
    say = progress or (lambda _text: None)
    ref = f"{name}@{version}"
    # pass 1: select, window, rows into a temporary Arrow file
    tmp_rows = work / "rows.arrow"
    keys: list[tuple[Any, ...]] = []
    labels: list[str] = []
    rates: dict[float, list[str]] = {}
    used: Counter[str] = Counter()
    left_out: list[LeftOut] = []
    pending: list[tuple[Episode, tuple[int, int]]] = []
    imu_read = 0
    last_note = time.monotonic()
    sink = pa.OSFile(str(tmp_rows), "wb")
    writer = pa.ipc.new_file(sink, split_format.BASE_SCHEMA)
    try:
        for ep in read_folders(folders, report):
            imu_read += ep.n_imu
            if not recipe.select.matches(ep.labels, ep.imu_rate_hz):
                continue
            limit = recipe.require.max_dropped_samples
            if limit is not None and ep.dropped_samples > limit:
                left_out.append(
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
                left_out.append(LeftOut(ep.episode_id, ep.source, win, ep.index))
                continue
            pending.append((ep, win))
            keys.append(_stratum(ep, recipe.splits.stratify))
            labels.append(ep.label)
            rates.setdefault(ep.imu_rate_hz, []).append(ep.source)
            used[ep.source] += 1
            if len(pending) >= BATCH_EPISODES:
                writer.write_batch(split_format.episodes_batch(pending))
                pending = []
            if time.monotonic() - last_note > 2.0:
                last_note = time.monotonic()
                say(f"read {len(report.files)} files, {len(keys)} episodes selected")
        if pending:
            writer.write_batch(split_format.episodes_batch(pending))
            pending = []
    finally:
        writer.close()
        sink.close()
    _check_inputs(report, folders, rates, recipe)
    left_out = report.left_out + left_out
    _check_requirements(recipe, ref, labels, left_out, report)
    say(f"selected {len(keys)} episodes from {len(report.files)} files; writing splits")

    # pass 2: splits
    names = list(recipe.splits.ratios)
    assignment = assign(keys, recipe.splits.ratios, recipe.splits.seed)
    recipe_dict = recipe.to_dict()
    out_dir = work / "splits"
    out_dir.mkdir()
    writers = {
        s: split_format.SplitWriter(
            out_dir / f"{s}.parquet", split_format.split_schema(ref, recipe_dict, s)
        )
        for s in names
    }
    try:
        with pa.OSFile(str(tmp_rows), "rb") as src:
            rows = pa.ipc.open_file(src)
            start = 0
            for b in range(rows.num_record_batches):
                batch = rows.get_batch(b)
                mine = assignment[start : start + batch.num_rows]
                start += batch.num_rows
                for s in names:
                    idx = [i for i, a in enumerate(mine) if a == s]
                    if idx:
                        writers[s].add(batch.take(pa.array(idx, pa.int32())))
    finally:
        for w in writers.values():
            w.close()
    (tmp_rows).unlink()

    splits = []
    for s in names:
        path = out_dir / f"{s}.parquet"
        classes = Counter(lab for lab, a in zip(labels, assignment, strict=True) if a == s)
        splits.append(
            SplitEntry(
                name=s,
                path=f"{name}/{version}/{s}.parquet",
                rows=writers[s].rows,
                bytes=path.stat().st_size,
                sha256=sha256_file(path),
                classes={k: classes.get(k, 0) for k in ("working", "punctured")},
            )
        )
    sources = tuple(
        SourceFile(f.file, f.sha256, f.bytes, f.campaign, f.campaign_id, used.get(f.file, 0))
        for f in report.files
    )
    everything_left = left_out + report.missing
    entry = DatasetEntry(
        name=name,
        version=version,
        created_utc=time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        code_version=code_version(),
        recipe_sha256=recipe.sha256(),
        recipe=recipe_dict,
        sources=sources,
        splits=tuple(splits),
        left_out={
            "count": len(everything_left),
            "episodes": [lo.__dict__ | {} for lo in everything_left[:LEFT_OUT_LISTED]],
        },
    )
    for lo in entry.left_out["episodes"]:
        lo.pop("index", None)
    status = _register(catalog, entry, out_dir)
    imu = imu_read
    return BuildResult(entry, status, report, everything_left, imu_samples_read=imu)


def _check_inputs(
    report: ReadReport, folders: list[Path], rates: dict[float, list[str]], recipe: Recipe
) -> None:
    if report.episodes == 0 and not report.left_out:
        detail = "; ".join(f"{f.file}: {f.problems[0]}" for f in report.files if f.problems)
        raise InvalidInput(
            "--from",
            f"no labelled episodes in {', '.join(map(str, folders))} "
            f"({detail or 'no episode boundaries'}); datasets are built from recordings with "
            "labelled episodes: record with `punctures record`, or convert other data with "
            "`punctures datasets import-csv`, which writes the labels",
        )
    if len(rates) > 1:
        parts = ", ".join(
            f"{r:g} Hz ({len(files)} episodes, e.g. {files[0]})"
            for r, files in sorted(rates.items())
        )
        raise InvalidInput(
            recipe.name,
            f"mixed IMU sample rates among the selected episodes: {parts}; build one dataset "
            "per rate (set select.imu_rate_hz in the recipe) or pass --from folders of one rate",
        )


def _check_requirements(
    recipe: Recipe, ref: str, labels: list[str], left_out: list[LeftOut], report: ReadReport
) -> None:
    counts = Counter(labels)
    req = recipe.require
    short: list[str] = []
    if len(labels) < req.min_episodes:
        short.append(f"at least {req.min_episodes} episodes, {len(labels)} selected")
    for cls, n in req.min_per_class.items():
        if counts.get(cls, 0) < n:
            short.append(f"at least {n} {cls} episodes, {counts.get(cls, 0)} selected")
    if not short:
        return
    why = ""
    lost = left_out + report.missing
    if lost:
        first = lost[0]
        why = (
            f"; {len(lost)} episodes were left out (e.g. {first.episode_id}: {first.reason}); "
            "record them again (`punctures record PLAN --out DIR --resume`) or lower the "
            "recipe's `require`"
        )
    else:
        why = "; the recordings hold fewer episodes than the recipe needs: check --from and the recipe's `select`"
    damage = [f"{f.file}: {f.problems[0]}" for f in report.files if f.problems]
    if damage:
        why += f" (damage found: {'; '.join(damage[:3])})"
    raise DamagedData(f"{ref}: the recipe {recipe.name!r} needs " + " and ".join(short) + why)


def _same_files(a: Path, splits: list[SplitEntry] | tuple[SplitEntry, ...]) -> bool:
    return all(
        (a / Path(s.path).name).is_file() and sha256_file(a / Path(s.path).name) == s.sha256
        for s in splits
    )


def _differences(old: DatasetEntry, new: DatasetEntry) -> list[str]:
    out = []
    if old.recipe_sha256 != new.recipe_sha256:
        out.append("the recipe differs")
    if sorted(s.sha256 for s in old.sources) != sorted(s.sha256 for s in new.sources):
        out.append("the source recordings differ")
    for o, n in zip(old.splits, new.splits, strict=False):
        if o.sha256 != n.sha256:
            out.append(f"split {o.name} differs ({o.rows} rows before, {n.rows} now)")
    if [s.name for s in old.splits] != [s.name for s in new.splits]:
        out.append("the split names differ")
    return out or ["the content differs"]


def _bumps(version: str) -> str:
    major, minor, patch = (int(x) for x in version.split("."))
    return f"{major}.{minor}.{patch + 1} or {major}.{minor + 1}.0"


def _register(catalog: Catalog, entry: DatasetEntry, built: Path) -> str:
    """Move the built splits into place and add the entry; the catalog is written last."""
    with locked(catalog.path):
        current = load_catalog(catalog.path, must_exist=False)
        old = current.find(entry.name, entry.version)
        if old is not None:
            if old.content() == entry.content():
                return "unchanged"
            raise InvalidInput(
                entry.ref,
                f"already in {current.path} with other content ({'; '.join(_differences(old, entry))}); "
                f"versions are immutable: build it as a new version, e.g. --version {_bumps(entry.version)}",
            )
        final = current.root / entry.name / entry.version
        if final.exists():
            if not _same_files(final, entry.splits):
                raise InvalidInput(
                    entry.ref,
                    f"{final} exists but is not in {current.path.name} and holds other files; "
                    "move it away or choose another --version",
                )
            shutil.rmtree(built)
        else:
            final.parent.mkdir(parents=True, exist_ok=True)
            os.rename(built, final)
        current.entries.append(entry)
        save_catalog(current)
        return "created"


def stderr_progress(text: str) -> None:
    sys.stderr.write(text + "\n")
    sys.stderr.flush()
