"""The innovation-ratio detector: invariant to what it claims (gain, mount rotation,
offsets, the inflation's leftover ringing), moved by what it should be (a puncture), and
its state on disk refused when wrong."""

from __future__ import annotations

import json

import numpy as np
import pytest

from punctures.errors import InvalidInput
from punctures.pipeline.detectors import DETECTORS, DetectorKind
from punctures.pipeline.episodes import EpisodeSet, ValveTimes, from_streams
from punctures.pipeline.innovation import (
    INNOVATION_FEATURE_NAMES,
    free_continuation,
    innovation_ratios,
)
from punctures.pipeline.innovation_detector import InnovationRatioDetector
from punctures.pipeline.kinds import FeatureSet
from punctures.pipeline.model_store import ModelSet, load_models, save_models
from punctures.pipeline.response import response_ratios
from punctures.pipeline.signals import Preparation
from punctures.pipeline.training import TrainConfig, TrainedDetector, train_detectors
from punctures.recorder.conditions import Condition
from punctures.recorder.protocols import LOCALISATION
from punctures.recorder.rig import EpisodeRequest
from punctures.recorder.sim import SimulatedRig

RATE = 1000.0
T_IN, T_OUT = 0.2, 0.72  # the localisation protocol's valve openings
F_HZ, ZETA = 6.4, 0.05  # a lightly damped first mode, as silicone's


def _mode(t: np.ndarray, start: float, amplitude: float) -> np.ndarray:
    """A damped first-mode response to a pulse at `start` (zero before it)."""
    s = np.clip(t - start, 0.0, None)
    w = 2 * np.pi * F_HZ
    return np.where(t >= start, amplitude * np.exp(-ZETA * w * s) * np.sin(w * s), 0.0)


def _episode_set(gyros: list[np.ndarray], exhaust: bool = True) -> EpisodeSet:
    """Episodes of the localisation protocol's timing with the given (n, 3) gyroscope
    signals and a still accelerometer."""
    n = len(gyros)
    t = np.arange(0.1, 1.1, 1 / RATE)
    imu = [np.hstack([np.tile([0.0, 0.0, 9.81], (len(t), 1)), g]) for g in gyros]
    out = np.array([T_OUT]) if exhaust else np.array([])
    valves = ValveTimes(np.array([T_IN]), np.array([T_IN + 0.02]), out, out + 0.02)
    return EpisodeSet(
        episode_id=np.array([f"e{i}" for i in range(n)], dtype=object),
        chamber=np.full(n, 3),
        is_punctured=np.zeros(n, bool),
        diameter_mm=np.zeros(n),
        contact=np.zeros(n, bool),
        protocol=np.array(["localisation"] * n, dtype=object),
        imu_rate_hz=RATE,
        t_s=[t] * n,
        imu=imu,
        valves=[valves] * n,
    )


def _gyro(kick: float, axis=(0.0, 1.0, 0.0)) -> np.ndarray:
    """Rate about `axis`: the inflation's ringing, plus a deflation kick of `kick` times
    its amplitude (1: an intact chamber's pulse pair, 0: a punctured one's)."""
    t = np.arange(0.1, 1.1, 1 / RATE)
    rate = _mode(t, T_IN, -1.0) + _mode(t, T_OUT, kick)
    return rate[:, None] * np.asarray(axis)[None, :]


def _ratios(gyros: list[np.ndarray]) -> np.ndarray:
    return innovation_ratios(_episode_set(gyros), Preparation())[:, 0]


def test_free_continuation_predicts_a_damped_mode_on_an_offset():
    t = np.arange(0.0, 0.6, 1 / RATE)
    x = 0.3 + _mode(t, 0.0, 1.0)
    before, after = x[:400], x[400:550]
    two = np.vstack([before, 2.0 * before - 1.0])  # channels share the mode, not the offset
    predicted = free_continuation(two, 5, len(after))
    np.testing.assert_allclose(predicted[0], after, atol=1e-9)
    np.testing.assert_allclose(predicted[1], 2.0 * after - 1.0, atol=1e-9)


def test_free_continuation_holds_the_level_when_it_cannot_predict():
    t = np.arange(0.0, 0.4, 1 / RATE)
    growing = (np.exp(3 * t) * np.sin(2 * np.pi * F_HZ * t))[None, :]
    np.testing.assert_array_equal(
        free_continuation(growing, 5, 50), np.full((1, 50), growing[0, -1])
    )
    few = np.arange(10.0)[None, :]  # two points on the 5-sample grid
    np.testing.assert_array_equal(free_continuation(few, 5, 3), np.full((1, 3), 9.0))


def test_the_inflations_ringing_is_not_counted_as_deflation_response():
    intact, punctured = _gyro(1.0), _gyro(0.0)
    r = _ratios([intact, punctured])
    # intact: the kick's own energy is the inflation's (same amplitude): log ratio ~ 0;
    # punctured: nothing but ringing after the exhaust opens, which is predicted away
    assert r[0] == pytest.approx(0.0, abs=0.05)
    assert r[1] < -4.0
    # the response ratio counts the ringing as deflation response
    raw = response_ratios(_episode_set([intact, punctured]), Preparation())[:, 0]
    assert raw[1] > -1.5 and r[1] < raw[1] - 2.5


def test_invariant_to_gain_mount_rotation_and_offsets():
    base = _gyro(0.7)
    angle = np.deg2rad(35.0)
    turn = np.array(
        [[1, 0, 0], [0, np.cos(angle), -np.sin(angle)], [0, np.sin(angle), np.cos(angle)]]
    )
    variants = [
        base,
        4.0 * base,  # a stiffer or softer build, a contact: both pulses scaled alike
        base @ turn.T,  # the IMU turned on its mount
        base + np.array([0.02, -0.01, 0.03]),  # a gyroscope offset
    ]
    r = _ratios(variants)
    np.testing.assert_allclose(r, r[0], atol=1e-6)
    # a weaker deflation response (air lost before the exhaust opened) lowers it
    weaker = _ratios([_gyro(0.7), _gyro(0.35), _gyro(0.1)])
    assert weaker[0] > weaker[1] > weaker[2]


def test_an_episode_without_its_deflation_event_is_refused():
    with pytest.raises(InvalidInput, match="innovation ratio"):
        innovation_ratios(_episode_set([_gyro(1.0)], exhaust=False), Preparation())


@pytest.fixture(scope="module")
def simulated():
    """Twelve working and four punctured episodes of chamber 3 from the simulated rig."""
    requests = [EpisodeRequest(LOCALISATION, 3, Condition()) for _ in range(12)]
    requests += [EpisodeRequest(LOCALISATION, 3, Condition({3: 1.06})) for _ in range(4)]
    return from_streams(list(SimulatedRig(seed=3).run_many(requests)))


def test_a_puncture_raises_the_score_and_training_picks_the_detector_up(simulated):
    trained = train_detectors(simulated, TrainConfig(detectors=("innovation-ratio",)))
    assert [t.key for t in trained] == ["innovation-ratio"]
    t = trained[0]
    assert t.feature_set == FeatureSet.INNOVATION and t.selection is None
    assert isinstance(t.detector, InnovationRatioDetector)
    assert list(t.detector.feature_names_in_) == list(INNOVATION_FEATURE_NAMES)
    x = innovation_ratios(simulated, Preparation())
    scores = t.detector.anomaly_score(x)
    working, punctured = scores[~simulated.is_punctured], scores[simulated.is_punctured]
    assert punctured.min() > working.max() + 5.0  # robust z-scores: far apart
    assert np.all(punctured >= t.threshold)
    # one-sided: more deflation response than the working median is no anomaly
    assert np.all(t.detector.anomaly_score(x + 1.0) < scores)
    assert t.detector.anomaly_score(np.array([[5.0]]))[0] < 0


def test_the_estimator_interface_on_its_own_feature():
    rng = np.random.default_rng(0)
    x = rng.normal(-0.5, 0.1, size=(200, 1))
    det = DETECTORS[DetectorKind.INNOVATION_RATIO]().fit(x, feature_names=INNOVATION_FEATURE_NAMES)
    assert det.get_params() == {"contamination": 0.01}
    assert det.median_.shape == (1,) and det.spread_.shape == (1,)
    assert det.predict(np.array([[-0.5], [-3.0]])).tolist() == [1, -1]
    with pytest.raises(InvalidInput, match="1 features"):
        det.score_samples(np.zeros((3, 2)))
    with pytest.raises(ValueError, match="working ones only"):
        InnovationRatioDetector().fit(x, np.ones(len(x), bool))


def _saved(tmp_path, X: np.ndarray) -> tuple:
    det = InnovationRatioDetector().fit(X)
    t = TrainedDetector("innovation-ratio", det, FeatureSet.INNOVATION, None, 3.0)
    config = TrainConfig(detectors=("innovation-ratio",))
    save_models(ModelSet(config, [t]), tmp_path)
    return tmp_path, tmp_path / "innovation-ratio.json", det


def test_models_round_trip_and_bad_state_is_refused(tmp_path):
    rng = np.random.default_rng(1)
    folder, card_path, fitted = _saved(tmp_path / "good", rng.normal(size=(50, 1)))
    loaded = load_models(folder).detector("innovation-ratio")
    assert loaded.feature_set == FeatureSet.INNOVATION
    assert json.loads(card_path.read_text())["features"] == list(INNOVATION_FEATURE_NAMES)
    x = rng.normal(size=(5, 1))
    np.testing.assert_array_equal(loaded.detector.anomaly_score(x), fitted.anomaly_score(x))

    card = json.loads(card_path.read_text())
    card["feature_set"] = "sixty-one"
    card_path.write_text(json.dumps(card))
    with pytest.raises(InvalidInput, match="unknown feature set"):
        load_models(folder)

    folder, _, _ = _saved(tmp_path / "wide", rng.normal(size=(50, 2)))  # two columns
    with pytest.raises(InvalidInput, match="reads 2 features, the card selects 1"):
        load_models(folder)
