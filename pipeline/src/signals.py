"""Signal preparation before features: the low-pass filter and the perturbation segment.

The paper says only that the IMU data were filtered. We use a zero-phase Butterworth
low-pass (4th order, 30 Hz by default, applied forwards and backwards over the whole
episode so the segment's edges carry no start-up transient): it removes the sensor's
white noise above the actuator's bending modes (6 Hz free, ~25 Hz on the contact
object) without shifting their timing. Both the order and the cutoff are parameters.

The segment starts at the chamber under test's inflation valve opening and ends
`tail_s` after its last exhaust valve closes, both from the recorded valve events.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from functools import lru_cache

import numpy as np
from scipy import signal

from punctures.errors import InvalidInput
from punctures.pipeline.episodes import EpisodeSet
from punctures.validate import check_int, check_range


@dataclass(frozen=True)
class Preparation:
    """How IMU data are filtered and segmented before features."""

    filter_order: int = 4
    cutoff_hz: float = 30.0  # 0 disables the filter
    tail_s: float = 0.3  # after the last exhaust valve closes

    def __post_init__(self) -> None:
        check_int("filter_order", self.filter_order, 1, 10)
        check_range("cutoff_hz", self.cutoff_hz, 0.0, 1e4, unit="Hz")
        check_range("tail_s", self.tail_s, 0.0, 60.0, unit="s")

    def to_dict(self) -> dict:
        return asdict(self)


def segments(
    episodes: EpisodeSet, prep: Preparation, filtered: list[np.ndarray] | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Filtered IMU segments as a padded (N, 6, L) array (channels first: each axis is one
    contiguous row) and its (N, L) validity mask, valid samples first in each row.
    `filtered` is `lowpass`'s output, if at hand."""
    cuts = []
    for i, (t, v) in enumerate(zip(episodes.t_s, episodes.valves, strict=True)):
        if len(v.inlet_open) == 0 or len(v.exhaust_close) == 0:
            raise InvalidInput(
                f"episode {episodes.episode_id[i]}",
                "has no inflation or deflation valve event for its chamber; it cannot be segmented",
            )
        lo = np.searchsorted(t, v.inlet_open[0])
        hi = np.searchsorted(t, v.exhaust_close[-1] + prep.tail_s)
        cuts.append((lo, hi))
    if filtered is None:
        filtered = lowpass(episodes, prep)
    length = max(hi - lo for lo, hi in cuts)
    out = np.zeros((len(cuts), 6, length))
    mask = np.zeros((len(cuts), length), dtype=bool)
    for i, (lo, hi) in enumerate(cuts):
        out[i, :, : hi - lo] = filtered[i][:, lo:hi]
        mask[i, : hi - lo] = True
    return out, mask


def lowpass(episodes: EpisodeSet, prep: Preparation) -> list[np.ndarray]:
    """Every episode's IMU data through the zero-phase low-pass, as (6, n) arrays (channels
    first), whole episodes at once (vectorised over episodes of equal length)."""
    rate = episodes.imu_rate_hz
    if not prep.cutoff_hz:
        return [np.ascontiguousarray(x.T) for x in episodes.imu]
    if prep.cutoff_hz >= rate / 2:
        raise InvalidInput(
            "cutoff_hz", f"{prep.cutoff_hz:g} Hz must be below half the IMU rate ({rate / 2:g} Hz)"
        )
    sos = _butter(prep.filter_order, prep.cutoff_hz, rate)
    imu = episodes.imu
    out: list[np.ndarray] = [np.empty(0)] * len(imu)
    lengths = np.array([len(x) for x in imu])
    for n in np.unique(lengths):
        idx = np.flatnonzero(lengths == n)
        stacked = np.stack([imu[i].T for i in idx])  # (B, 6, n): filter along the last axis
        filtered = zero_phase(sos, stacked)
        for j, i in enumerate(idx):
            out[i] = filtered[j]
    return out


@lru_cache(maxsize=32)
def _butter(order: int, cutoff_hz: float, rate_hz: float) -> np.ndarray:
    sos = signal.butter(order, cutoff_hz, fs=rate_hz, output="sos")
    return sos


def zero_phase(sos: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Forward-backward filtering along the last axis, as `scipy.signal.sosfiltfilt`
    with its defaults (odd extension of 3 (2 n_sections + 1) samples, steady-state initial
    conditions), with less per-call overhead: one episode is filtered in ~0.1 ms."""
    n_sections = sos.shape[0]
    ntaps = 2 * n_sections + 1 - min(int((sos[:, 2] == 0).sum()), int((sos[:, 5] == 0).sum()))
    pad = 3 * ntaps
    if x.shape[-1] <= pad:
        raise InvalidInput(
            "episode", f"{x.shape[-1]} samples are too few to filter (more than {pad} needed)"
        )
    first, last = x[..., :1], x[..., -1:]
    ext = np.concatenate(
        [2 * first - x[..., pad:0:-1], x, 2 * last - x[..., -2 : -pad - 2 : -1]], axis=-1
    )
    # Starting in steady state at the first value is, by linearity and the filter's unit
    # DC gain, filtering the offset-free signal from rest and adding the offset back:
    # sosfilt without `zi` takes a much faster path.
    start = ext[..., :1]
    y = signal.sosfilt(sos, ext - start, axis=-1) + start
    y = y[..., ::-1]
    start = y[..., :1]
    y = signal.sosfilt(sos, y - start, axis=-1) + start
    return np.ascontiguousarray(y[..., ::-1][..., pad:-pad])
