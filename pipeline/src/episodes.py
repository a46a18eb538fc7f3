"""The pipeline's view of a dataset split: labels as arrays, signals as ragged arrays.

`EpisodeSet` is what every pipeline stage takes. It is made from a Parquet split as the
datasets' one reader returns it (`from_split`, on `split_format.read_split` or
`catalog.open_split`), or from rig streams by `from_streams` (tests, and the online
diagnosis, which never touches disk).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TypeVar

import numpy as np

from punctures.datasets.split_format import SplitColumns
from punctures.errors import InvalidInput
from punctures.recorder.kinds import Valve
from punctures.recorder.streams import EpisodeStream
from punctures.recorder.units import IMU_AXES

T = TypeVar("T")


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

        def pick(xs: list[T]) -> list[T]:
            return [xs[i] for i in idx]

        def maybe(xs: list[np.ndarray] | None) -> list[np.ndarray] | None:
            return None if xs is None else pick(xs)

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
            pressure_t_s=maybe(self.pressure_t_s),
            pressure_kpa=maybe(self.pressure_kpa),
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
    pressure = [s.pressure for s in streams if s.pressure is not None]
    has_pressure = len(pressure) == len(streams)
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
        pressure_t_s=[(p.t_ns - s.start_ns) * 1e-9 for p, s in zip(pressure, streams, strict=True)]
        if has_pressure
        else None,
        pressure_kpa=[p.kpa for p in pressure] if has_pressure else None,
        name=name,
    )


def from_split(split: SplitColumns) -> EpisodeSet:
    """The episodes of a split read by `split_format.read_split`, signals in float64.

    Only the chamber under test's valve events are kept (`ValveTimes`); pressure only
    when every episode of the split has it."""
    chamber = split.chamber.astype(int)
    v_t = split.valve_t_s.rows(np.float64)
    v_ch = split.valve_chamber.rows(np.int64)
    v_kind = split.valve_kind.rows()
    v_open = split.valve_open.rows(bool)
    valves = []
    for i in range(len(split)):
        mine = v_ch[i] == chamber[i]
        t, inlet, opened = v_t[i][mine], v_kind[i][mine] == Valve.INLET.label, v_open[i][mine]
        valves.append(
            ValveTimes(
                t[inlet & opened], t[inlet & ~opened], t[~inlet & opened], t[~inlet & ~opened]
            )
        )
    pressure_t = pressure = None
    if split.pressure_kpa is not None and split.pressure_kpa.null_count == 0 and len(split):
        assert split.pressure_t_s is not None, f"{split.path}: pressure_kpa without pressure_t_s"
        pressure_t = split.pressure_t_s.rows(np.float64)
        pressure = split.pressure_kpa.rows(np.float64)
    imu_axes = [split.imu(axis).rows(np.float64) for axis in IMU_AXES]
    extra = {"rig_kind": split.rig_kind, "rig_id": split.rig_id}
    return EpisodeSet(
        episode_id=split.episode_id,
        chamber=chamber,
        is_punctured=split.is_punctured.astype(bool),
        diameter_mm=split.diameter_mm.astype(float),
        contact=split.contact.astype(bool),
        protocol=split.protocol,
        imu_rate_hz=split.imu_rate,
        t_s=split.t_s.rows(np.float64),
        imu=[np.column_stack(axes) for axes in zip(*imu_axes, strict=True)],
        valves=valves,
        pressure_t_s=pressure_t,
        pressure_kpa=pressure,
        name=split.name,
        extra={k: v for k, v in extra.items() if v is not None},
    )
