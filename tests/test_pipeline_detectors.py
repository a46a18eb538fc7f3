"""Detectors: equal to scikit-learn used directly, deterministic, never fitted on punctures."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from sklearn.ensemble import IsolationForest
from sklearn.svm import OneClassSVM

from punctures.pipeline import training
from punctures.pipeline.detectors import (
    AutoencoderDetector,
    IsolationForestDetector,
    OneClassSVMDetector,
)
from punctures.pipeline.episodes import from_streams
from punctures.pipeline.evaluation import evaluate_detectors
from punctures.pipeline.kinds import DetectorKind, FeatureSet
from punctures.pipeline.severity import SeverityModel, alpha_from_t0, t0_seconds
from punctures.pipeline.thresholds import Rule
from punctures.pipeline.training import TrainConfig, paper_features, train_detectors
from punctures.recorder.conditions import Condition
from punctures.recorder.protocols import LOCALISATION, SEVERITY
from punctures.recorder.rig import EpisodeRequest
from punctures.recorder.sim import SimulatedRig


@pytest.fixture(scope="module")
def data():
    rng = np.random.default_rng(0)
    normal = rng.normal(size=(120, 6))
    odd = rng.normal(loc=3.0, size=(20, 6))
    return normal, odd


def _standardised(train, x):
    scale = train.std(axis=0)
    return (x - train.mean(axis=0)) / np.where(scale > 0, scale, 1)


def test_ocsvm_scores_equal_scikit_learn(data):
    normal, odd = data
    ours = OneClassSVMDetector(nu=0.05).fit(normal)
    ref = OneClassSVM(nu=0.05, gamma="scale").fit(_standardised(normal, normal))
    x = np.vstack([normal, odd])
    np.testing.assert_allclose(
        ours.anomaly_score(x), -ref.score_samples(_standardised(normal, x)), rtol=1e-12
    )
    # its own boundary is scikit-learn's predict
    np.testing.assert_array_equal(
        ours.anomaly_score(x) >= ours.anomaly_threshold(),
        ref.predict(_standardised(normal, x)) == -1,
    )


def test_isolation_forest_scores_equal_scikit_learn(data):
    normal, odd = data
    ours = IsolationForestDetector(n_estimators=100, random_state=3).fit(normal)
    ref = IsolationForest(n_estimators=100, random_state=3).fit(_standardised(normal, normal))
    x = np.vstack([normal, odd])
    np.testing.assert_allclose(
        ours.anomaly_score(x), -ref.score_samples(_standardised(normal, x)), rtol=1e-12
    )
    assert len(ours.estimator_.estimators_) == 100
    default = IsolationForestDetector(random_state=3).fit(normal)  # what training uses
    assert len(default.estimator_.estimators_) == 100  # the paper's 100 learners


def test_autoencoder_trains_to_the_same_weights_twice(data):
    normal, odd = data
    a = AutoencoderDetector(epochs=200, random_state=7).fit(normal)
    b = AutoencoderDetector(epochs=200, random_state=7).fit(normal)
    c = AutoencoderDetector(epochs=200, random_state=8).fit(normal)
    for (ka, va), (_, vb) in zip(
        a.net_.state_dict().items(), b.net_.state_dict().items(), strict=True
    ):
        assert torch.equal(va, vb), ka
    assert not all(
        torch.equal(x, y)
        for x, y in zip(a.net_.state_dict().values(), c.net_.state_dict().values(), strict=True)
    )
    # the score is the torch net's squared reconstruction error in standardised space
    z = torch.from_numpy((odd - a.mean_) / a.scale_)
    with torch.no_grad():
        want = torch.sum((a.net_(z) - z) ** 2, dim=1).numpy()
    np.testing.assert_allclose(a.anomaly_score(odd), want, rtol=1e-10)
    # the reconstruction error separates the odd points
    assert a.anomaly_score(odd).mean() > 5 * a.anomaly_score(normal).mean()


def test_fit_refuses_punctured_episodes(data):
    normal, _ = data
    flags = np.zeros(len(normal), bool)
    flags[3] = True
    for det in (OneClassSVMDetector(), IsolationForestDetector(), AutoencoderDetector(epochs=5)):
        with pytest.raises(ValueError, match="punctured"):
            det.fit(normal, flags)


def test_training_never_shows_a_detector_a_punctured_episode(monkeypatch):
    requests = [
        EpisodeRequest(LOCALISATION, c, Condition()) for c in (1, 2, 3, 4, 5) for _ in range(3)
    ]
    requests += [
        EpisodeRequest(LOCALISATION, c, Condition({c: 1.06}))
        for c in (1, 2, 3, 4, 5)
        for _ in range(2)
    ]
    episodes = from_streams(list(SimulatedRig(seed=2).run_many(requests)))
    punctured_features = paper_features(episodes.subset(episodes.is_punctured), TrainConfig())
    seen: list[np.ndarray] = []
    real = training.make_detector

    def spy(name, seed):
        det = real(name, seed)
        original = det.fit

        def fit(X, punctured=None, **names):
            seen.append(np.asarray(X))
            return original(X, punctured, **names)

        det.fit = fit
        return det

    monkeypatch.setattr(training, "make_detector", spy)
    config = TrainConfig(detectors=("ocsvm", "iforest", "response-ratio"), folds=3)
    trained = train_detectors(episodes, config)
    assert seen and len(trained) == 5  # 2 detectors x 2 selections + response-ratio
    for X in seen:
        assert len(X) <= 15  # at most the working episodes
    for t in trained:
        if t.selection is None:
            continue
        fitted = [X for X in seen if X.shape[1] == len(t.selection.indices)]
        rows = punctured_features[:, list(t.selection.indices)]
        for X in fitted:  # no fitting row equals a punctured episode's features
            assert not any(np.any(np.all(np.isclose(X, r), axis=1)) for r in rows)


def _small_localisation_set():
    requests = [
        EpisodeRequest(LOCALISATION, c, Condition()) for c in (1, 2, 3, 4, 5) for _ in range(3)
    ]
    requests += [EpisodeRequest(LOCALISATION, c, Condition({c: 1.06})) for c in (1, 2, 3)]
    return from_streams(list(SimulatedRig(seed=3).run_many(requests)))


def test_a_detector_reads_the_feature_set_its_class_declares(monkeypatch):
    """Training and evaluation choose a detector's inputs by its class's `feature_set`,
    not by its name: the one-class SVM declared on the response ratios is trained once,
    on the two ratios, without a selection, and gets no batch-relative paper rule."""
    episodes = _small_localisation_set()
    config = TrainConfig(detectors=(DetectorKind.OCSVM, DetectorKind.AUTOENCODER), folds=3)
    monkeypatch.setattr(OneClassSVMDetector, "feature_set", FeatureSet.RESPONSE)
    monkeypatch.setattr(AutoencoderDetector, "feature_set", FeatureSet.RESPONSE)
    trained = train_detectors(episodes, config)
    assert [t.key for t in trained] == ["ocsvm", "autoencoder"]
    for t in trained:
        assert t.feature_set == FeatureSet.RESPONSE and t.selection is None
        assert t.detector.n_features_in_ == 2
    results = evaluate_detectors(trained, {"d": episodes}, config)
    autoencoder_rules = [r.rule for r in results if r.key == "autoencoder"]
    assert autoencoder_rules == [Rule.DEPLOYABLE]  # the batch rule is for the sixty features


def test_training_without_a_deployable_threshold_keeps_the_paper_rule(tmp_path):
    """`deployable=False` skips the out-of-fold fits: the same detectors and paper-rule
    results as a full training, no deployable result, and nothing a diagnosis or a
    models folder could use."""
    from punctures.errors import InvalidInput
    from punctures.pipeline.model_store import ModelSet, save_models

    episodes = _small_localisation_set()
    kinds = (DetectorKind.OCSVM, DetectorKind.IFOREST)
    full = train_detectors(episodes, TrainConfig(detectors=kinds, folds=3))
    light_config = TrainConfig(detectors=kinds, folds=3, deployable=False)
    light = train_detectors(episodes, light_config)
    assert [t.key for t in light] == [t.key for t in full]
    assert all(t.threshold is None for t in light) and all(t.threshold for t in full)
    paper = evaluate_detectors(full, {"d": episodes}, light_config)
    without = evaluate_detectors(light, {"d": episodes}, light_config)
    assert {r.rule for r in without} == {Rule.PAPER}
    for a, b in zip([r for r in paper if r.rule == Rule.PAPER], without, strict=True):
        assert a.key == b.key and np.array_equal(a.scores, b.scores)
        assert np.array_equal(a.predicted, b.predicted)
    with pytest.raises(InvalidInput, match="deployable threshold"):
        save_models(ModelSet(light_config, light, None, {}), tmp_path / "models")
    assert not (tmp_path / "models").exists()
    with pytest.raises(InvalidInput, match="deployable"):
        TrainConfig(deployable="no")  # type: ignore[arg-type]


def test_severity_labels_and_perceptron():
    diameters = (0.0, 0.51, 1.06, 2.0)
    requests = [
        EpisodeRequest(SEVERITY, 3, Condition({3: d}) if d else Condition())
        for d in diameters
        for _ in range(6)
    ]
    eps = from_streams(list(SimulatedRig(seed=3).run_many(requests)))
    t0 = t0_seconds(eps)
    by_d = {d: np.median(t0[eps.diameter_mm == d]) for d in diameters}
    # larger holes empty faster; an intact chamber's t0 is capped at the first deflation
    assert by_d[0.0] > by_d[0.51] > by_d[1.06] > by_d[2.0]
    cap = eps.valves[0].exhaust_open[0] - eps.valves[0].inlet_open[0]
    assert by_d[0.0] == pytest.approx(cap)
    # the formula: log scale, 1 at t_min, 0 at t_max, 0.5 at their geometric mean, clipped
    t_min, t_max = 0.02, 0.2
    got = alpha_from_t0(np.array([t_min, t_max, np.sqrt(t_min * t_max), 0.01, 0.5]), t_min, t_max)
    np.testing.assert_allclose(got, [1.0, 0.0, 0.5, 1.0, 0.0], atol=1e-12)
    # the paper's scale: t_max and t_min from the punctured sizes tried, intact is 0
    model = SeverityModel(n_features=10).fit(paper_features(eps, TrainConfig()), eps)
    assert model.t_max_ == pytest.approx(by_d[0.51]) and model.t_min_ == pytest.approx(by_d[2.0])
    labels = model.labels(eps)
    assert np.all(labels[eps.diameter_mm == 0] == 0)
    assert np.median(labels[eps.diameter_mm == 0.51]) == pytest.approx(0.0, abs=0.05)
    assert np.median(labels[eps.diameter_mm == 2.0]) == pytest.approx(1.0, abs=0.05)
    mid = np.median(labels[eps.diameter_mm == 1.06])
    expected = np.log(by_d[0.51] / by_d[1.06]) / np.log(by_d[0.51] / by_d[2.0])
    assert mid == pytest.approx(expected, abs=0.05) and 0.2 < mid < 0.9
    pred = model.predict(paper_features(eps, TrainConfig()))
    assert np.mean((pred - labels) ** 2) < 0.01
