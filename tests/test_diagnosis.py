"""The online diagnosis: a seven-chamber sweep names the punctured chambers and decides."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))
from recorder_helpers import run_cli

from punctures.apps.diagnosis import diagnose
from punctures.errors import InvalidInput
from punctures.pipeline.episodes import from_streams
from punctures.pipeline.model_store import ModelSet, load_models, save_models
from punctures.pipeline.severity import SeverityModel
from punctures.pipeline.training import TrainConfig, paper_features, train_detectors
from punctures.recorder.conditions import Condition
from punctures.recorder.protocols import LOCALISATION, SEVERITY
from punctures.recorder.rig import EpisodeRequest
from punctures.recorder.session_reader import read_session
from punctures.recorder.sim import SimulatedRig


def train_small_models(folder: Path, imu_rate_hz: float = 1000.0) -> Path:
    """Response-ratio detector and severity model from a few simulated episodes, saved
    and loaded through the real model store."""
    rig = SimulatedRig(seed=11)
    reqs = [EpisodeRequest(LOCALISATION, c, Condition()) for c in range(1, 8) for _ in range(4)]
    reqs += [EpisodeRequest(LOCALISATION, c, Condition(contact=True)) for c in range(1, 8)]
    reqs += [EpisodeRequest(LOCALISATION, c, Condition({c: 1.06})) for c in range(1, 8)]
    eps = from_streams(list(rig.run_many(reqs)))
    config = TrainConfig(detectors=("response-ratio",), selections=("ttest",), folds=3)
    detectors = train_detectors(eps, config)
    sev_reqs = [
        EpisodeRequest(SEVERITY, 3, Condition({3: d}) if d else Condition())
        for d in (0.0, 0.51, 1.06, 2.0)
        for _ in range(3)
    ]
    sev = from_streams(list(rig.run_many(sev_reqs)))
    severity = SeverityModel(n_features=10).fit(paper_features(sev, config), sev)
    save_models(ModelSet(config, detectors, severity, {"imu_rate_hz": imu_rate_hz}), folder)
    return folder


@pytest.fixture(scope="module")
def models_dir(tmp_path_factory) -> Path:
    return train_small_models(tmp_path_factory.mktemp("models"))


def test_sweep_names_the_punctured_chambers_and_decides(models_dir, tmp_path, capsys):
    models = load_models(models_dir)
    condition = Condition({3: 2.0, 5: 0.3}, contact=True)
    rig = SimulatedRig(seed=0)
    result, streams = diagnose(rig, models, condition=condition, record_to=tmp_path / "sweep")
    assert len(streams) == 7 and [s.chamber for s in streams] == list(range(1, 8))
    assert set(result.punctured) == {3, 5}
    by = {c.chamber: c for c in result.chambers}
    assert by[3].decision == "exclude" and by[3].severity > 0.9  # 2.00 mm: alpha ~1
    assert by[5].decision == "keep" and by[5].severity < 0.3  # 0.30 mm: alpha 0
    assert all((c.score >= c.threshold) == c.punctured for c in result.chambers)
    assert result.perturbation_s == pytest.approx(7 * 0.54)
    # recorded like any campaign: `recordings check` finds seven complete episodes
    code, out, _ = run_cli(["recordings", "check", str(tmp_path / "sweep"), "--json"], capsys)
    assert code == 0, out
    report = json.loads(out)
    assert report["campaign"]["complete"] == report["campaign"]["planned"] == 7
    sweep = [
        e
        for f in sorted((tmp_path / "sweep").glob("session-*.mcap"))
        for e in read_session(f).episodes
    ]
    assert [e.labels["chamber"] for e in sweep] == list(range(1, 8))
    assert {e.labels["chamber"]: e.labels["puncture_diameter_mm"] for e in sweep}[3] == 2.0


def test_cli_json_and_bad_models(models_dir, tmp_path, capsys):
    code, out, err = run_cli(
        ["diagnose", "--rig", "sim", "--models", str(models_dir), "--puncture", "6:1.06", "--json"],
        capsys,
    )
    assert code == 0, err
    data = json.loads(out)
    assert data["punctured"] == [6] and data["excluded"] == [6]
    # another feature set: refused with one line, exit 2
    other = tmp_path / "other"
    train_small_models(other)
    manifest = json.loads((other / "manifest.json").read_text())
    manifest["feature_names"] = manifest["feature_names"][:-1]
    (other / "manifest.json").write_text(json.dumps(manifest))
    code, _, err = run_cli(["diagnose", "--models", str(other)], capsys)
    assert code == 2 and "feature set" in err and "Traceback" not in err
    # another rig description (IMU rate)
    slow = train_small_models(tmp_path / "slow", imu_rate_hz=500.0)
    code, _, err = run_cli(["diagnose", "--models", str(slow)], capsys)
    assert code == 2 and "500 Hz" in err
    code, _, err = run_cli(["diagnose", "--models", str(models_dir), "--detector", "nope"], capsys)
    assert code == 2 and "response-ratio" in err


def test_models_for_another_rig_are_refused_before_any_valve_moves(models_dir):
    models = load_models(models_dir)
    models.dataset["imu_rate_hz"] = 250.0
    rig = SimulatedRig(seed=0)
    with pytest.raises(InvalidInput, match="250 Hz"):
        diagnose(rig, models)
    assert rig.next_episode == 0 and not rig.valves_open


def test_sweep_over_the_serial_link_finds_the_emulated_puncture(models_dir, tmp_path, capsys):
    """The real serial rig code and protocol, the firmware's host build behind a
    pseudo-terminal; `--puncture` is the operator's declaration, which the emulator applies."""
    from punctures.recorder.serial.emulator import Emulator

    with Emulator(seed=0) as emu:
        code, out, err = run_cli(
            [
                *("diagnose", "--rig", emu.spec, "--models", str(models_dir)),
                *("--puncture", "3:2.0", "--json", "--out", str(tmp_path / "sweep")),
            ],
            capsys,
        )
        assert code == 0, err
        assert sum(emu.valve_states().values()) == 0  # every valve closed afterwards
    data = json.loads(out)
    assert 3 in data["punctured"] and 3 in data["excluded"]
    by = {c["chamber"]: c for c in data["chambers"]}
    assert by[3]["severity"] > 0.9  # 2.00 mm, from the pressure the firmware streamed
    sweep = [
        e for f in sorted((tmp_path / "sweep").glob("*.mcap")) for e in read_session(f).episodes
    ]
    assert [e.labels["chamber"] for e in sweep] == list(range(1, 8))
    assert all(e.labels["failed_chambers"] == [3] for e in sweep)  # the declared condition
