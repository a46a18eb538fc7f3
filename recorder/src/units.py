"""Raw counts to SI units, the one conversion every reader of a recording uses.

A recording keeps what the sensors gave (MPU-6050, ADC and load-cell counts) with the
scale to SI beside each message (docs/recording-format.md), so the conversion is
lossless and written once, here: the datasets reader (which fills the Parquet splits)
and the viewer (which shows MCAP files) both call it, and show the same numbers.

    IMU:       SI = counts * scale            (m/s^2 per count, rad/s per count)
    pressure:  kPa gauge = (counts - offset_counts) * scale_kpa
    tip force: N = (counts - offset_counts) * scale_n

`scaled` and `offset_scaled` are the two formulas; the in-memory streams
(`streams.ImuSamples.accel_si`, ...) use them with their scalar scales. The other
functions take decoded messages (numpy structured arrays with the fields of
`messages.IMU`, `messages.pressure_layout(n)` and `messages.FORCE`), every product in
float64.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

G0 = 9.80665
"""m/s^2 per g (standard gravity): the unit of the MPU-6050's accelerometer ranges."""


def accel_scale(lsb_per_g: float) -> float:
    """m/s^2 per accelerometer count at a full scale of `lsb_per_g` counts per g."""
    return G0 / lsb_per_g


def gyro_scale(lsb_per_dps: float) -> float:
    """rad/s per gyroscope count at a full scale of `lsb_per_dps` counts per deg/s."""
    return math.pi / 180.0 / lsb_per_dps


IMU_AXES = ("accel_x", "accel_y", "accel_z", "gyro_x", "gyro_y", "gyro_z")
"""The IMU's six axes in the recorded order (accelerometer x y z, then gyroscope x y z):
the count fields of an `ImuSample` message and the signal columns of a dataset split."""
IMU_AXIS_NAMES = ("ax", "ay", "az", "gx", "gy", "gz")
"""The same axes, short, as feature names spell them (`ax_mean`, ..., `gz_peak`)."""


def scaled(counts: np.ndarray, scale: Any) -> np.ndarray:
    """SI = counts * scale, in float64 (IMU axes)."""
    return counts.astype(np.float64) * scale


def offset_scaled(counts: np.ndarray, offset: Any, scale: Any) -> np.ndarray:
    """SI = (counts - offset) * scale, in float64 (pressure, tip force)."""
    return (counts.astype(np.float64) - offset) * scale


def _scale_field(axis: str) -> str:
    return "accel_scale" if axis.startswith("accel") else "gyro_scale"


def imu_si(samples: np.ndarray, dtype: Any = np.float64) -> np.ndarray:
    """(6, n) SI values of n decoded IMU messages, one row per axis of `IMU_AXES`.

    Each product is computed in float64 and then stored as `dtype` (the splits keep
    float32), so a float32 result is the float64 value rounded once."""
    out = np.empty((len(IMU_AXES), len(samples)), dtype)
    for k, axis in enumerate(IMU_AXES):
        out[k] = scaled(samples[axis], samples[_scale_field(axis)])
    return out


def pressure_kpa(samples: np.ndarray) -> np.ndarray:
    """(n, chambers) gauge pressure in kPa of n decoded pressure messages."""
    return offset_scaled(
        samples["counts"], samples["offset_counts"][:, None], samples["scale_kpa"][:, None]
    )


def force_n(samples: np.ndarray) -> np.ndarray:
    """(n,) tip force in newtons of n decoded force messages."""
    return offset_scaled(samples["counts"], samples["offset_counts"], samples["scale_n"])
