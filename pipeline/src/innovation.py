"""Innovation-ratio features: the deflation pulse's own response, relative to inflation.

Beyond the paper, and beyond the response ratio (`response.py`). The inflation pulse
sets the actuator ringing, and with silicone's light damping that ringing is still
there when the exhaust valve opens 500 ms later. The response ratio measures the
motion after the exhaust opens, so it counts that leftover ringing as deflation
response: in a punctured chamber, whose deflation moves nothing, the leftover is all
it measures. How much is left depends on the first mode's frequency and damping,
which change with everything the detector should ignore: the rest pose (punctured
neighbours let the actuator hang tilted, and gravity's share of its stiffness
changes), the elastomer, the temperature, a contact.

The actuator is close to linear over these milliradian perturbations, so its motion
after the exhaust opens is the free continuation of what it was doing before plus the
response to the deflation pulse alone (superposition). The free continuation of a
damped mode is predicted from the motion just before: an AR(2) recursion with a
constant (exactly a damped sinusoid on an offset), its two coefficients shared by the
three gyroscope axes (one mode moves them all), fitted by least squares on the
samples between the inlet closing and the exhaust opening on a `STEP_S` grid, then
run forward. The fit stops one filter time constant (1 / cutoff) before the exhaust
opens: the zero-phase low-pass spreads the deflation's onset that far back. What the measurement leaves beyond that prediction, the innovation, is
the deflation's own response. The feature is

    log10( E_innovation(exhaust) / E(inflation) )

with E the summed squared deviation of the gyroscope vector over `window_s` (from the
exhaust opening, and from the inlet opening with the pre-pulse mean removed). Both
energies scale alike with the actuator's gain (a stiffer or softer build, a contact,
punctured neighbours), so the ratio cancels it, and a sum over the three axes does
not depend on how the IMU is turned on its mount. The gyroscope reads angular rate,
which gravity does not enter; its offset and slow drift fall out with the constant.
An intact chamber's deflation moves the tip about half as much as its inflation did;
a punctured one has leaked its air during the delay and its innovation is noise.
"""

from __future__ import annotations

import numpy as np

from punctures.errors import InvalidInput
from punctures.pipeline.episodes import EpisodeSet
from punctures.pipeline.signals import Preparation, lowpass

INNOVATION_FEATURE_NAMES = ("gyro_innovation_ratio_log10",)
WINDOW_S = 0.15  # each pulse's response window
SETTLE_S = 0.025  # after the inlet closes, before the fit: the valve's and the flow's transients
STEP_S = 0.005  # the AR(2) grid: 200 Hz, far above the 6 Hz mode, averaging the noise
MIN_FIT_POINTS = 6  # below this the recursion is not fitted: the prediction is the last level
_GYRO = slice(3, 6)
_FLOOR = 1e-30


def free_continuation(before: np.ndarray, step: int, horizon: int) -> np.ndarray:
    """The free continuation of `before` ((C, n) samples, channels first) over the next
    `horizon` samples: AR(2) with a constant per channel and coefficients shared by the
    channels, fitted on every `step`-th sample counted back from the last, then solved
    in closed form (each channel's level plus two geometric modes from the recursion's
    roots, taken to the power j / step for the sample j ahead). Too few samples, or a
    recursion that would not decay to its level (a root on or outside the unit circle,
    a negative real or a double root, none of which a damped mode on a fine grid
    gives), predict the last level held."""
    y = before[:, ::-1][:, ::step][:, ::-1]
    channels, m = y.shape
    hold = np.repeat(before[:, -1:], horizon, axis=1)
    if m < MIN_FIT_POINTS:
        return hold
    rows = m - 2
    design = np.zeros((channels * rows, 2 + channels))
    design[:, 0] = y[:, 1:-1].ravel()
    design[:, 1] = y[:, :-2].ravel()
    for c in range(channels):
        design[c * rows : (c + 1) * rows, 2 + c] = 1.0
    coef = np.linalg.lstsq(design, y[:, 2:].ravel(), rcond=None)[0]
    a1, a2, const = coef[0], coef[1], coef[2:]
    roots = np.roots([1.0, -a1, -a2]).astype(complex)
    if (
        not np.all(np.isfinite(coef))
        or len(roots) != 2
        or np.max(np.abs(roots)) >= 1.0
        or abs(roots[0] - roots[1]) < 1e-9
        or np.any((np.abs(roots.imag) < 1e-12) & (roots.real <= 0.0))
    ):
        return hold
    level = const / (1.0 - a1 - a2)
    e_last, e_prev = y[:, -1] - level, y[:, -2] - level
    # e[k] = A r1^k + B r2^k with k = 0 at the last sample: A + B = e_last,
    # A / r1 + B / r2 = e_prev
    r1, r2 = roots
    amp_b = (e_prev - e_last / r1) / (1.0 / r2 - 1.0 / r1)
    amp_a = e_last - amp_b
    ahead = np.arange(1, horizon + 1) / step
    modes = amp_a[:, None] * r1 ** ahead[None, :] + amp_b[:, None] * r2 ** ahead[None, :]
    out: np.ndarray = level[:, None] + modes.real
    return out


def innovation_ratios(
    episodes: EpisodeSet,
    prep: Preparation,
    window_s: float = WINDOW_S,
    filtered: list[np.ndarray] | None = None,
) -> np.ndarray:
    """(N, 1) log10 ratio of the deflation's innovation energy to the inflation's energy
    (gyroscope). `filtered` is `signals.lowpass`'s output for these episodes, if at hand."""
    if filtered is None:
        filtered = lowpass(episodes, prep)
    step = max(1, round(STEP_S * episodes.imu_rate_hz))
    guard = 1.0 / prep.cutoff_hz if prep.cutoff_hz else 0.0
    out = np.empty((len(episodes), 1))
    for i, (t, x, v) in enumerate(zip(episodes.t_s, filtered, episodes.valves, strict=True)):
        if len(v.inlet_open) == 0 or len(v.inlet_close) == 0 or len(v.exhaust_open) == 0:
            raise InvalidInput(
                f"episode {episodes.episode_id[i]}",
                "has no inflation or deflation valve event for its chamber; "
                "its innovation ratio cannot be computed",
            )
        start_in, start_out = v.inlet_open[0], v.exhaust_open[0]
        g = x[_GYRO]
        before = t < start_in
        d = g - (g[:, before].mean(axis=1, keepdims=True) if before.any() else g[:, :1])
        e_in = np.sum(d[:, (t >= start_in) & (t < start_in + window_s)] ** 2)
        k0 = int(np.searchsorted(t, start_out))
        horizon = int(np.sum((t >= start_out) & (t < start_out + window_s)))
        # the fit ends `guard` before the exhaust opens: the zero-phase filter spreads
        # the deflation's onset that far back in time, and the fit must not see it
        end = max(int(np.searchsorted(t, start_out - guard)), 1)
        fit = np.flatnonzero(t[:end] >= v.inlet_close[0] + SETTLE_S)
        first = fit[0] if len(fit) else end - 1  # no time between the pulses: the last level
        predicted = free_continuation(d[:, first:end], step, k0 + horizon - end)
        e_out = np.sum((d[:, k0 : k0 + horizon] - predicted[:, k0 - end :]) ** 2)
        out[i, 0] = np.log10(max(e_out, _FLOOR) / max(e_in, _FLOOR))
    return out
