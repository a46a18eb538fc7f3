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

import numpy as np

from punctures.errors import InvalidInput
from punctures.pipeline.episodes import AXES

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

    Each row's valid samples must come first (as `signals.segments` lays them out).
    Episodes of equal length are computed together, each axis a contiguous row, with
    products summed in one pass (einsum) rather than through temporaries.
    """
    conv = conv or FeatureConventions()
    counts = mask.sum(axis=1)
    if np.any(counts < 4):
        raise InvalidInput("segment", "fewer than 4 samples: too short for kurtosis and skewness")
    if not np.array_equal(mask, np.arange(mask.shape[1])[None, :] < counts[:, None]):
        raise InvalidInput("segment mask", "valid samples must come first in each row")
    out = np.empty((len(segments), 6, len(FEATURES)))
    for n in np.unique(counts):
        idx = np.flatnonzero(counts == n)
        x = segments[idx, :, :n] if n < segments.shape[2] else segments[idx]  # (b, 6, n)
        out[idx] = _axis_features(x, conv)
    return np.nan_to_num(out.reshape(len(segments), -1), nan=0.0, posinf=0.0, neginf=0.0)


def _axis_features(x: np.ndarray, conv: FeatureConventions) -> np.ndarray:
    """(b, 6, n) -> (b, 6, 10); see the module docstring for the definitions."""
    n = x.shape[-1]
    mean = x.sum(axis=-1) / n
    d = x - mean[..., None]
    d2 = d * d
    m2 = d2.sum(axis=-1) / n
    m3 = np.einsum("ijk,ijk->ij", d2, d) / n
    m4 = np.einsum("ijk,ijk->ij", d2, d2) / n
    rms = np.sqrt(np.einsum("ijk,ijk->ij", x, x) / n)
    a = np.abs(x)
    mean_abs = a.sum(axis=-1) / n
    peak = a.max(axis=-1)
    np.sqrt(a, out=a)
    mean_sqrt = a.sum(axis=-1) / n
    std = np.sqrt(m2 * n / (n - conv.std_ddof))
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
    return np.stack(columns, axis=-1)
