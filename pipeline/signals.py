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


def segments(episodes: EpisodeSet, prep: Preparation) -> tuple[np.ndarray, np.ndarray]:
    """Filtered IMU segments as a padded (N, L, 6) array and its (N, L) validity mask."""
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
    filtered = lowpass(episodes, prep)
    length = max(hi - lo for lo, hi in cuts)
    out = np.zeros((len(cuts), length, 6))
    mask = np.zeros((len(cuts), length), dtype=bool)
    for i, (lo, hi) in enumerate(cuts):
        out[i, : hi - lo] = filtered[i][lo:hi]
        mask[i, : hi - lo] = True
    return out, mask


def lowpass(episodes: EpisodeSet, prep: Preparation) -> list[np.ndarray]:
    """Every episode's IMU data through the zero-phase low-pass, whole episodes at once
    (vectorised over episodes of equal length)."""
    rate = episodes.imu_rate_hz
    if not prep.cutoff_hz:
        return episodes.imu
    if prep.cutoff_hz >= rate / 2:
        raise InvalidInput(
            "cutoff_hz", f"{prep.cutoff_hz:g} Hz must be below half the IMU rate ({rate / 2:g} Hz)"
        )
    sos = signal.butter(prep.filter_order, prep.cutoff_hz, fs=rate, output="sos")
    imu = episodes.imu
    out: list[np.ndarray] = [np.empty(0)] * len(imu)
    lengths = np.array([len(x) for x in imu])
    for n in np.unique(lengths):
        idx = np.flatnonzero(lengths == n)
        filtered = signal.sosfiltfilt(sos, np.stack([imu[i] for i in idx]), axis=1)
        for j, i in enumerate(idx):
            out[i] = filtered[j]
    return out
