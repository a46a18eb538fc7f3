"""The online diagnosis: a seven-chamber sweep names the punctured chambers and decides."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from recorder_helpers import run_cli
from serial_helpers import in_process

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
    # A free tip: a 2 mm hole in contact scores at the threshold (docs/pipeline.md,
    # "Response ratio": a chamber that hardly fills through its channel gives no
    # inflation response for the ratio to compare with).
    condition = Condition({3: 2.0, 5: 0.3})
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
                *("diagnose", "--rig", in_process(emu.spec), "--models", str(models_dir)),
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


def _messages(path: Path) -> list[tuple[str, int, bytes]]:
    from mcap.reader import make_reader

    with path.open("rb") as f:
        return [(c.topic, m.log_time, m.data) for _, c, m in make_reader(f).iter_messages()]


def test_recorded_sweep_decodes_with_its_own_schemas(models_dir, tmp_path):
    """The sweep's session through the `mcap` library and the protobuf schemas in the
    file, like any recording: seven labelled episodes, every sample of the streams."""
    from mcap.reader import make_reader
    from mcap_protobuf.decoder import DecoderFactory

    condition = Condition({4: 2.0}, contact=True)
    _, streams = diagnose(
        SimulatedRig(seed=0), load_models(models_dir), condition=condition, record_to=tmp_path / "s"
    )
    topics: dict[str, list] = {}
    with (tmp_path / "s" / "session-0001.mcap").open("rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for schema, channel, _, value in reader.iter_decoded_messages():
            assert schema.encoding == "protobuf" and schema.name.startswith("punctures.v1.")
            topics.setdefault(channel.topic, []).append(value)
    ends = [b for b in topics["/episodes"] if b.boundary == 2]  # BOUNDARY_END
    assert [b.chamber for b in ends] == list(range(1, 8))
    assert all(list(b.failed_chambers) == [4] and b.contact for b in ends)
    assert [b.imu_samples for b in ends] == [len(s.imu) for s in streams]
    assert len(topics["/imu"]) == sum(len(s.imu) for s in streams)
    assert len(topics["/pressure"]) == sum(len(s.pressure) for s in streams)
    assert len(topics["/tip_force"]) == sum(len(s.force) for s in streams)
    imu = topics["/imu"][0]
    assert (imu.accel_x, imu.gyro_z) == tuple(
        int(x) for x in (streams[0].imu.accel_counts[0, 0], streams[0].imu.gyro_counts[0, 2])
    )


def test_sweep_folder_is_what_punctures_record_writes(models_dir, tmp_path, capsys, monkeypatch):
    """One way to write a campaign: recording the sweep's plan with `punctures record`
    gives the same plan, manifest and messages as the recorded sweep. Both are given one
    creation time: log times are rig times plus it, and two runs a second apart differ."""
    from punctures.apps.diagnosis import sweep_plan, sweep_protocol

    monkeypatch.setenv("SOURCE_DATE_EPOCH", "1767268800")

    condition = Condition({2: 1.06})
    rig = SimulatedRig(seed=5)
    diagnose(
        rig, load_models(models_dir), condition=condition, record_to=tmp_path / "sweep", seed=5
    )
    plan = sweep_plan(condition, sweep_protocol(rig.describe()), range(1, 8))
    (tmp_path / "plan.yaml").write_text(plan.to_yaml())
    code, _, err = run_cli(
        ["record", str(tmp_path / "plan.yaml"), "--out", str(tmp_path / "rec"), "--seed", "5"],
        capsys,
    )
    assert code == 0, err
    for name in ("plan.yaml", "campaign.yaml"):
        assert (tmp_path / "sweep" / name).read_bytes() == (tmp_path / "rec" / name).read_bytes()
    swept = _messages(tmp_path / "sweep" / "session-0001.mcap")
    recorded = _messages(tmp_path / "rec" / "session-0001.mcap")
    assert len(swept) > 7 * 1000 and swept == recorded
    ours = read_session(tmp_path / "sweep" / "session-0001.mcap").session
    theirs = read_session(tmp_path / "rec" / "session-0001.mcap").session
    assert {k: v for k, v in ours.items() if k != "created_utc"} == {
        k: v for k, v in theirs.items() if k != "created_utc"
    }
