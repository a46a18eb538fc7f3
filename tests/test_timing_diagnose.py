"""`diagnose --protocol fast`: the sweep-timing study's protocol, with models of its timing."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest
from recorder_helpers import run_cli

from punctures.apps.benchmark.timing import Timing, preparation
from punctures.apps.diagnosis import diagnose
from punctures.errors import InvalidInput
from punctures.pipeline.episodes import from_streams
from punctures.pipeline.model_store import ModelSet, load_models, save_models
from punctures.pipeline.severity import SeverityModel
from punctures.pipeline.training import TrainConfig, paper_features, train_detectors
from punctures.recorder.conditions import Condition
from punctures.recorder.protocols import FAST, LOCALISATION, SEVERITY, get_protocol
from punctures.recorder.rig import EpisodeRequest
from punctures.recorder.sim import SimulatedRig


def _models(folder: Path, protocol, protocols: list[str] | None) -> Path:
    """A response-ratio detector on `protocol`'s working episodes and a severity model,
    through the model store; `protocols` is what the manifest says it was trained on."""
    rig = SimulatedRig(seed=4)
    reqs = [EpisodeRequest(protocol, c, Condition()) for c in range(1, 8) for _ in range(3)]
    reqs += [EpisodeRequest(protocol, c, Condition({c: 1.06})) for c in range(1, 8)]
    config = TrainConfig(
        preparation=preparation(protocol),  # the segment ends with the recorded tail
        detectors=("response-ratio",),
        selections=("ttest",),
        folds=3,
    )
    detectors = train_detectors(from_streams(list(rig.run_many(reqs))), config)
    sev_reqs = [
        EpisodeRequest(SEVERITY, 3, Condition({3: d}) if d else Condition())
        for d in (0.0, 0.51, 1.06, 2.0)
        for _ in range(2)
    ]
    sev = from_streams(list(rig.run_many(sev_reqs)))
    severity = SeverityModel(n_features=10).fit(paper_features(sev, config), sev)
    info: dict = {"imu_rate_hz": 1000.0}
    if protocols is not None:
        info["protocols"] = protocols
    save_models(ModelSet(config, detectors, severity, info), folder)
    return folder


def test_fast_is_the_study_timing_it_names() -> None:
    assert get_protocol("fast") is FAST
    study = Timing(20.0, 200.0, 200.0, 100.0).protocol()
    assert dataclasses.replace(study, name="fast") == FAST
    assert FAST.sweep_s(7) == pytest.approx(3.18)


def test_fast_sweep_with_models_of_its_timing(tmp_path: Path) -> None:
    models = load_models(_models(tmp_path / "m", FAST, ["fast"]))
    result, streams = diagnose(SimulatedRig(seed=9), models, protocol=FAST)
    assert [s.protocol.name for s in streams] == ["fast"] * 7
    assert [s.chamber for s in streams] == list(range(1, 8))
    assert result.protocol == "fast"
    assert result.sweep_s == pytest.approx(3.18)
    assert result.to_dict()["sweep_s"] == pytest.approx(3.18)
    assert result.perturbation_s == pytest.approx(7 * 0.240)


def test_protocol_the_models_were_not_trained_on_is_refused(tmp_path: Path, capsys) -> None:
    old = _models(tmp_path / "old", LOCALISATION, None)  # before protocols were recorded
    code, _, err = run_cli(["diagnose", "--models", str(old), "--protocol", "fast"], capsys)
    assert code == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "--protocol" in lines[0] and "localisation" in lines[0], err
    with pytest.raises(InvalidInput, match="tail_ms 100 ms is shorter than the 300 ms"):
        short = dataclasses.replace(LOCALISATION, tail_ms=100.0)
        diagnose(SimulatedRig(seed=1), load_models(old), protocol=short)
    grouped = dataclasses.replace(LOCALISATION, groups=((1, 4, 7),))
    with pytest.raises(InvalidInput, match="which group"):
        diagnose(SimulatedRig(seed=1), load_models(old), protocol=grouped)
    code, _, err = run_cli(["diagnose", "--models", str(old), "--protocol", "fastest"], capsys)
    assert code == 2 and "neither a built-in" in err, err
