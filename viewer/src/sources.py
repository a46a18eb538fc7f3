"""Resolving SOURCE: an MCAP file or campaign folder, a dataset split, or a report folder.

Order of the tests, and why: an existing path wins (a folder may be called `a@b`), then
`NAME@VERSION[:split]` goes to the catalog. Whatever cannot be read as one of the four
kinds is one `InvalidInput` (exit 2) naming SOURCE and listing what is accepted.
"""

from __future__ import annotations

from pathlib import Path

from punctures.errors import InvalidInput
from punctures.viewer.filters import EpisodeFilter, apply_filter, check_filter, summarise
from punctures.viewer.model import ViewData
from punctures.viewer.read_dataset import check_ref_shape, read_dataset_ref, read_split_file
from punctures.viewer.read_mcap import read_recordings, recording_files
from punctures.viewer.read_report import (
    filter_report,
    keep_reported,
    read_report,
    report_catalog,
    report_folder,
)

KINDS = (
    "an .mcap session file, a campaign folder of session-*.mcap files, a dataset split "
    "NAME@VERSION[:split] (for example dataset1@1.0.0:test), a .parquet split file, or an "
    "evaluation report folder (holding episode_scores.parquet)"
)


def source_kind(source: str) -> str:
    """`recording`, `dataset`, `split-file` or `report`; anything else raises InvalidInput."""
    path = Path(source)
    if path.is_file():
        if path.suffix == ".mcap":
            return "recording"
        if path.suffix == ".parquet":
            return "split-file"
        raise InvalidInput(source, f"is a file of no known kind; SOURCE is {KINDS}")
    if path.is_dir():
        if report_folder(path) is not None:
            return "report"
        if recording_files(path):
            return "recording"
        raise InvalidInput(
            source, f"is a folder with no recording or report in it; SOURCE is {KINDS}"
        )
    if "@" in source:
        check_ref_shape(source)
        return "dataset"
    raise InvalidInput(source, f"no such file or folder; SOURCE is {KINDS}")


def load_source(source: str, flt: EpisodeFilter, catalog: Path | None = None) -> ViewData:
    """Read SOURCE and apply the filters; the result is ready to log."""
    check_filter(flt)
    kind = source_kind(source)
    path = Path(source)
    if kind == "recording":
        files = [path] if path.is_file() else recording_files(path)
        episodes, notes = read_recordings(files)
        if episodes:  # the recordings' own actuator says which chambers exist
            check_filter(flt, max(int(e.labels["rig_chambers"]) for e in episodes))
        shown = apply_filter(episodes, flt, source)
        return ViewData("recording", path.name, shown, notes=notes)
    if kind == "split-file":
        episodes, name = read_split_file(path)
        return ViewData("dataset", name, apply_filter(episodes, flt, source))
    if kind == "dataset":
        episodes, name = read_dataset_ref(source, catalog)
        return ViewData("dataset", name, apply_filter(episodes, flt, source))
    return _load_report(path, flt, catalog)


def _load_report(path: Path, flt: EpisodeFilter, catalog: Path | None) -> ViewData:
    folder = report_folder(path)
    assert folder is not None
    report, datasets = read_report(folder)
    report = filter_report(report, flt)
    if not report.scores and report.severity is None:
        raise InvalidInput("filters", f"no episode of the report {path} matches {flt.describe()}")
    notes: list[str] = []
    catalog = catalog or report_catalog(folder)
    episodes = []
    if catalog is None:
        notes.append(
            f"no catalog.yaml beside {folder}: scores shown without signals (pass --catalog)"
        )
    else:
        for name, ref in datasets.items():
            try:
                eps, _ = read_dataset_ref(ref, catalog)
            except InvalidInput as err:
                notes.append(f"signals of {name} not shown: {err}")
                continue
            episodes += [e for e in eps if flt.accepts(e)]
        episodes = keep_reported(episodes, report)
        if flt.limit is not None:
            episodes = episodes[: flt.limit]
    if episodes:
        notes.append(f"signals of {len(episodes)} test episodes: {summarise(episodes)}")
    return ViewData("report", folder.parent.name + "/" + folder.name, episodes, report, notes)
