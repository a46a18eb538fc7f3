"""Features and signal preparation against independent computations."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import signal, stats

from punctures.errors import InvalidInput
from punctures.pipeline.episodes import from_streams
from punctures.pipeline.features import FEATURE_NAMES, FeatureConventions, extract
from punctures.pipeline.response import RESPONSE_FEATURE_NAMES, response_ratios
from punctures.pipeline.selection import ttest_ranking, working_only_selection
from punctures.pipeline.signals import Preparation, lowpass, segments
from punctures.recorder.conditions import Condition
from punctures.recorder.protocols import LOCALISATION, SEVERITY
from punctures.recorder.rig import EpisodeRequest
from punctures.recorder.sim import SimulatedRig


@pytest.fixture(scope="module")
def episodes():
    requests = [EpisodeRequest(LOCALISATION, c, Condition()) for c in (1, 3, 5)]
    requests += [EpisodeRequest(LOCALISATION, c, Condition({c: 1.06})) for c in (1, 3, 5)]
    return from_streams(list(SimulatedRig(seed=4).run_many(requests)), "test")


AXES = ("ax", "ay", "az", "gx", "gy", "gz")  # the recorded order: accelerometer, then gyro


def _reference(x: np.ndarray, conv: FeatureConventions) -> dict[str, float]:
    """The ten features of one axis, by name, computed independently with numpy and scipy."""
    rms = np.sqrt(np.mean(x**2))
    peak = np.max(np.abs(x))
    return {
        "mean": np.mean(x),
        "std": np.std(x, ddof=conv.std_ddof),
        "rms": rms,
        "shape_factor": rms / np.mean(np.abs(x)),
        "kurtosis": stats.kurtosis(x, fisher=conv.kurtosis == "fisher", bias=conv.bias),
        "skewness": stats.skew(x, bias=conv.bias),
        "crest_factor": peak / rms,
        "impulse_factor": peak / np.mean(np.abs(x)),
        "clearance_factor": peak / np.mean(np.sqrt(np.abs(x))) ** 2,
        "peak": peak,
    }


@pytest.mark.parametrize(
    "conv",
    [
        FeatureConventions(),  # MATLAB: Pearson, biased, std N-1
        FeatureConventions(kurtosis="fisher", bias=True, std_ddof=0),  # scipy / numpy defaults
        FeatureConventions(kurtosis="fisher", bias=False, std_ddof=1),
    ],
)
def test_features_equal_an_independent_computation(episodes, conv):
    prep = Preparation()
    seg, mask = segments(episodes, prep)
    got = extract(seg, mask, conv)
    assert got.shape == (len(episodes), 60) and len(FEATURE_NAMES) == 60
    for i in range(len(episodes)):
        x = seg[i][:, mask[i]]
        by_name = {
            f"{axis}_{name}": value
            for a, axis in enumerate(AXES)
            for name, value in _reference(x[a], conv).items()
        }
        assert sorted(by_name) == sorted(FEATURE_NAMES)
        want = np.array([by_name[n] for n in FEATURE_NAMES])  # each column under its name
        np.testing.assert_allclose(got[i], want, rtol=1e-9, atol=0)


def test_ragged_segments_use_only_their_own_samples():
    rng = np.random.default_rng(0)
    a, b = rng.normal(size=(300, 6)), rng.normal(size=(200, 6))
    seg = np.zeros((2, 6, 300))
    seg[0], seg[1, :, :200] = a.T, b.T
    seg[1, :, 200:] = 1e6  # padding must be ignored
    mask = np.zeros((2, 300), bool)
    mask[0], mask[1, :200] = True, True
    got = extract(seg, mask)
    conv = FeatureConventions()
    for row, x in ((0, a), (1, b)):  # the full row and the short one, each its own samples
        want = [v for k in range(6) for v in _reference(x[:, k], conv).values()]
        np.testing.assert_allclose(got[row], want, rtol=1e-9)


def test_segments_come_from_the_recorded_valve_events(episodes):
    prep = Preparation(cutoff_hz=0.0, tail_s=0.1)
    seg, mask = segments(episodes, prep)
    v = episodes.valves[0]
    # inlet opens at 200 ms, the exhaust closes at 740 ms: 540 ms + 100 ms tail at 1 kHz
    assert mask[0].sum() == round((v.exhaust_close[-1] + 0.1 - v.inlet_open[0]) * 1000)
    start = np.searchsorted(episodes.t_s[0], v.inlet_open[0])
    np.testing.assert_array_equal(seg[0, :, 0], episodes.imu[0][start])  # unfiltered, first sample


def test_filter_is_zero_phase_butterworth(episodes):
    prep = Preparation(filter_order=4, cutoff_hz=30.0, tail_s=0.3)
    seg, mask = segments(episodes, prep)
    sos = signal.butter(4, 30.0, fs=episodes.imu_rate_hz, output="sos")
    want = signal.sosfiltfilt(sos, episodes.imu[2], axis=0)
    start = np.searchsorted(episodes.t_s[2], episodes.valves[2].inlet_open[0])
    # scipy's sosfiltfilt to rounding: 1e-11 absolute on a signal of ~10 m/s^2
    np.testing.assert_allclose(
        seg[2][:, mask[2]].T, want[start : start + mask[2].sum()], rtol=1e-12, atol=1e-11
    )


def test_bad_preparation_is_refused(episodes):
    with pytest.raises(InvalidInput, match="cutoff_hz"):
        segments(episodes, Preparation(cutoff_hz=600.0))
    with pytest.raises(InvalidInput, match="filter_order"):
        Preparation(filter_order=0)
    with pytest.raises(InvalidInput, match="kurtosis"):
        FeatureConventions(kurtosis="gauss")


def test_ttest_ranking_matches_scipy_and_working_only_never_sees_punctured(episodes):
    seg, mask = segments(episodes, Preparation())
    x = extract(seg, mask)
    y = episodes.is_punctured
    sel = ttest_ranking(x, y, k=20)
    t = np.abs(stats.ttest_ind(x[~y], x[y]).statistic)
    assert list(sel.indices) == list(np.argsort(-np.nan_to_num(t), kind="stable")[:20])
    assert len(sel.names) == 20 and sel.method == "ttest"
    work = working_only_selection(x[~y], k=5, max_corr=0.95)
    kept = x[~y][:, list(work.indices)]
    corr = np.corrcoef(kept, rowvar=False)
    assert len(work.indices) == 5 and work.method == "working-only"
    assert np.all(np.abs(corr[np.triu_indices(5, 1)]) <= 0.95)  # no near-copies kept
    with pytest.raises(InvalidInput):
        ttest_ranking(x[~y], y[~y])


def test_response_ratios_separate_punctured_from_working():
    requests = [
        EpisodeRequest(SEVERITY, 3, Condition({3: d}) if d else Condition()) for d in (0, 1.3)
    ]
    eps = from_streams(list(SimulatedRig(seed=1).run_many(requests)))
    r = response_ratios(eps, Preparation())
    # deflating an empty chamber barely moves the tip: orders of magnitude less energy
    assert r[1, 0] < r[0, 0] - 0.7
    # each column is its documented quantity: log10 of the deflation / inflation energy of
    # the filtered gyroscope (column 0) and accelerometer (column 1) over 0.2 s
    filtered = lowpass(eps, Preparation())
    assert RESPONSE_FEATURE_NAMES == ("gyro_deflation_ratio_log10", "accel_deflation_ratio_log10")
    for i in range(len(eps)):
        t, x, v = eps.t_s[i], filtered[i], eps.valves[i]
        d = x - x[:, t < v.inlet_open[0]].mean(axis=1, keepdims=True)
        win_in = (t >= v.inlet_open[0]) & (t < v.inlet_open[0] + 0.2)
        win_out = (t >= v.exhaust_open[0]) & (t < v.exhaust_open[0] + 0.2)
        for col, axes in ((0, slice(3, 6)), (1, slice(0, 3))):
            want = np.log10(np.sum(d[axes, win_out] ** 2) / np.sum(d[axes, win_in] ** 2))
            assert r[i, col] == pytest.approx(want, rel=1e-12)


def test_working_only_selection_ranks_by_consistency_and_drops_near_copies():
    rng = np.random.default_rng(1)
    steady = 10.0 + 0.1 * rng.normal(size=200)  # |median| / MAD about 100
    loose = 1.0 + 1.0 * rng.normal(size=200)  # about 1
    copy = 2.0 * steady + 1e-4 * rng.normal(size=200)  # as consistent, but a near-copy
    middle = 5.0 + 0.5 * rng.normal(size=200)  # about 10
    x = np.column_stack([loose, steady, copy, middle])
    sel = working_only_selection(x, k=3, max_corr=0.95)
    assert sel.indices[:2] in ((1, 3), (2, 3))  # the most consistent first, its copy dropped
    assert sel.indices[-1] == 0 and list(sel.scores) == sorted(sel.scores, reverse=True)
