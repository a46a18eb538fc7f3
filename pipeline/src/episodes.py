"""The pipeline's view of a dataset split: labels as arrays, signals as ragged arrays.

`EpisodeSet` is what every pipeline stage takes. It is read from a Parquet split (the
contract in `docs/dataset-format.md`) by `read_split`, or built from rig streams by
`from_streams` (tests, and the online diagnosis, which never touches disk).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from punctures.errors import InvalidInput
from punctures.recorder.kinds import Valve
from punctures.recorder.streams import EpisodeStream

IMU_COLUMNS = ("accel_x", "accel_y", "accel_z", "gyro_x", "gyro_y", "gyro_z")
AXES = ("ax", "ay", "az", "gx", "gy", "gz")
REQUIRED_COLUMNS = (
    "episode_id",
    "chamber",
    "is_punctured",
    "diameter_mm",
    "contact",
    "protocol",
    "imu_rate_hz",
    "t_s",
    *IMU_COLUMNS,
    "valve_t_s",
    "valve_chamber",
    "valve_kind",
    "valve_open",
)


@dataclass(frozen=True)
class ValveTimes:
    """When the chamber under test's valves opened and closed (s from episode start)."""

    inlet_open: np.ndarray
    inlet_close: np.ndarray
    exhaust_open: np.ndarray
    exhaust_close: np.ndarray


@dataclass(frozen=True)
class EpisodeSet:
    """N episodes: per-episode labels (arrays of length N) and ragged signals."""

    episode_id: np.ndarray  # (N,) str
    chamber: np.ndarray  # (N,) int
    is_punctured: np.ndarray  # (N,) bool
    diameter_mm: np.ndarray  # (N,) float
    contact: np.ndarray  # (N,) bool
    protocol: np.ndarray  # (N,) str
    imu_rate_hz: float
    t_s: list[np.ndarray]  # N arrays (n_i,)
    imu: list[np.ndarray]  # N arrays (n_i, 6): ax ay az (m/s^2), gx gy gz (rad/s)
    valves: list[ValveTimes]
    pressure_t_s: list[np.ndarray] | None = None
    pressure_kpa: list[np.ndarray] | None = None  # N arrays (m_i, 7)
    name: str = ""  # dataset name@version:split, for reports
    extra: dict[str, np.ndarray] = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.episode_id)

    def subset(self, mask: np.ndarray) -> EpisodeSet:
        """The episodes where `mask` is true (or at the given indices)."""
        idx = np.flatnonzero(mask) if np.asarray(mask).dtype == bool else np.asarray(mask)

        def pick(xs: list | None) -> list | None:
            return None if xs is None else [xs[i] for i in idx]

        return EpisodeSet(
            episode_id=self.episode_id[idx],
            chamber=self.chamber[idx],
            is_punctured=self.is_punctured[idx],
            diameter_mm=self.diameter_mm[idx],
            contact=self.contact[idx],
            protocol=self.protocol[idx],
            imu_rate_hz=self.imu_rate_hz,
            t_s=pick(self.t_s),
            imu=pick(self.imu),
            valves=pick(self.valves),
            pressure_t_s=pick(self.pressure_t_s),
            pressure_kpa=pick(self.pressure_kpa),
            name=self.name,
            extra={k: v[idx] for k, v in self.extra.items()},
        )


def from_streams(streams: Sequence[EpisodeStream], name: str = "streams") -> EpisodeSet:
    """Episodes straight from a rig, labelled by their conditions."""
    if not streams:
        raise InvalidInput(name, "no episodes")
    rates = {round(1e9 / float(np.median(np.diff(s.imu.t_ns)))) for s in streams}
    if len(rates) != 1:
        raise InvalidInput(name, f"mixed IMU rates {sorted(rates)} Hz; use episodes of one rate")
    valves = []
    for s in streams:
        mine = s.valves.chamber == s.chamber
        t = (s.valves.t_ns[mine] - s.start_ns) * 1e-9
        inlet = s.valves.valve[mine] == Valve.INLET
        opened = s.valves.is_open[mine]
        valves.append(
            ValveTimes(
                t[inlet & opened], t[inlet & ~opened], t[~inlet & opened], t[~inlet & ~opened]
            )
        )
    has_pressure = all(s.pressure is not None for s in streams)
    return EpisodeSet(
        episode_id=np.array([f"{name}/{i}" for i in range(len(streams))], dtype=object),
        chamber=np.array([s.chamber for s in streams]),
        is_punctured=np.array([s.condition.diameter_mm(s.chamber) > 0 for s in streams]),
        diameter_mm=np.array([s.condition.diameter_mm(s.chamber) for s in streams]),
        contact=np.array([s.condition.contact for s in streams]),
        protocol=np.array([s.protocol.name for s in streams], dtype=object),
        imu_rate_hz=float(rates.pop()),
        t_s=[(s.imu.t_ns - s.start_ns) * 1e-9 for s in streams],
        imu=[np.hstack([s.imu.accel_si, s.imu.gyro_si]) for s in streams],
        valves=valves,
        pressure_t_s=[(s.pressure.t_ns - s.start_ns) * 1e-9 for s in streams]
        if has_pressure
        else None,
        pressure_kpa=[s.pressure.kpa for s in streams] if has_pressure else None,
        name=name,
    )


def _ragged(column, dtype=np.float64) -> list[np.ndarray]:
    """A pyarrow list column as a list of numpy arrays, without a Python loop per value."""
    import pyarrow as pa

    arr = column.combine_chunks() if isinstance(column, pa.ChunkedArray) else column
    offsets = arr.offsets.to_numpy()
    values = arr.flatten().to_numpy(zero_copy_only=False).astype(dtype, copy=False)
    return np.split(values, offsets[1:-1] - offsets[0]) if len(arr) else []


def read_split(path: str | Path, name: str | None = None) -> EpisodeSet:
    """Read a Parquet split written by `punctures datasets build`."""
    import pyarrow.parquet as pq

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
    imu_axes = [_ragged(table.column(c)) for c in IMU_COLUMNS]
    chamber = table.column("chamber").to_numpy().astype(int)
    v_t = _ragged(table.column("valve_t_s"))
    v_ch = _ragged(table.column("valve_chamber"), np.int64)
    v_kind = [np.asarray(x, dtype=object) for x in table.column("valve_kind").to_pylist()]
    v_open = _ragged(table.column("valve_open"), bool)
    valves = []
    for i in range(table.num_rows):
        mine = v_ch[i] == chamber[i]
        t, inlet, opened = v_t[i][mine], v_kind[i][mine] == Valve.INLET.label, v_open[i][mine]
        valves.append(
            ValveTimes(
                t[inlet & opened], t[inlet & ~opened], t[~inlet & opened], t[~inlet & ~opened]
            )
        )
    pressure_t = pressure = None
    if (
        "pressure_kpa" in table.column_names
        and table.column("pressure_kpa").null_count == 0
        and table.num_rows
    ):
        pressure_t = _ragged(table.column("pressure_t_s"))
        col = table.column("pressure_kpa").combine_chunks()
        inner = col.flatten()
        flat = inner.flatten().to_numpy(zero_copy_only=False).astype(np.float64)
        per_row = np.diff(col.offsets.to_numpy())
        width = len(flat) // max(len(inner), 1)
        pressure = np.split(flat.reshape(-1, width), np.cumsum(per_row)[:-1])
    return EpisodeSet(
        episode_id=np.array(table.column("episode_id").to_pylist(), dtype=object),
        chamber=chamber,
        is_punctured=table.column("is_punctured").to_numpy().astype(bool),
        diameter_mm=table.column("diameter_mm").to_numpy().astype(float),
        contact=table.column("contact").to_numpy().astype(bool),
        protocol=np.array(table.column("protocol").to_pylist(), dtype=object),
        imu_rate_hz=float(rates[0]),
        t_s=_ragged(table.column("t_s")),
        imu=[np.column_stack(axes) for axes in zip(*imu_axes, strict=True)],
        valves=valves,
        pressure_t_s=pressure_t,
        pressure_kpa=pressure,
        name=name or p.stem,
        extra={
            c: np.array(table.column(c).to_pylist(), dtype=object)
            for c in ("rig_kind", "rig_id")
            if c in table.column_names
        },
    )
