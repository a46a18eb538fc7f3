"""`datasets build`: recordings and a recipe in, Parquet splits and a catalog entry out.

Two passes, so the build streams (memory does not grow with the campaign):

1. Read the episodes, one task per recording file (`build_files.read_file`, in the order of
   `reader.read_folders`), keep those the recipe selects and whose window fits, and
   append their rows to the file's temporary Arrow IPC file in batches; only the labels
   needed to split come back. The tasks run on the execution layer (`punctures.cluster`:
   this process by default, or a Dask cluster), and their results are taken in file
   order, so the build is the same bytes on any number of workers.
2. Assign splits (`splits.assign`), then read the temporary files back in file order, in
   batches of `BATCH_EPISODES` rows, and write each split's rows, in reading order, with
   `split_write.SplitWriter`, each row's window of the same L samples (format 2).

Everything is written inside a temporary folder under the catalog's folder; only when
the splits are complete and hashed is the folder renamed to `<name>/<version>/`, and the
catalog is rewritten (atomically, under a lock) as the very last step. A failure at any
point leaves the catalog and every existing version as they were.
"""

from __future__ import annotations

import os
import shutil
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.compute as pc

from punctures.cluster import Engine
from punctures.datasets import split_format, split_write
from punctures.datasets.build_files import BATCH_EPISODES, Duplicates, batches, select_rows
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
from punctures.datasets.reader import LeftOut, ReadReport
from punctures.datasets.recipes import Recipe, check_name
from punctures.datasets.splits import assign
from punctures.errors import DamagedData, InvalidInput
from punctures.locks import Locked, exclusive, pid_alive
from punctures.progress import ProgressLike, as_progress
from punctures.recorder.campaign_dir import session_files
from punctures.timestamps import created_utc

BUILD_SUFFIX = ".build-"  # the temporary folder: .NAME-VERSION.build-PID
BUILD_LOCK = ".lock"  # inside it, held while the build runs


@dataclass
class BuildResult:
    entry: DatasetEntry
    status: str  # "created", "unchanged" or "restored" (split files put back)
    report: ReadReport
    left_out: list[LeftOut] = field(default_factory=list)  # every episode not used, and why
    seconds: float = 0.0
    imu_samples_read: int = 0
    restored: list[str] = field(default_factory=list)  # split files put back, and why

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
            "restored": self.restored,
        }


def build_dataset(
    recipe: Recipe,
    folders: list[Path],
    version: str,
    catalog_path: Path,
    *,
    name: str | None = None,
    progress: ProgressLike = None,
    engine: Engine | None = None,
    duplicates: Duplicates = Duplicates.REFUSE,
) -> BuildResult:
    """Build `recipe` from `folders` as NAME@VERSION into the catalog (module docstring),
    reading the files on `engine` (default: in this process). An episode complete in two
    files is refused unless `duplicates` says which copy to keep."""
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
    remove_dead_builds(root)
    work = root / f".{name}-{version}{BUILD_SUFFIX}{os.getpid()}"
    shutil.rmtree(work, ignore_errors=True)
    work.mkdir()
    with exclusive(work / BUILD_LOCK, wait=False, what=f"the build folder {work}"):
        try:
            engine = engine or Engine()
            result = _build(
                recipe, folders, name, version, catalog, work, progress, engine, duplicates
            )
            result.seconds = time.perf_counter() - t_start
            return result
        finally:
            shutil.rmtree(work, ignore_errors=True)


def remove_dead_builds(root: Path) -> list[Path]:
    """Remove the temporary folders (`.NAME-VERSION.build-PID`) that builds killed before
    they could clean up left in the catalog's folder `root`; only those whose process is
    gone and whose lock is free (a build holds its folder's lock: a build on another
    machine sharing the folder has a PID this one cannot see), so a build running beside
    this one keeps its folder. The folders removed."""
    removed = []
    for path in root.glob(f".*{BUILD_SUFFIX}*"):
        pid = path.name.rpartition(BUILD_SUFFIX)[2]
        if not (path.is_dir() and pid.isdigit()) or pid_alive(int(pid)):
            continue
        try:
            with exclusive(path / BUILD_LOCK, wait=False):
                shutil.rmtree(path, ignore_errors=True)
        except (Locked, OSError):
            continue
        removed.append(path)
    return removed


def _build(
    recipe: Recipe,
    folders: list[Path],
    name: str,
    version: str,
    catalog: Catalog,
    work: Path,
    progress: ProgressLike,
    engine: Engine,
    duplicates: Duplicates = Duplicates.REFUSE,
) -> BuildResult:
    """The two passes of the module docstring, step by step, inside the folder `work`."""
    report = ReadReport()
    shown = as_progress(progress)
    say = shown.say
    ref = f"{name}@{version}"
    selected = select_rows(recipe, folders, report, work / "rows", shown, engine, duplicates)
    _check_inputs(report, folders, selected.rates, recipe)
    left_out = report.left_out + selected.left_out
    _check_requirements(recipe, ref, selected.labels, left_out, report)
    say(f"selected {len(selected.keys)} episodes from {len(report.files)} files; writing splits")
    assignment = assign(selected.keys, recipe.splits.ratios, recipe.splits.seed)
    out_dir = work / "splits"
    rate = next(iter(selected.rates), 0.0)  # one rate: `_check_inputs` refused several
    n_samples = recipe.window.samples(rate)
    rows = _write_splits(recipe, ref, selected.rows_files, assignment, out_dir, n_samples)
    splits = _split_entries(name, version, out_dir, rows, selected.labels, assignment)
    everything_left = left_out + report.missing
    entry = _dataset_entry(recipe, name, version, report, selected.used, splits, everything_left)
    status, restored = _register(catalog, entry, out_dir)
    return BuildResult(
        entry,
        status,
        report,
        everything_left,
        imu_samples_read=selected.imu_read,
        restored=restored,
    )


def _write_splits(
    recipe: Recipe,
    ref: str,
    rows_files: list[Path],
    assignment: list[str],
    out_dir: Path,
    n_samples: int,
) -> dict[str, int]:
    """Pass 2: each split's rows from `rows_files`, in reading order, into
    `out_dir/<split>.parquet` (windows of `n_samples`); the rows written per split.
    `rows_files` are removed."""
    names = list(recipe.splits.ratios)
    recipe_dict = recipe.to_dict()
    out_dir.mkdir()
    writers = {
        s: split_write.SplitWriter(
            out_dir / f"{s}.parquet", split_format.split_schema(ref, recipe_dict, s, n_samples)
        )
        for s in names
    }
    widths: set[int] = set()
    try:
        start = 0
        for batch in batches(rows_files, BATCH_EPISODES):
            _check_one_actuator(widths, batch)
            mine = assignment[start : start + batch.num_rows]
            start += batch.num_rows
            for s in names:
                idx = [i for i, a in enumerate(mine) if a == s]
                if idx:
                    writers[s].add(batch.take(pa.array(idx, pa.int32())))
    finally:
        for w in writers.values():
            w.close()
    for path in rows_files:
        path.unlink()
    return {s: w.rows for s, w in writers.items()}


def _check_one_actuator(widths: set[int], batch: pa.RecordBatch) -> None:
    """A dataset holds the pressure of one actuator: every sample's inner list of the
    same chamber count (`widths`: the counts seen so far, updated)."""
    samples = pc.list_flatten(batch.column("pressure_kpa"))
    widths.update(int(w) for w in pc.unique(pc.list_value_length(samples)).to_pylist())
    if len(widths) > 1:
        raise InvalidInput(
            "--from",
            "the selected episodes' pressure comes from actuators of "
            f"{' and '.join(map(str, sorted(widths)))} chambers; build one dataset per "
            "actuator (--from its campaigns, or select.campaigns in the recipe)",
        )


def _split_entries(
    name: str,
    version: str,
    out_dir: Path,
    rows: dict[str, int],
    labels: list[str],
    assignment: list[str],
) -> list[SplitEntry]:
    """The catalog's record of each written split: rows, bytes, sha256, classes."""
    splits = []
    for s, n_rows in rows.items():
        path = out_dir / f"{s}.parquet"
        classes = Counter(lab for lab, a in zip(labels, assignment, strict=True) if a == s)
        splits.append(
            SplitEntry(
                name=s,
                path=f"{name}/{version}/{s}.parquet",
                rows=n_rows,
                bytes=path.stat().st_size,
                sha256=sha256_file(path),
                classes={k: classes.get(k, 0) for k in ("working", "punctured")},
            )
        )
    return splits


def _dataset_entry(
    recipe: Recipe,
    name: str,
    version: str,
    report: ReadReport,
    used: Counter[str],
    splits: list[SplitEntry],
    everything_left: list[LeftOut],
) -> DatasetEntry:
    """The catalog entry of the new version (left-out episodes listed up to a limit)."""
    sources = tuple(
        SourceFile(
            f.file,
            f.sha256,
            f.bytes,
            f.campaign,
            f.campaign_id,
            used.get(f.file, 0),
            f.rig_profile,
            f.rig_profile_sha256,
        )
        for f in report.files
    )
    entry = DatasetEntry(
        name=name,
        version=version,
        created_utc=created_utc(),
        code_version=code_version(),
        recipe_sha256=recipe.sha256(),
        recipe=recipe.to_dict(),
        sources=sources,
        splits=tuple(splits),
        left_out={
            "count": len(everything_left),
            "episodes": [lo.__dict__ | {} for lo in everything_left[:LEFT_OUT_LISTED]],
        },
    )
    for lo in entry.left_out["episodes"]:
        lo.pop("index", None)
    return entry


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


def _restore(catalog: Catalog, entry: DatasetEntry, built: Path) -> list[str]:
    """Put back the split files of a catalogued version that went missing or changed on
    disk, from the same bytes just built (`entry` is the catalogued content); what was
    put back, and why."""
    restored = []
    for split in entry.splits:
        final = catalog.split_path(entry, split)
        if final.is_file() and sha256_file(final) == split.sha256:
            continue
        why = "changed" if final.is_file() else "missing"
        final.parent.mkdir(parents=True, exist_ok=True)
        os.replace(built / Path(split.path).name, final)
        restored.append(f"{split.path} ({why})")
    return restored


def _register(catalog: Catalog, entry: DatasetEntry, built: Path) -> tuple[str, list[str]]:
    """Move the built splits into place and add the entry; the catalog is written last.
    A version already catalogued with this content gets back any split file that went
    missing or changed (status "restored")."""
    with locked(catalog.path):
        current = load_catalog(catalog.path, must_exist=False)
        old = current.find(entry.name, entry.version)
        if old is not None:
            if old.content() == entry.content():
                restored = _restore(current, old, built)
                return ("restored" if restored else "unchanged"), restored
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
        return "created", []
