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

import numba
import numpy as np

from punctures.recorder import units
from punctures.recorder.rig import IMU_INTERNAL_RATE_HZ, ImuConfig
from punctures.recorder.sim.params import ImuNoiseParams
from punctures.recorder.units import G0

INT16_MIN, INT16_MAX = -32768, 32767


@dataclass(frozen=True)
class MpuImperfections:
    """One physical part mounted on one actuator: fixed for the life of a rig.

    Kept as the datasheet describes the part (sensitivity and cross-axis per sensor, one
    mounting rotation for both) so that a rig profile can state it (`RigUnitSpec`); the
    integrator uses the combined true -> measured matrices.
    """

    mounting_rad: np.ndarray  # (3,) small rotation about x, y, z of the board on the tip
    accel_sensitivity: np.ndarray  # (3, 3) identity + scale error (diagonal) + cross-axis
    gyro_sensitivity: np.ndarray  # (3, 3)
    accel_bias: np.ndarray  # (3,) m/s^2
    gyro_bias: np.ndarray  # (3,) rad/s
    accel_drift: np.ndarray  # (3,) m/s^2 amplitude of the slow drift
    gyro_drift: np.ndarray  # (3,) rad/s amplitude
    drift_phase: float  # rad

    @property
    def accel_matrix(self) -> np.ndarray:
        """(3, 3) true -> measured specific force: sensitivity after mounting."""
        return self.accel_sensitivity @ rotation_matrix(self.mounting_rad)

    @property
    def gyro_matrix(self) -> np.ndarray:
        return self.gyro_sensitivity @ rotation_matrix(self.mounting_rad)


def rotation_matrix(angles_rad: np.ndarray) -> np.ndarray:
    """The rotation by the rotation vector `angles_rad` (x, y, z; Rodrigues, exact for
    any angle: the mounting's small ones and a condition's shifted mount alike)."""
    theta = float(np.linalg.norm(angles_rad))
    if theta == 0.0:
        return np.eye(3)
    k = angles_rad / theta
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + math.sin(theta) * kx + (1 - math.cos(theta)) * kx @ kx


def sample_imperfections(noise: ImuNoiseParams, rng: np.random.Generator) -> MpuImperfections:
    mounting = np.deg2rad(noise.misalignment_deg_std) * rng.standard_normal(3)

    def sensitivity() -> np.ndarray:
        m = noise.cross_axis_std * rng.standard_normal((3, 3))
        m[np.diag_indices(3)] = noise.scale_error_std * rng.standard_normal(3)
        return np.eye(3) + m

    return MpuImperfections(
        mounting_rad=mounting,
        accel_sensitivity=sensitivity(),
        gyro_sensitivity=sensitivity(),
        accel_bias=noise.accel_bias_mg_std * 1e-3 * G0 * rng.standard_normal(3),
        gyro_bias=np.deg2rad(noise.gyro_bias_dps_std) * rng.standard_normal(3),
        accel_drift=noise.accel_drift_mg * 1e-3 * G0 * rng.uniform(-1, 1, 3),
        gyro_drift=np.deg2rad(noise.gyro_drift_dps) * rng.uniform(-1, 1, 3),
        drift_phase=float(rng.uniform(0, 2 * math.pi)),
    )


def dlpf_coefficients(bandwidth_hz: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """2nd-order Butterworth at the DLPF bandwidth, run at the 1 kHz internal rate: its
    numerator, denominator and the filter state at rest under a unit input.

    The datasheet gives bandwidth and delay only (94 Hz: 3.0 ms); a Butterworth at that
    bandwidth has a group delay of ~2.4 ms at low frequency, close to it. The filter is
    the bilinear transform of the analogue prototype with its cut-off prewarped, what
    `scipy.signal.butter(2, bandwidth_hz, fs=1000)` designs (and the rest state is
    `scipy.signal.lfilter_zi`'s), in closed form: importing scipy.signal costs more than
    a short recording takes to simulate.
    """
    k = math.tan(math.pi * bandwidth_hz / IMU_INTERNAL_RATE_HZ)
    norm = 1.0 + math.sqrt(2.0) * k + k * k
    b0 = k * k / norm
    b = np.array([b0, 2.0 * b0, b0])
    a = np.array([1.0, 2.0 * (k * k - 1.0) / norm, (1.0 - math.sqrt(2.0) * k + k * k) / norm])
    gain = b.sum() / a.sum()  # 1 up to rounding: a low-pass passes DC
    z1 = b[2] - a[2] * gain
    return b, a, np.array([z1 + b[1] - a[1] * gain, z1])


def imu_counts(
    force: np.ndarray,
    rate: np.ndarray,
    parts: MpuImperfections,
    config: ImuConfig,
    noise: ImuNoiseParams,
    campaign_time_s: np.ndarray,
    unit_noise: np.ndarray,
    mount: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Turn ideal (B, T, 3) specific force and rate at 1 kHz into int16 output counts.

    `campaign_time_s` (B,) is each episode's start on the rig clock (for the drift);
    `unit_noise` (B, T, 6) is standard-normal noise drawn from each episode's own
    generator, so an episode's samples never depend on what else is in the batch.
    `mount` (B, 3, 3) turns each episode's ideal vectors before the part sees them (a
    condition's shifted mount, `BatchPhysics.imu_rotation`); None: the design's mount.
    """
    fs = IMU_INTERNAL_RATE_HZ
    drift = np.sin(2 * math.pi * campaign_time_s / noise.drift_period_s + parts.drift_phase)
    # White noise of one-sided density n has variance n^2 * fs / 2 per sample.
    accel_sigma = noise.accel_noise_ug_per_rthz * 1e-6 * G0 * math.sqrt(fs / 2)
    gyro_sigma = float(np.deg2rad(noise.gyro_noise_dps_per_rthz)) * math.sqrt(fs / 2)
    b, a, zi = dlpf_coefficients(config.dlpf_hz)
    n_out = -(-force.shape[1] // config.decimation)
    accel = np.empty((force.shape[0], n_out, 3), dtype=np.int16)
    gyro = np.empty_like(accel)
    for ideal, matrix, bias, amplitude, sigma, column, lsb, out in (
        (
            force,
            parts.accel_matrix,
            parts.accel_bias,
            parts.accel_drift,
            accel_sigma,
            0,
            config.accel_lsb_per_g / G0,  # counts per m/s^2
            accel,
        ),
        (
            rate,
            parts.gyro_matrix,
            parts.gyro_bias,
            parts.gyro_drift,
            gyro_sigma,
            3,
            config.gyro_lsb_per_dps * 180.0 / math.pi,  # counts per rad/s
            gyro,
        ),
    ):
        per_episode = np.broadcast_to(matrix, (force.shape[0], 3, 3))
        if mount is not None:
            per_episode = matrix @ mount
        sensor_chain(
            np.ascontiguousarray(ideal, dtype=np.float64),
            np.ascontiguousarray(unit_noise, dtype=np.float64),
            column,
            np.ascontiguousarray(per_episode, dtype=np.float64),
            bias.astype(np.float64),
            (drift[:, None] * amplitude).astype(np.float64),
            sigma,
            b,
            a,
            zi,
            config.decimation,
            lsb,
            out,
        )
    return accel, gyro


@numba.njit(cache=True, error_model="numpy")
def sensor_chain(
    ideal: np.ndarray,
    unit_noise: np.ndarray,
    column: int,
    matrix: np.ndarray,
    bias: np.ndarray,
    drift: np.ndarray,
    sigma: float,
    b: np.ndarray,
    a: np.ndarray,
    zi: np.ndarray,
    decimation: int,
    lsb: float,
    out: np.ndarray,
) -> None:  # pragma: no cover - compiled
    """One sensor (accelerometer or gyroscope) of every episode, compiled: ideal (B, T, 3)
    -> matrix (B, 3, 3), bias, drift (B, 3) -> noise (`unit_noise[..., column:column + 3]` times
    `sigma`) -> the Butterworth (direct form II transposed, as scipy's `lfilter`, started
    at rest on the first sample) -> every `decimation`-th sample ->
    counts (`lsb` per unit), rounded half to even and clipped to int16, into `out`."""
    n_batch, n_samples, _ = ideal.shape
    x = np.empty(3)
    z0 = np.empty(3)  # the filter's state, per axis
    z1 = np.empty(3)
    for i in range(n_batch):
        kept = 0  # output samples so far; sample t is kept when t == kept * decimation
        for t in range(n_samples):
            keep = t == kept * decimation
            for c in range(3):
                v = ideal[i, t, 0] * matrix[i, c, 0] + ideal[i, t, 1] * matrix[i, c, 1]
                v = v + ideal[i, t, 2] * matrix[i, c, 2]
                v = v + bias[c] + drift[i, c]
                x[c] = v + sigma * unit_noise[i, t, column + c]
            for c in range(3):
                xn = x[c]
                if t == 0:
                    z0[c] = zi[0] * xn
                    z1[c] = zi[1] * xn
                yn = z0[c] + b[0] * xn
                z0[c] = z1[c] + xn * b[1] - yn * a[1]
                z1[c] = xn * b[2] - yn * a[2]
                if keep:
                    counts = np.rint(yn * lsb)
                    out[i, kept, c] = min(max(counts, INT16_MIN), INT16_MAX)
            if keep:
                kept += 1


def accel_scale(config: ImuConfig) -> float:
    """m/s^2 per count."""
    return units.accel_scale(config.accel_lsb_per_g)


def gyro_scale(config: ImuConfig) -> float:
    """rad/s per count."""
    return units.gyro_scale(config.gyro_lsb_per_dps)
