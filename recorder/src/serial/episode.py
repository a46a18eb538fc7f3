"""One episode's share of what the serial link received: its window, quality and stream.

The rig cuts the link's buffers at the window the firmware executed. An episode is
flagged (`EpisodeQuality`, written into its END boundary) when anything went wrong on
the link during its window: a damaged frame, a frame missing from the device's frame
sequence, a sample missing from a sensor's sequence, a lost episode mark, samples that
did not arrive. Link incidents are placed on the device clock by the frames around
them, so trouble between episodes flags no episode. Damaged frames are discarded whole,
so no sample or valve event can be attributed to the wrong time or episode; what is
missing stays missing.

Samples keep the device's own sequence numbers. The device streams between episodes too
and only each window is recorded, so the numbers jump from one episode to the next; a
jump inside a window (or at its edges, placed by time) is a drop.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from typing import Any, TypeVar

import numpy as np

from punctures.recorder import units
from punctures.recorder.conditions import Condition
from punctures.recorder.kinds import N_CHAMBERS
from punctures.recorder.protocols import Protocol
from punctures.recorder.serial.inbox import (
    ForceRecord,
    ImuRecord,
    PressureRecord,
    Received,
    ValveRecord,
)
from punctures.recorder.serial.settings import (
    PRESSURE_COUNTS_PER_KPA,
    PRESSURE_OFFSET_COUNTS,
    SerialSettings,
)
from punctures.recorder.streams import (
    EpisodeStream,
    ForceSamples,
    ImuSamples,
    PressureSamples,
    ValveEvents,
)

INCIDENT_PAD_US = 20_000  # a link incident this close to a window touches it

Sample = TypeVar("Sample", bound=tuple[Any, ...])  # (seq, device us, ...)


@dataclass
class EpisodeQuality:
    """What went wrong while one episode was in flight (all zero: a clean episode)."""

    bad_frames: int = 0  # frames that failed COBS or CRC
    lost_frames: int = 0  # gaps in the device's frame sequence
    imu_dropped: int = 0  # gaps in the IMU sample sequence
    pressure_dropped: int = 0
    force_dropped: int = 0
    late: bool = False  # samples up to the window's end did not all arrive
    marks_missing: bool = False  # the firmware's END mark of the window was lost

    @property
    def flagged(self) -> bool:
        return bool(
            self.bad_frames
            or self.lost_frames
            or self.imu_dropped
            or self.pressure_dropped
            or self.force_dropped
            or self.late
            or self.marks_missing
        )

    def to_dict(self) -> dict[str, Any]:
        return {**self.__dict__, "flagged": self.flagged}


@dataclass(frozen=True)
class Window:
    """The samples and valve events of one episode's window [start_us, end_us) on the
    device clock; pressure and force are None when not recorded."""

    start_us: int
    end_us: int
    imu: list[ImuRecord]
    pressure: list[PressureRecord] | None
    force: list[ForceRecord] | None
    valves: list[ValveRecord]


def cut(
    received: Received,
    start_us: int,
    end_us: int,
    *,
    pressure: bool,
    force: bool,
    late: bool,
    marks_missing: bool,
) -> tuple[Window, EpisodeQuality]:
    """The window of `received` and its quality (`late`, `marks_missing`: what waiting
    for the window found; `pressure`, `force`: whether those streams are recorded)."""
    quality = EpisodeQuality(late=late, marks_missing=marks_missing)
    imu, quality.imu_dropped = in_window(received.imu, start_us, end_us)
    p, quality.pressure_dropped = in_window(received.pressure, start_us, end_us)
    f, quality.force_dropped = in_window(received.force, start_us, end_us)
    valves = [v for v in received.valves if start_us <= v[0] <= end_us]
    for t_from, t_to, bad, lost in received.incidents:
        if t_to >= start_us - INCIDENT_PAD_US and t_from <= end_us + INCIDENT_PAD_US:
            quality.bad_frames += bad
            quality.lost_frames += lost
    if not pressure:
        quality.pressure_dropped = 0
    if not force:
        quality.force_dropped = 0
    window = Window(start_us, end_us, imu, p if pressure else None, f if force else None, valves)
    return window, quality


def in_window(items: list[Sample], start_us: int, end_us: int) -> tuple[list[Sample], int]:
    """The samples `(seq, t_us, ...)` of `items` in [start, end) and how many are missing
    there by sequence number: inside the window, and at its edges those of the missing
    ones whose time (between the neighbours, on the sensor's regular grid) falls inside."""
    inside = [x for x in items if start_us <= x[1] < end_us]
    before = next((x for x in reversed(items) if x[1] < start_us), None)
    after = next((x for x in items if x[1] >= end_us), None)
    missing = 0
    for a, b in itertools.pairwise(inside):
        missing += max(0, b[0] - a[0] - 1)
    if not inside:
        if before is not None and after is not None:
            missing += _missing_between(before, after, start_us, end_us)
        return inside, missing
    if before is not None:
        missing += _missing_between(before, inside[0], start_us, end_us)
    if after is not None:
        missing += _missing_between(inside[-1], after, start_us, end_us)
    return inside, missing


def _missing_between(a: tuple[Any, ...], b: tuple[Any, ...], start_us: int, end_us: int) -> int:
    """Samples missing between neighbours a and b whose interpolated time is in the window."""
    k = b[0] - a[0] - 1
    if k <= 0:
        return 0
    j = np.arange(1, k + 1)
    t = a[1] + (b[1] - a[1]) * j / (k + 1)
    return int(np.sum((t >= start_us) & (t < end_us)))


def to_stream(
    window: Window,
    quality: EpisodeQuality,
    protocol: Protocol,
    chamber: int,
    condition: Condition,
    settings: SerialSettings,
) -> EpisodeStream:
    """The window as the recorder takes it: raw counts with their scales, device time
    in nanoseconds."""
    return EpisodeStream(
        protocol=protocol,
        chamber=chamber,
        condition=condition,
        start_ns=window.start_us * 1000,
        end_ns=window.end_us * 1000,
        valves=_valve_events(window.valves),
        imu=_imu_samples(window.imu, settings),
        pressure=None if window.pressure is None else _pressure_samples(window.pressure),
        force=None if window.force is None else _force_samples(window.force, settings),
        quality=quality.to_dict(),
    )


def _imu_samples(imu: list[ImuRecord], settings: SerialSettings) -> ImuSamples:
    cfg = settings.imu
    values = np.array([x[2] for x in imu], dtype=np.int16).reshape(-1, 6)
    return ImuSamples(
        t_ns=np.array([x[1] for x in imu], dtype=np.int64) * 1000,
        seq=np.array([x[0] for x in imu], dtype=np.uint32),
        accel_counts=values[:, :3].copy(),
        gyro_counts=values[:, 3:].copy(),
        accel_scale=units.accel_scale(cfg.accel_lsb_per_g),
        gyro_scale=units.gyro_scale(cfg.gyro_lsb_per_dps),
    )


def _pressure_samples(pressure: list[PressureRecord]) -> PressureSamples:
    return PressureSamples(
        t_ns=np.array([x[1] for x in pressure], dtype=np.int64) * 1000,
        seq=np.array([x[0] for x in pressure], dtype=np.uint32),
        counts=np.array([x[2] for x in pressure], dtype=np.uint16).reshape(-1, N_CHAMBERS),
        scale_kpa=1.0 / PRESSURE_COUNTS_PER_KPA,
        offset_counts=PRESSURE_OFFSET_COUNTS,
    )


def _force_samples(force: list[ForceRecord], settings: SerialSettings) -> ForceSamples:
    return ForceSamples(
        t_ns=np.array([x[1] for x in force], dtype=np.int64) * 1000,
        seq=np.array([x[0] for x in force], dtype=np.uint32),
        counts=np.array([x[2] for x in force], dtype=np.int32),
        scale_n=settings.force_n_per_count,
        offset_counts=settings.force_offset_counts,
    )


def _valve_events(valves: list[ValveRecord]) -> ValveEvents:
    return ValveEvents(
        t_ns=np.array([v[0] for v in valves], dtype=np.int64) * 1000,
        chamber=np.array([v[1] for v in valves], dtype=np.uint8),
        valve=np.array([v[2] for v in valves], dtype=np.uint8),
        is_open=np.array([bool(v[3]) for v in valves], dtype=bool),
    )
