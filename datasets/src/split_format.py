"""The Parquet split format, whole: its schema, writing episodes as rows, reading them back.

The columns are the contract of docs/dataset-format.md; every writer and reader of a
split goes through this module: the datasets build writes with `episodes_batch` and
`SplitWriter`, the pipeline (`EpisodeSet`) and the viewer read with `read_split`.

Determinism (same inputs, same bytes) comes from: rows in a fixed order (reading order,
see `reader.read_folders`), row groups of exactly `ROWS_PER_GROUP` rows whatever the
batches were, fixed writer options (`WRITER_OPTIONS`, pinned pyarrow), and nothing time-
or host-dependent in the file: the creation time and the code version live in
catalog.yaml only.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from punctures.datasets.reader import VALVE_KINDS, Episode
from punctures.errors import InvalidInput
from punctures.recorder.units import IMU_AXES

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
    *((axis, _l(pa.float32())) for axis in IMU_AXES),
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
# Schema metadata keys (JSON strings, docs/dataset-format.md "Schema metadata").
META_UNITS = "punctures.units"
META_FORMAT_VERSION = "punctures.format_version"
META_DATASET = "punctures.dataset"
META_RECIPE = "punctures.recipe"
META_SPLIT = "punctures.split"
# What a reader cannot do without; the other columns were added over time (docs) and are
# None in `SplitColumns` when a file lacks them.
REQUIRED_COLUMNS = (
    "episode_id",
    "chamber",
    "is_punctured",
    "diameter_mm",
    "contact",
    "protocol",
    "imu_rate_hz",
    "t_s",
    *IMU_AXES,
    "valve_t_s",
    "valve_chamber",
    "valve_kind",
    "valve_open",
)


def split_schema(dataset: str, recipe: dict[str, Any], split: str) -> pa.Schema:
    """The schema of one split file, with the metadata the contract lists."""
    return BASE_SCHEMA.with_metadata(
        {
            META_UNITS: json.dumps(UNITS, sort_keys=True),
            META_FORMAT_VERSION: FORMAT_VERSION,
            META_DATASET: dataset,
            META_RECIPE: json.dumps(recipe, sort_keys=True),
            META_SPLIT: split,
        }
    )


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
    values: np.ndarray = (
        np.concatenate(flat).astype(np_type, copy=False) if flat else np.zeros(0, np_type)
    )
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


# ---------------------------------------------------------------------------- reading


@dataclass(frozen=True)
class ListColumn:
    """A list column read back: every row's values end to end, and where each row starts.

    Row i is `values[offsets[i]:offsets[i + 1]]` (for `pressure_kpa`, `values` is (m, 7):
    one row per sample). `valid` is False for a null row (a signal that was not recorded)
    and None when no row is null; a null row reads as an empty one."""

    values: np.ndarray
    offsets: np.ndarray  # (N + 1,) int64, from 0
    valid: np.ndarray | None = None  # (N,) bool

    def __len__(self) -> int:
        return len(self.offsets) - 1

    @property
    def null_count(self) -> int:
        return 0 if self.valid is None else int(np.sum(~self.valid))

    def is_null(self, i: int) -> bool:
        return self.valid is not None and not bool(self.valid[i])

    def row(self, i: int) -> np.ndarray:
        return self.values[self.offsets[i] : self.offsets[i + 1]]

    def rows(self, dtype: Any = None) -> list[np.ndarray]:
        """Every row, as views into one array of `dtype` (the stored type when None)."""
        if not len(self):
            return []
        values = self.values if dtype is None else self.values.astype(dtype, copy=False)
        return np.split(values, self.offsets[1:-1])


@dataclass(frozen=True)
class SplitColumns:
    """One split file read back, column by column, in the types the schema gives.

    Scalar columns are (N,) arrays (strings as object arrays), list columns are
    `ListColumn`s; a field has the name of its column. The columns of `REQUIRED_COLUMNS`
    are always there; the others are None when the file lacks them."""

    path: Path
    name: (
        str  # how the split is shown: `NAME@VERSION:split` through the catalog, else the file stem
    )
    metadata: dict[str, str]  # the schema metadata (META_* keys)
    episode_id: np.ndarray
    chamber: np.ndarray
    is_punctured: np.ndarray
    diameter_mm: np.ndarray
    contact: np.ndarray
    protocol: np.ndarray
    imu_rate_hz: np.ndarray
    t_s: ListColumn
    accel_x: ListColumn
    accel_y: ListColumn
    accel_z: ListColumn
    gyro_x: ListColumn
    gyro_y: ListColumn
    gyro_z: ListColumn
    valve_t_s: ListColumn
    valve_chamber: ListColumn
    valve_kind: ListColumn
    valve_open: ListColumn
    campaign: np.ndarray | None = None
    label: np.ndarray | None = None
    failed_chambers: ListColumn | None = None
    failed_diameters_mm: ListColumn | None = None
    rig_id: np.ndarray | None = None
    rig_kind: np.ndarray | None = None
    repetition: np.ndarray | None = None
    source: np.ndarray | None = None
    start_ns: np.ndarray | None = None
    n_samples: np.ndarray | None = None
    window_start_s: np.ndarray | None = None
    dropped_samples: np.ndarray | None = None
    duplicated_samples: np.ndarray | None = None
    max_gap_ms: np.ndarray | None = None
    flagged: np.ndarray | None = None
    rig_quality: np.ndarray | None = None
    pressure_t_s: ListColumn | None = None
    pressure_kpa: ListColumn | None = None
    force_t_s: ListColumn | None = None
    force_n: ListColumn | None = None

    def __len__(self) -> int:
        return len(self.episode_id)

    def imu(self, axis: str) -> ListColumn:
        """One of the six IMU columns (`IMU_AXES`)."""
        if axis not in IMU_AXES:
            raise KeyError(axis)
        column: ListColumn = getattr(self, axis)
        return column

    @property
    def imu_rate(self) -> float:
        """The split's IMU rate: `read_split` refuses a file with more than one."""
        return float(self.imu_rate_hz[0])


def _list_column(column: Any) -> ListColumn:
    arr = column.combine_chunks() if isinstance(column, pa.ChunkedArray) else column
    lengths = arr.value_lengths().fill_null(0).to_numpy(zero_copy_only=False)
    offsets = np.concatenate(([0], np.cumsum(lengths, dtype=np.int64)))
    flat = arr.flatten()
    valid = None
    if arr.null_count:
        valid = ~arr.is_null().to_numpy(zero_copy_only=False)
    if pa.types.is_list(flat.type):  # list<list<float32>>: one (k,) inner list per sample
        inner = flat.flatten().to_numpy(zero_copy_only=False)
        width = len(inner) // len(flat) if len(flat) else 0
        return ListColumn(inner.reshape(len(flat), width), offsets, valid)
    if pa.types.is_string(flat.type):
        return ListColumn(np.array(flat.to_pylist(), dtype=object), offsets, valid)
    return ListColumn(flat.to_numpy(zero_copy_only=False), offsets, valid)


def _scalar_column(column: Any) -> np.ndarray:
    if pa.types.is_string(column.type):
        return np.array(column.to_pylist(), dtype=object)
    return np.asarray(column.to_numpy())


def read_split(path: str | Path, name: str | None = None) -> SplitColumns:
    """Read a Parquet split written by `punctures datasets build` (no checksum: to open a
    catalogued split with its sha256 checked, use `catalog.open_split`)."""
    p = Path(path)
    if not p.exists():
        raise InvalidInput(str(p), "split file not found")
    try:
        table = pq.read_table(p)
    except Exception as err:  # pyarrow raises several types for a broken file
        raise InvalidInput(
            str(p), f"not a readable Parquet file ({err.__class__.__name__})"
        ) from None
    missing = [c for c in REQUIRED_COLUMNS if c not in table.column_names]
    if missing:
        raise InvalidInput(
            str(p),
            f"split lacks the columns {', '.join(missing)}; rebuild it with `punctures datasets build`",
        )
    rates = np.unique(table.column("imu_rate_hz").to_numpy())
    if len(rates) != 1:
        raise InvalidInput(str(p), f"mixed IMU rates {rates.tolist()} Hz in one split")
    columns: dict[str, Any] = {}
    for column, _ in SCHEMA_FIELDS:  # a file's columns beyond the schema are not read
        if column not in table.column_names:
            continue
        data = table.column(column)
        is_list = pa.types.is_list(data.type)
        columns[column] = _list_column(data) if is_list else _scalar_column(data)
    meta = {k.decode(): v.decode() for k, v in (table.schema.metadata or {}).items()}
    return SplitColumns(path=p, name=name or p.stem, metadata=meta, **columns)
