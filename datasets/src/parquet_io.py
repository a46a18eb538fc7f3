"""The Parquet split files: their schema, episodes to rows, and byte-stable writing.

The columns are the contract of docs/dataset-format.md. Determinism (same inputs, same
bytes) comes from: rows in a fixed order (reading order, see `reader.read_folders`),
row groups of exactly `ROWS_PER_GROUP` rows whatever the batches were, fixed writer
options (`WRITER_OPTIONS`, pinned pyarrow), and nothing time- or host-dependent in the
file: the creation time and the code version live in catalog.yaml only.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from punctures.datasets.reader import VALVE_KINDS, Episode
from punctures.datasets.recipes import Window
from punctures.recorder.kinds import Valve

FORMAT_VERSION = "1"
ROWS_PER_GROUP = 64
WRITER_OPTIONS: dict[str, Any] = {
    "compression": "zstd",
    "compression_level": 3,
    "use_dictionary": True,
    "write_statistics": True,
    "version": "2.6",
    "data_page_version": "1.0",
    "store_schema": True,
    "write_page_index": False,
}

_l = pa.list_
SCHEMA_FIELDS: list[tuple[str, pa.DataType]] = [
    ("episode_id", pa.string()),
    ("campaign", pa.string()),
    ("protocol", pa.string()),
    ("chamber", pa.int8()),
    ("label", pa.string()),
    ("is_punctured", pa.bool_()),
    ("diameter_mm", pa.float32()),
    ("failed_chambers", _l(pa.int8())),
    ("failed_diameters_mm", _l(pa.float32())),
    ("contact", pa.bool_()),
    ("rig_id", pa.string()),
    ("rig_kind", pa.string()),
    ("repetition", pa.int32()),
    ("source", pa.string()),
    ("start_ns", pa.int64()),
    ("imu_rate_hz", pa.float32()),
    ("n_samples", pa.int32()),
    ("window_start_s", pa.float32()),
    ("dropped_samples", pa.int32()),
    ("duplicated_samples", pa.int32()),
    ("max_gap_ms", pa.float32()),
    ("flagged", pa.bool_()),
    ("rig_quality", pa.string()),
    ("t_s", _l(pa.float64())),
    ("accel_x", _l(pa.float32())),
    ("accel_y", _l(pa.float32())),
    ("accel_z", _l(pa.float32())),
    ("gyro_x", _l(pa.float32())),
    ("gyro_y", _l(pa.float32())),
    ("gyro_z", _l(pa.float32())),
    ("valve_t_s", _l(pa.float64())),
    ("valve_chamber", _l(pa.int8())),
    ("valve_kind", _l(pa.string())),
    ("valve_open", _l(pa.bool_())),
    ("pressure_t_s", _l(pa.float64())),
    ("pressure_kpa", _l(_l(pa.float32()))),
    ("force_t_s", _l(pa.float64())),
    ("force_n", _l(pa.float32())),
]
UNITS = {
    "diameter_mm": "mm",
    "failed_diameters_mm": "mm",
    "start_ns": "ns (rig clock)",
    "imu_rate_hz": "Hz",
    "window_start_s": "s from episode start",
    "max_gap_ms": "ms",
    "t_s": "s from episode start",
    "accel_x": "m/s^2",
    "accel_y": "m/s^2",
    "accel_z": "m/s^2",
    "gyro_x": "rad/s",
    "gyro_y": "rad/s",
    "gyro_z": "rad/s",
    "valve_t_s": "s from episode start",
    "pressure_t_s": "s from episode start",
    "pressure_kpa": "kPa gauge",
    "force_t_s": "s from episode start",
    "force_n": "N",
}
BASE_SCHEMA = pa.schema([pa.field(n, t) for n, t in SCHEMA_FIELDS])
IMU_AXES = ("accel_x", "accel_y", "accel_z", "gyro_x", "gyro_y", "gyro_z")


def split_schema(dataset: str, recipe: dict[str, Any], split: str) -> pa.Schema:
    """The schema of one split file, with the metadata the contract lists."""
    return BASE_SCHEMA.with_metadata(
        {
            "punctures.units": json.dumps(UNITS, sort_keys=True),
            "punctures.format_version": FORMAT_VERSION,
            "punctures.dataset": dataset,
            "punctures.recipe": json.dumps(recipe, sort_keys=True),
            "punctures.split": split,
        }
    )


def window_of(ep: Episode, window: Window) -> tuple[int, int] | str:
    """(first, last + 1) IMU sample indices of the recipe's window, or why it has none."""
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
    i1 = int(np.searchsorted(ep.imu_t_ns, t1, "left"))
    return i0, i1


_NP_TYPES = {
    pa.float64(): np.float64,
    pa.float32(): np.float32,
    pa.int8(): np.int8,
    pa.bool_(): np.bool_,
}


def _offsets(lengths: Sequence[int]) -> pa.Array:
    return pa.array(np.concatenate(([0], np.cumsum(lengths, dtype=np.int64))).astype(np.int32))


def _lists(parts: Sequence[np.ndarray | None], dtype: pa.DataType) -> pa.Array:
    """A list column from per-row numpy arrays (None: a null row)."""
    lengths = [0 if p is None else len(p) for p in parts]
    np_type = _NP_TYPES[dtype]
    flat = [p for p in parts if p is not None and len(p)]
    values = np.concatenate(flat).astype(np_type, copy=False) if flat else np.zeros(0, np_type)
    mask = None
    if any(p is None for p in parts):
        mask = pa.array([p is None for p in parts])
    return pa.ListArray.from_arrays(_offsets(lengths), pa.array(values, dtype), mask=mask)


def _nested(parts: Sequence[np.ndarray | None]) -> pa.Array:
    """list<list<float32>> from per-row (m, k) arrays (None: a null row)."""
    rows = [0 if p is None else len(p) for p in parts]
    flat = [p for p in parts if p is not None and len(p)]
    width = flat[0].shape[1] if flat else 0
    values = np.concatenate(flat).astype(np.float32) if flat else np.zeros((0, width), np.float32)
    inner_offsets = pa.array(np.arange(0, values.size + 1, max(width, 1), dtype=np.int32))
    inner = pa.ListArray.from_arrays(inner_offsets, pa.array(values.reshape(-1)))
    mask = pa.array([p is None for p in parts]) if any(p is None for p in parts) else None
    return pa.ListArray.from_arrays(_offsets(rows), inner, mask=mask)


def episodes_batch(items: Sequence[tuple[Episode, tuple[int, int]]]) -> pa.RecordBatch:
    """Rows for (episode, window indices) pairs, column by column (no loop per sample)."""
    eps = [e for e, _ in items]
    lab = [e.labels for e in eps]

    def rel(t: np.ndarray | None, e: Episode) -> np.ndarray | None:
        return None if t is None else (t - e.start_ns) * 1e-9

    cols: dict[str, pa.Array] = {
        "episode_id": pa.array([e.episode_id for e in eps], pa.string()),
        "campaign": pa.array([x["campaign"] for x in lab], pa.string()),
        "protocol": pa.array([x["protocol"] for x in lab], pa.string()),
        "chamber": pa.array([e.chamber for e in eps], pa.int8()),
        "label": pa.array([e.label for e in eps], pa.string()),
        "is_punctured": pa.array([e.label == "punctured" for e in eps], pa.bool_()),
        "diameter_mm": pa.array([e.diameter_mm for e in eps], pa.float32()),
        "failed_chambers": _lists([np.asarray(x["failed_chambers"]) for x in lab], pa.int8()),
        "failed_diameters_mm": _lists(
            [np.asarray(x["failed_diameters_mm"]) for x in lab], pa.float32()
        ),
        "contact": pa.array([bool(x["contact"]) for x in lab], pa.bool_()),
        "rig_id": pa.array([x["rig_id"] for x in lab], pa.string()),
        "rig_kind": pa.array([e.rig_kind for e in eps], pa.string()),
        "repetition": pa.array([int(x["repetition"]) for x in lab], pa.int32()),
        "source": pa.array([e.source for e in eps], pa.string()),
        "start_ns": pa.array([e.start_ns for e in eps], pa.int64()),
        "imu_rate_hz": pa.array([e.imu_rate_hz for e in eps], pa.float32()),
        "n_samples": pa.array([i1 - i0 for _, (i0, i1) in items], pa.int32()),
        "window_start_s": pa.array(
            [(e.imu_t_ns[i0] - e.start_ns) * 1e-9 if i1 > i0 else 0.0 for e, (i0, i1) in items],
            pa.float32(),
        ),
        "dropped_samples": pa.array([e.dropped_samples for e in eps], pa.int32()),
        "duplicated_samples": pa.array([e.duplicated_samples for e in eps], pa.int32()),
        "max_gap_ms": pa.array([e.max_gap_ms for e in eps], pa.float32()),
        "flagged": pa.array([e.flagged for e in eps], pa.bool_()),
        "rig_quality": pa.array([e.rig_quality for e in eps], pa.string()),
        "t_s": _lists(
            [(e.imu_t_ns[i0:i1] - e.start_ns) * 1e-9 for e, (i0, i1) in items], pa.float64()
        ),
    }
    for k, axis in enumerate(IMU_AXES):
        cols[axis] = _lists([e.imu[k, i0:i1] for e, (i0, i1) in items], pa.float32())
    cols["valve_t_s"] = _lists([rel(e.valve_t_ns, e) for e in eps], pa.float64())
    cols["valve_chamber"] = _lists([e.valve_chamber for e in eps], pa.int8())
    kinds = np.array(VALVE_KINDS, dtype=object)
    kind_lists = [kinds[e.valve_kind] for e in eps]
    flat_kinds = np.concatenate(kind_lists) if kind_lists else np.zeros(0, object)
    cols["valve_kind"] = pa.ListArray.from_arrays(
        _offsets([len(k) for k in kind_lists]), pa.array(flat_kinds.tolist(), pa.string())
    )
    cols["valve_open"] = _lists([e.valve_open for e in eps], pa.bool_())
    cols["pressure_t_s"] = _lists([rel(e.pressure_t_ns, e) for e in eps], pa.float64())
    cols["pressure_kpa"] = _nested([e.pressure_kpa for e in eps])
    cols["force_t_s"] = _lists([rel(e.force_t_ns, e) for e in eps], pa.float64())
    cols["force_n"] = _lists([e.force_n for e in eps], pa.float32())
    return pa.RecordBatch.from_arrays([cols[n] for n, _ in SCHEMA_FIELDS], schema=BASE_SCHEMA)


class SplitWriter:
    """Writes one split file in row groups of exactly `ROWS_PER_GROUP` rows."""

    def __init__(self, path: Path, schema: pa.Schema) -> None:
        self.path = path
        self.schema = schema
        self.rows = 0
        self._pending: list[pa.RecordBatch] = []
        self._pending_rows = 0
        self._writer = pq.ParquetWriter(str(path), schema, **WRITER_OPTIONS)

    def add(self, batch: pa.RecordBatch) -> None:
        if not batch.num_rows:
            return
        self._pending.append(batch)
        self._pending_rows += batch.num_rows
        if self._pending_rows >= ROWS_PER_GROUP:
            self._flush(final=False)

    def _flush(self, final: bool) -> None:
        table = pa.Table.from_batches(self._pending, schema=BASE_SCHEMA)
        full = (table.num_rows // ROWS_PER_GROUP) * ROWS_PER_GROUP
        cut = table.num_rows if final else full
        for start in range(0, cut, ROWS_PER_GROUP):
            part = table.slice(start, min(ROWS_PER_GROUP, cut - start))
            self._writer.write_table(
                part.replace_schema_metadata(self.schema.metadata), row_group_size=ROWS_PER_GROUP
            )
        rest = table.slice(cut)
        self._pending = rest.to_batches() if rest.num_rows else []
        self._pending_rows = rest.num_rows
        self.rows += cut

    def close(self) -> None:
        if self._pending_rows:
            self._flush(final=True)
        self._writer.close()
