"""The sixty features of the paper (section III-D): ten per IMU axis, vectorised.

Per axis, over the filtered segment: mean, standard deviation, RMS, shape factor
(RMS / mean|x|), kurtosis, skewness, crest factor (peak / RMS), impulse factor
(peak / mean|x|), clearance factor (peak / mean(sqrt|x|)^2) and peak value (max|x|).

The paper's ten are MATLAB's time-domain signal features, so the default conventions
are MATLAB's: `std` normalised by N - 1, kurtosis Pearson's (a normal signal has 3),
kurtosis and skewness biased (moments normalised by N). Fisher's kurtosis (normal: 0),
the bias-corrected estimators and N-normalised std are selectable.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numba
import numpy as np

from punctures.errors import InvalidInput
from punctures.recorder.units import IMU_AXIS_NAMES as AXES

FEATURES = (
    "mean",
    "std",
    "rms",
    "shape_factor",
    "kurtosis",
    "skewness",
    "crest_factor",
    "impulse_factor",
    "clearance_factor",
    "peak",
)
FEATURE_NAMES = tuple(f"{axis}_{f}" for axis in AXES for f in FEATURES)


@dataclass(frozen=True)
class FeatureConventions:
    """Estimator conventions; the defaults are MATLAB's (see the module docstring)."""

    kurtosis: str = "pearson"  # or "fisher" (excess kurtosis)
    bias: bool = True  # biased moment estimators (MATLAB's and scipy's default)
    std_ddof: int = 1  # MATLAB's std; numpy's default is 0

    def __post_init__(self) -> None:
        if self.kurtosis not in ("pearson", "fisher"):
            raise InvalidInput("kurtosis", f"{self.kurtosis!r} is not 'pearson' or 'fisher'")
        if self.std_ddof not in (0, 1):
            raise InvalidInput("std_ddof", f"{self.std_ddof!r} is not 0 or 1")

    def to_dict(self) -> dict:
        return asdict(self)


def extract(
    segments: np.ndarray, mask: np.ndarray, conv: FeatureConventions | None = None
) -> np.ndarray:
    """(N, 6, L) segments with an (N, L) mask -> (N, 60) features, ordered as FEATURE_NAMES.

    Each row's valid samples must come first (as `signals.segments` lays them out). All
    episodes go through one compiled kernel (`_moments`) that reads each axis twice (sums,
    then central moments), which is what makes the sixty features cost a few memory
    passes instead of some thirty numpy temporaries.
    """
    conv = conv or FeatureConventions()
    counts = mask.sum(axis=1)
    if np.any(counts < 4):
        raise InvalidInput("segment", "fewer than 4 samples: too short for kurtosis and skewness")
    first_gap = np.where(mask.all(axis=1), mask.shape[1], mask.argmin(axis=1))
    if not np.array_equal(first_gap, counts):
        raise InvalidInput("segment mask", "valid samples must come first in each row")
    raw = np.empty((len(segments), segments.shape[1], 8))
    _moments(np.ascontiguousarray(segments, dtype=np.float64), counts.astype(np.int64), raw)
    mean, m2, m3, m4, mean_sq, mean_abs, mean_sqrt, peak = (raw[..., k] for k in range(8))
    n = counts[:, None].astype(np.float64)
    std = np.sqrt(m2 * n / (n - conv.std_ddof))
    rms = np.sqrt(mean_sq)
    with np.errstate(divide="ignore", invalid="ignore"):
        skew = m3 / m2**1.5
        kurt = m4 / m2**2
        if not conv.bias:
            # The adjusted Fisher-Pearson estimators (scipy's bias=False, MATLAB's flag 0).
            skew = skew * np.sqrt(n * (n - 1)) / (n - 2)
            kurt = ((n + 1) * (kurt - 3) + 6) * (n - 1) / ((n - 2) * (n - 3)) + 3
        if conv.kurtosis == "fisher":
            kurt = kurt - 3
        columns = (
            mean,
            std,
            rms,
            rms / mean_abs,
            kurt,
            skew,
            peak / rms,
            peak / mean_abs,
            peak / mean_sqrt**2,
            peak,
        )
    out = np.stack(columns, axis=-1).reshape(len(segments), -1)
    return np.nan_to_num(out, nan=0.0, posinf=0.0, neginf=0.0)


_BLOCK = 256  # samples summed directly; block sums are then added (keeps rounding ~1e-15)


@numba.njit(cache=True, fastmath=True)
def _moments(
    x: np.ndarray, counts: np.ndarray, out: np.ndarray
) -> None:  # pragma: no cover - compiled
    """Per (episode, axis): mean, m2, m3, m4 (central, / n), mean of x^2, of |x|, of
    sqrt|x|, and max|x|, from the first counts[i] samples, in out[i, axis, 0..7]."""
    for i in range(x.shape[0]):
        n = counts[i]
        for c in range(x.shape[1]):
            s = 0.0
            sq = 0.0
            sa = 0.0
            sr = 0.0
            peak = 0.0
            for start in range(0, n, _BLOCK):
                bs = 0.0
                bq = 0.0
                ba = 0.0
                br = 0.0
                for k in range(start, min(start + _BLOCK, n)):
                    v = x[i, c, k]
                    a = abs(v)
                    bs += v
                    bq += v * v
                    ba += a
                    br += np.sqrt(a)
                    peak = max(peak, a)
                s += bs
                sq += bq
                sa += ba
                sr += br
            mean = s / n
            m2 = 0.0
            m3 = 0.0
            m4 = 0.0
            for start in range(0, n, _BLOCK):
                b2 = 0.0
                b3 = 0.0
                b4 = 0.0
                for k in range(start, min(start + _BLOCK, n)):
                    d = x[i, c, k] - mean
                    d2 = d * d
                    b2 += d2
                    b3 += d2 * d
                    b4 += d2 * d2
                m2 += b2
                m3 += b3
                m4 += b4
            out[i, c, 0] = mean
            out[i, c, 1] = m2 / n
            out[i, c, 2] = m3 / n
            out[i, c, 3] = m4 / n
            out[i, c, 4] = sq / n
            out[i, c, 5] = sa / n
            out[i, c, 6] = sr / n
            out[i, c, 7] = peak
