"""The timed data a rig returns for one episode, as plain arrays.

Sensors are kept as the raw integer counts the hardware produces plus the scale to SI
units, so a recording is lossless and the conversion is documented in one place: the
`*_si` properties here. Times are integers in nanoseconds of the rig's clock (the
firmware's or the simulator's), the same unit MCAP uses for log times.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from punctures.recorder import units
from punctures.recorder.conditions import Condition
from punctures.recorder.protocols import Protocol


@dataclass(frozen=True)
class ValveEvents:
    """Valve switchings as the rig executed them (not as the host asked for them)."""

    t_ns: np.ndarray  # int64 (n,)
    chamber: np.ndarray  # uint8 (n,), 1..N_CHAMBERS
    valve: np.ndarray  # uint8 (n,), a `kinds.Valve` code (INLET 0, EXHAUST 1)
    is_open: np.ndarray  # bool (n,), True when the valve opened

    def __len__(self) -> int:
        return len(self.t_ns)


@dataclass(frozen=True)
class ImuSamples:
    """MPU-6050 samples: 16-bit counts at the configured full scale, sensor frame."""

    t_ns: np.ndarray  # int64 (n,)
    seq: np.ndarray  # uint32 (n,), consecutive unless a sample was dropped
    accel_counts: np.ndarray  # int16 (n, 3), x y z
    gyro_counts: np.ndarray  # int16 (n, 3), x y z
    accel_scale: float  # m/s^2 per count
    gyro_scale: float  # rad/s per count

    def __len__(self) -> int:
        return len(self.t_ns)

    @property
    def accel_si(self) -> np.ndarray:
        """Specific force in m/s^2 (what an accelerometer measures: a - g)."""
        return units.scaled(self.accel_counts, self.accel_scale)

    @property
    def gyro_si(self) -> np.ndarray:
        """Angular rate in rad/s."""
        return units.scaled(self.gyro_counts, self.gyro_scale)


@dataclass(frozen=True)
class PressureSamples:
    """Gauge pressure of every chamber, as ADC counts: kPa = (counts - offset) * scale."""

    t_ns: np.ndarray  # int64 (n,)
    seq: np.ndarray  # uint32 (n,)
    counts: np.ndarray  # uint16 (n, chambers)
    scale_kpa: float  # kPa per count
    offset_counts: float  # counts at 0 kPa gauge

    def __len__(self) -> int:
        return len(self.t_ns)

    @property
    def kpa(self) -> np.ndarray:
        return units.offset_scaled(self.counts, self.offset_counts, self.scale_kpa)


@dataclass(frozen=True)
class ForceSamples:
    """Tip force from a load cell (HX711 counts): newtons = (counts - offset) * scale."""

    t_ns: np.ndarray  # int64 (n,)
    seq: np.ndarray  # uint32 (n,)
    counts: np.ndarray  # int32 (n,)
    scale_n: float  # N per count
    offset_counts: float

    def __len__(self) -> int:
        return len(self.t_ns)

    @property
    def newton(self) -> np.ndarray:
        return units.offset_scaled(self.counts, self.offset_counts, self.scale_n)


@dataclass(frozen=True)
class EpisodeStream:
    """Everything a rig recorded while running one protocol on one chamber."""

    protocol: Protocol
    chamber: int
    condition: Condition
    start_ns: int  # rig clock at the start of the episode (start of the baseline)
    end_ns: int  # rig clock at its end
    valves: ValveEvents
    imu: ImuSamples
    pressure: PressureSamples | None = None
    force: ForceSamples | None = None
    # What the rig noticed about the link while recording (a serial rig: bad frames,
    # dropped samples by sequence number); empty when nothing was wrong.
    quality: dict[str, Any] = field(default_factory=dict)
