"""Episodes out of a catalogued dataset split (`NAME@VERSION:split`) or a split file.

Both go through the datasets' one split reader (`split_format.read_split`); a catalogued
split is opened with `catalog.open_split`, so the catalog decides where it lives and its
sha256 is checked before anything is shown. Every valve event is shown as executed (not
only the chamber under test's), with the label and force columns.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from punctures.datasets.catalog import open_split
from punctures.datasets.split_format import ListColumn, SplitColumns, read_split
from punctures.errors import InvalidInput
from punctures.recorder.units import IMU_AXES
from punctures.viewer.model import Episode

# Label columns shown as text, in this order, when the split has them.
LABEL_COLUMNS = ("campaign", "failed_chambers", "rig_id", "rig_kind", "repetition", "source")


def _ns(t_s: np.ndarray, start_ns: int) -> np.ndarray:
    """Seconds from the episode start back to the rig clock in ns (exact to 1 ns)."""
    return start_ns + np.rint(np.asarray(t_s, dtype=np.float64) * 1e9).astype(np.int64)


def read_dataset_ref(ref: str, catalog_path: Path | None) -> tuple[list[Episode], str]:
    """Resolve `NAME@VERSION[:split]` through the catalog; (episodes, shown name)."""
    split, _entry = open_split(ref, catalog_path)
    return to_episodes(split), split.name


def read_split_file(path: Path) -> tuple[list[Episode], str]:
    """A Parquet split given by its path (no catalog, so no checksum to compare)."""
    return to_episodes(read_split(path)), path.name


def _label(split: SplitColumns, column: str, i: int) -> object:
    """Row i of a label column as a plain Python value (a list for a list column)."""
    values = getattr(split, column)
    if isinstance(values, ListColumn):
        return values.row(i).tolist()
    value = values[i]
    return value.item() if isinstance(value, np.generic) else value


def to_episodes(split: SplitColumns) -> list[Episode]:
    """The viewer's episodes of a split, signals in float64, times on the rig clock."""
    imu = [split.imu(axis).rows(np.float64) for axis in IMU_AXES]
    valve_t, valve_chamber = split.valve_t_s.rows(np.float64), split.valve_chamber.rows(int)
    valve_kind, valve_open = split.valve_kind.rows(), split.valve_open.rows(bool)
    # pressure is shown only when every episode of the split has it, as the pipeline reads it
    has_pressure = (
        split.pressure_kpa is not None and split.pressure_kpa.null_count == 0 and len(split) > 0
    )
    labels_here = [c for c in LABEL_COLUMNS if getattr(split, c) is not None]
    out: list[Episode] = []
    for i in range(len(split)):
        start = 0 if split.start_ns is None else int(split.start_ns[i])
        labels = {c: _label(split, c, i) for c in labels_here}
        ep = Episode(
            key=str(split.episode_id[i]),
            chamber=int(split.chamber[i]),
            label="punctured" if split.is_punctured[i] else "working",
            diameter_mm=round(float(split.diameter_mm[i]), 4),
            contact=bool(split.contact[i]),
            protocol=str(split.protocol[i]),
            start_ns=start,
            imu_t_ns=_ns(split.t_s.row(i), start),
            accel=np.column_stack([a[i] for a in imu[:3]]),
            gyro=np.column_stack([a[i] for a in imu[3:]]),
            valve_t_ns=_ns(valve_t[i], start),
            valve_chamber=valve_chamber[i],
            valve_kind=valve_kind[i],
            valve_open=valve_open[i],
            labels={"episode_id": str(split.episode_id[i]), **labels, "dataset": split.name},
        )
        if has_pressure and split.pressure_t_s is not None and split.pressure_kpa is not None:
            ep.pressure_t_ns = _ns(split.pressure_t_s.row(i), start)
            ep.pressure_kpa = split.pressure_kpa.row(i).astype(np.float64)
        force_t = split.force_t_s
        if force_t is not None and not force_t.is_null(i) and len(force_t.row(i)):
            assert split.force_n is not None, f"{split.path}: force_t_s without force_n"
            ep.force_t_ns = _ns(force_t.row(i), start)
            ep.force_n = split.force_n.row(i).astype(np.float64)
        out.append(ep)
    return out


def check_ref_shape(ref: str) -> None:
    """`NAME@VERSION[:split]` with a version like 1.0.0; anything else is a usage error."""
    name, _, rest = ref.partition("@")
    version = rest.partition(":")[0]
    if not name or not version:
        raise InvalidInput(ref, "not NAME@VERSION[:split], for example dataset1@1.0.0")
