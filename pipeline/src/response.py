"""Response-ratio features: how much the tip moves on deflation, relative to inflation.

Beyond the paper. The paper's key observation is that deflating a punctured chamber
hardly moves the actuator (it is already empty), while its inflation pulse still does.
Everything that changes the actuator's response as a whole (a tip resting on an object,
neighbouring chambers punctured, a stiffer or softer build) scales the inflation and
the deflation responses alike, so their ratio keeps the puncture signature and cancels
the rest. This is why a detector on these ratios holds on Datasets 2 and 3 without
retuning, where detectors on the sixty absolute features do not.

Per episode, after the same zero-phase filter as the sixty features and with the
pre-pulse mean removed: E_in and E_out are the summed squared gyroscope (and,
separately, accelerometer) deviations over `window_s` from the inlet valve opening and
from the first exhaust valve opening (both windows shortened to the time between the
two openings when that is shorter, as in a fast protocol); the features are
log10(E_out / E_in).
"""

from __future__ import annotations

import numpy as np

from punctures.pipeline.episodes import EpisodeSet
from punctures.pipeline.signals import Preparation, lowpass

RESPONSE_FEATURE_NAMES = ("gyro_deflation_ratio_log10", "accel_deflation_ratio_log10")
WINDOW_S = 0.2


def response_ratios(
    episodes: EpisodeSet,
    prep: Preparation,
    window_s: float = WINDOW_S,
    filtered: list[np.ndarray] | None = None,
) -> np.ndarray:
    """(N, 2) log10 deflation/inflation energy ratios, gyroscope then accelerometer.
    `filtered` is `signals.lowpass`'s output for these episodes, if at hand."""
    if filtered is None:
        filtered = lowpass(episodes, prep)
    out = np.empty((len(episodes), 2))
    for i, (t, x, v) in enumerate(zip(episodes.t_s, filtered, episodes.valves, strict=True)):
        start_in, start_out = v.inlet_open[0], v.exhaust_open[0]
        before = t < start_in
        d = x - (x[:, before].mean(axis=1, keepdims=True) if before.any() else x[:, :1])  # (6, n)
        # Both windows end where the deflation starts when the delay is shorter than
        # `window_s` (a fast protocol): the inflation window must not hold the deflation.
        w = min(window_s, start_out - start_in)
        win_in = (t >= start_in) & (t < start_in + w)
        win_out = (t >= start_out) & (t < start_out + w)
        for j, cols in enumerate((slice(3, 6), slice(0, 3))):
            e_in = np.sum(d[cols, win_in] ** 2)
            e_out = np.sum(d[cols, win_out] ** 2)
            out[i, j] = np.log10(max(e_out, 1e-30) / max(e_in, 1e-30))
    return out
