"""Failure recovery on the simulated rig: each scenario's diagnosis, outcome and limits."""

from __future__ import annotations

import json

import pytest
from recorder_helpers import run_cli
from serial_helpers import in_process
from test_diagnosis import train_small_models

from punctures.apps.recovery import SCENARIOS, RecoveryConfig, RecoveryController
from punctures.errors import InvalidInput
from punctures.pipeline.model_store import load_models
from punctures.recorder import mcap_format as fmt
from punctures.recorder.hold import EventKind
from punctures.recorder.rig import Rig
from punctures.recorder.sim import SimulatedRig

TOLERANCE_N = RecoveryConfig().tolerance_n  # 3 mN, ~7 % of f_ref (0.046 N)


@pytest.fixture(scope="module")
def models(tmp_path_factory):
    return load_models(train_small_models(tmp_path_factory.mktemp("models")))


def _run(models, name, **config):
    rig = SimulatedRig(seed=0)
    return RecoveryController(rig, models, RecoveryConfig(**config)).run(SCENARIOS[name])


@pytest.mark.parametrize("name", ["severe", "two-punctures"])
def test_recoverable_scenarios_settle_on_f_ref(models, name):
    r = _run(models, name)
    holes = set(SCENARIOS[name].punctures)
    assert set(r.diagnosis.punctured) == holes
    assert set(r.diagnosis.excluded) == holes
    assert r.outcome == "recovered"
    assert abs(r.final_force_n - r.f_ref_n) <= TOLERANCE_N
    assert r.max_pressure_kpa < r.config.pressure_limit_kpa
    kept = [t for t in r.final_targets_kpa if t is not None]
    assert len(set(kept)) == 1 and kept[0] > r.nominal_kpa  # raised equally


def test_minor_puncture_is_found_and_kept(models):
    r = _run(models, "minor")
    assert r.diagnosis.punctured == (2,) and r.diagnosis.excluded == ()
    assert r.diagnosis.chambers[1].severity < 0.3
    assert r.outcome == "not-needed"
    assert abs(r.final_force_n - r.f_ref_n) <= TOLERANCE_N


def test_unrecoverable_is_reported_and_stays_under_the_limit(models):
    r = _run(models, "unrecoverable")
    assert {1, 2, 3} <= set(r.diagnosis.punctured)
    assert set(r.diagnosis.excluded) == {1, 2, 3}
    assert r.outcome == "unreachable" and "cannot be reached" in r.message
    assert r.final_force_n < r.f_ref_n - TOLERANCE_N
    limit = r.config.pressure_limit_kpa
    assert all(h.pressure.kpa.max() < limit for h in r.timeline.holds)
    # Declared at the clamp after saturation_s, not by running out of max_recovery_s.
    times = {e.kind: r.timeline.t_s(e.t_ns) for e in r.timeline.events}
    assert times[EventKind.UNREACHABLE] - times[EventKind.RECOVERY] < r.config.max_recovery_s / 2
    clamp = limit - r.config.limit_margin_kpa
    assert [t for t in r.final_targets_kpa if t is not None] == [pytest.approx(clamp)] * 4


def test_bad_input_one_error_valves_closed(models, tmp_path, capsys):
    rig = SimulatedRig(seed=0, force_sensor=False)
    with pytest.raises(InvalidInput, match="tip-force"):
        RecoveryController(rig, models, RecoveryConfig())
    assert not rig.valves_open
    with pytest.raises(InvalidInput, match="below the rig's nominal"):
        RecoveryController(SimulatedRig(seed=0), models, RecoveryConfig(pressure_limit_kpa=15.0))
    with pytest.raises(InvalidInput, match="margin is below the rig's nominal"):  # 21 - 2 < 20
        RecoveryController(SimulatedRig(seed=0), models, RecoveryConfig(pressure_limit_kpa=21.0))
    with pytest.raises(InvalidInput, match="unknown field"):
        RecoveryConfig.from_dict({"f_reference": 1.0})
    folder = tmp_path / "m"
    models_dir = train_small_models(folder)
    code, _, err = run_cli(
        [
            "recover",
            "--scenario",
            "nope",
            "--out",
            str(tmp_path / "o"),
            "--models",
            str(models_dir),
        ],
        capsys,
    )
    assert code == 2 and "severe" in err and "Traceback" not in err
    cfg = tmp_path / "c.yaml"
    cfg.write_text("pressure_limit_kpa: 10\n")
    code, _, err = run_cli(
        [
            "recover",
            "--scenario",
            "severe",
            "--out",
            str(tmp_path / "o2"),
            "--models",
            str(models_dir),
            "--config",
            str(cfg),
        ],
        capsys,
    )
    assert code == 2 and "nominal" in err


def test_cli_writes_mcap_plot_and_summary(tmp_path, capsys, models):
    models_dir = train_small_models(tmp_path / "m")
    out = tmp_path / "run"
    code, stdout, err = run_cli(
        [
            "recover",
            "--scenario",
            "severe",
            "--out",
            str(out),
            "--models",
            str(models_dir),
            "--json",
        ],
        capsys,
    )
    assert code == 0, err
    summary = json.loads((out / "summary.json").read_text())
    assert summary["outcome"] == json.loads(stdout)["outcome"] == "recovered"
    assert (out / "recovery.png").stat().st_size > 10_000
    from mcap.reader import make_reader

    with (out / "recovery.mcap").open("rb") as f:
        topics = {ch.topic for _, ch, _ in make_reader(f).iter_messages()}
    # the holds (setpoints, their samples and valve switchings) and the events, on the
    # topics and schemas of every recording; the sweep's episodes with them
    assert topics == {
        fmt.TOPIC_SETPOINTS,
        fmt.TOPIC_PRESSURE,
        fmt.TOPIC_FORCE,
        fmt.TOPIC_VALVES,
        fmt.TOPIC_EVENTS,
        fmt.TOPIC_EPISODES,
        fmt.TOPIC_IMU,
    }
    assert (out / "sweep-1" / "plan.yaml").exists()


def test_events_have_kinds_in_the_order_of_the_run(models):
    r = _run(models, "severe")
    kinds = [e.kind for e in r.timeline.events]
    assert kinds == [
        EventKind.NORMAL,
        EventKind.FAILURE,
        EventKind.TRIGGER,
        EventKind.DIAGNOSIS,
        EventKind.RECOVERY,
        EventKind.RECOVERED,
    ]
    times = [e.t_ns for e in r.timeline.events]
    assert times == sorted(times) and times[-1] <= r.timeline.holds[-1].end_ns
    minor = _run(models, "minor")
    assert EventKind.ROUTINE_CHECK in {e.kind for e in minor.timeline.events}
    assert EventKind.TRIGGER not in {e.kind for e in minor.timeline.events}


def test_recording_decodes_with_its_own_schemas(tmp_path, capsys, models):
    """recovery.mcap through the `mcap` library and the protobuf schemas in the file
    (no project code), checked against what the controller saw; the project's reader
    and `recordings check` accept it as a recording."""
    from mcap.reader import make_reader
    from mcap_protobuf.decoder import DecoderFactory

    from punctures.apps.recovery_outputs import write_outputs
    from punctures.recorder.session_reader import read_session

    rig = SimulatedRig(seed=0)
    result = RecoveryController(rig, models, RecoveryConfig(), record_dir=tmp_path).run(
        SCENARIOS["two-punctures"]
    )
    paths = write_outputs(result, tmp_path)
    tl = result.timeline
    decoded: dict[str, list] = {}
    with paths["mcap"].open("rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for schema, channel, message, value in reader.iter_decoded_messages():
            assert schema.encoding == "protobuf" and schema.name.startswith("punctures.v1.")
            decoded.setdefault(channel.topic, []).append((message.log_time, value))
        metadata = {m.name: m.metadata for m in reader.iter_metadata()}
    setpoints = decoded[fmt.TOPIC_SETPOINTS]
    assert len(setpoints) == len(tl.holds)
    offset = int(metadata[fmt.METADATA_CLOCK][fmt.CLOCK_OFFSET_KEY])  # log - rig time
    for (t, sp), h in zip(setpoints, tl.holds, strict=True):
        assert t - offset == sp.start_ns == h.start_ns and sp.end_ns == h.end_ns
        assert list(sp.vented) == [x is None for x in h.targets_kpa]
        assert list(sp.target_kpa) == [0.0 if x is None else x for x in h.targets_kpa]
    events = decoded[fmt.TOPIC_EVENTS]
    assert [(t - offset, v.kind, v.text) for t, v in events] == [
        (e.t_ns, int(e.kind), e.text) for e in tl.events
    ]
    assert EventKind.RECOVERED in [EventKind(v.kind) for _, v in events]
    # every hold's samples and the sweep's, once each
    sweep = [s for _, s in tl.sweep_episodes]
    assert len(decoded[fmt.TOPIC_PRESSURE]) == sum(len(h.pressure) for h in tl.holds) + sum(
        len(s.pressure) for s in sweep
    )
    assert len(decoded[fmt.TOPIC_FORCE]) == sum(len(h.force) for h in tl.holds) + sum(
        len(s.force) for s in sweep
    )
    first = tl.holds[0].pressure
    t, p = decoded[fmt.TOPIC_PRESSURE][0]
    assert t - offset == first.t_ns[0] and list(p.counts) == first.counts[0].tolist()
    assert (p.counts[0] - p.offset_counts) * p.scale_kpa == pytest.approx(first.kpa[0, 0])
    # the project's reader: the sweep's episodes complete, the summary in the metadata
    s = read_session(paths["mcap"])
    assert [e.labels["chamber"] for e in s.episodes if e.complete] == list(range(1, 8))
    assert s.session["campaign"] == "recovery-two-punctures"
    meta = json.loads(metadata["punctures.recovery"]["summary_json"])
    on_disk = json.loads(paths["summary"].read_text())
    assert meta == {k: v for k, v in on_disk.items() if k != "files"}
    assert [e["kind"] for e in on_disk["events"]] == [e.kind.name.lower() for e in tl.events]
    code, out, err = run_cli(["recordings", "check", str(paths["mcap"]), "--json"], capsys)
    assert code == 0, out + err


def test_rig_clock_is_part_of_the_rig_interface():
    """Recovery places its events on `Rig.now_ns`, which every rig must define."""
    assert "now_ns" in Rig.__abstractmethods__
    rig = SimulatedRig(seed=0)
    assert rig.now_ns() == 0
    h = rig.hold((20.0,) * 7, 0.05)
    assert rig.now_ns() == h.end_ns > h.start_ns == 0


def test_serial_rig_clock_follows_its_episodes():
    from punctures.recorder.protocols import LOCALISATION
    from punctures.recorder.rigs import open_rig
    from punctures.recorder.serial.emulator import Emulator

    with Emulator(seed=0) as emu, open_rig(in_process(emu.spec), seed=0) as rig:
        before = rig.now_ns()
        rig.pre_inflate()
        stream = rig.run(LOCALISATION, 1)
        after = rig.now_ns()
    assert before <= stream.start_ns < stream.end_ns <= after + 20_000_000  # the fit's error
