"""The MPU-6050 as the simulator sees it: imperfections, noise, low-pass, 16-bit counts.

Signal chain, per axis, at the part's 1 kHz internal rate:

    ideal tip specific force / rate (sensor frame)
      -> mounting misalignment (a small rotation, fixed per rig)
      -> sensitivity error and cross-axis coupling (a near-identity matrix, per rig)
      -> offset (per rig) + slow drift (a sinusoid of the campaign clock)
      -> white noise at the datasheet's spectral density
      -> digital low-pass (2nd-order Butterworth at the configured bandwidth)
      -> decimation to the output rate -> rounding to 16-bit counts at the full scale
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from punctures.recorder import units
from punctures.recorder.rig import IMU_INTERNAL_RATE_HZ, ImuConfig
from punctures.recorder.sim.params import ImuNoiseParams
from punctures.recorder.units import G0

INT16_MIN, INT16_MAX = -32768, 32767


@dataclass(frozen=True)
class MpuImperfections:
    """One physical part mounted on one actuator: fixed for the life of a rig."""

    accel_matrix: np.ndarray  # (3, 3) true -> measured
    gyro_matrix: np.ndarray  # (3, 3)
    accel_bias: np.ndarray  # (3,) m/s^2
    gyro_bias: np.ndarray  # (3,) rad/s
    accel_drift: np.ndarray  # (3,) m/s^2 amplitude of the slow drift
    gyro_drift: np.ndarray  # (3,) rad/s amplitude
    drift_phase: float  # rad


def _small_rotation(angles_rad: np.ndarray) -> np.ndarray:
    """Rotation matrix for small angles about x, y, z (Rodrigues, exact)."""
    theta = float(np.linalg.norm(angles_rad))
    if theta == 0.0:
        return np.eye(3)
    k = angles_rad / theta
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + math.sin(theta) * kx + (1 - math.cos(theta)) * kx @ kx


def sample_imperfections(noise: ImuNoiseParams, rng: np.random.Generator) -> MpuImperfections:
    mount = _small_rotation(np.deg2rad(noise.misalignment_deg_std) * rng.standard_normal(3))

    def sensitivity() -> np.ndarray:
        m = noise.cross_axis_std * rng.standard_normal((3, 3))
        m[np.diag_indices(3)] = noise.scale_error_std * rng.standard_normal(3)
        return np.eye(3) + m

    return MpuImperfections(
        accel_matrix=sensitivity() @ mount,
        gyro_matrix=sensitivity() @ mount,
        accel_bias=noise.accel_bias_mg_std * 1e-3 * G0 * rng.standard_normal(3),
        gyro_bias=np.deg2rad(noise.gyro_bias_dps_std) * rng.standard_normal(3),
        accel_drift=noise.accel_drift_mg * 1e-3 * G0 * rng.uniform(-1, 1, 3),
        gyro_drift=np.deg2rad(noise.gyro_drift_dps) * rng.uniform(-1, 1, 3),
        drift_phase=float(rng.uniform(0, 2 * math.pi)),
    )


def dlpf_coefficients(bandwidth_hz: float) -> tuple[np.ndarray, np.ndarray]:
    """2nd-order Butterworth at the DLPF bandwidth, run at the 1 kHz internal rate.

    The datasheet gives bandwidth and delay only (94 Hz: 3.0 ms); a Butterworth at that
    bandwidth has a group delay of ~2.4 ms at low frequency, close to it.
    """
    from scipy import signal  # here, not at the top: scipy.signal costs ~0.7 s to import

    b, a = signal.butter(2, bandwidth_hz, fs=IMU_INTERNAL_RATE_HZ)
    return b, a


def imu_counts(
    force: np.ndarray,
    rate: np.ndarray,
    parts: MpuImperfections,
    config: ImuConfig,
    noise: ImuNoiseParams,
    campaign_time_s: np.ndarray,
    unit_noise: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Turn ideal (B, T, 3) specific force and rate at 1 kHz into int16 output counts.

    `campaign_time_s` (B,) is each episode's start on the rig clock (for the drift);
    `unit_noise` (B, T, 6) is standard-normal noise drawn from each episode's own
    generator, so an episode's samples never depend on what else is in the batch.
    """
    fs = IMU_INTERNAL_RATE_HZ
    drift = np.sin(2 * math.pi * campaign_time_s / noise.drift_period_s + parts.drift_phase)[
        :, None, None
    ]
    accel = force @ parts.accel_matrix.T + parts.accel_bias + drift * parts.accel_drift
    gyro = rate @ parts.gyro_matrix.T + parts.gyro_bias + drift * parts.gyro_drift
    # White noise of one-sided density n has variance n^2 * fs / 2 per sample.
    accel = (
        accel + noise.accel_noise_ug_per_rthz * 1e-6 * G0 * math.sqrt(fs / 2) * unit_noise[..., :3]
    )
    gyro = (
        gyro + np.deg2rad(noise.gyro_noise_dps_per_rthz) * math.sqrt(fs / 2) * unit_noise[..., 3:]
    )

    from scipy import signal  # lazily, as in `dlpf_coefficients`

    b, a = dlpf_coefficients(config.dlpf_hz)
    zi = signal.lfilter_zi(b, a)[None, :, None]
    accel, _ = signal.lfilter(b, a, accel, axis=1, zi=zi * accel[:, :1, :])
    gyro, _ = signal.lfilter(b, a, gyro, axis=1, zi=zi * gyro[:, :1, :])
    accel, gyro = accel[:, :: config.decimation], gyro[:, :: config.decimation]

    accel_lsb = config.accel_lsb_per_g / G0  # counts per m/s^2
    gyro_lsb = config.gyro_lsb_per_dps * 180.0 / math.pi  # counts per rad/s
    return _to_int16(accel * accel_lsb), _to_int16(gyro * gyro_lsb)


def _to_int16(x: np.ndarray) -> np.ndarray:
    return np.clip(np.rint(x), INT16_MIN, INT16_MAX).astype(np.int16)


def accel_scale(config: ImuConfig) -> float:
    """m/s^2 per count."""
    return units.accel_scale(config.accel_lsb_per_g)


def gyro_scale(config: ImuConfig) -> float:
    """rad/s per count."""
    return units.gyro_scale(config.gyro_lsb_per_dps)
