"""Failure recovery on the simulated rig: each scenario's diagnosis, outcome and limits."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))
from recorder_helpers import run_cli
from test_diagnosis import train_small_models

from punctures.apps.recovery import SCENARIOS, RecoveryConfig, RecoveryController
from punctures.errors import InvalidInput
from punctures.pipeline.model_store import load_models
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
    times = {text.split(":")[0]: t for t, text in r.timeline.events}
    assert times["unreachable"] - times["recovery"] < r.config.max_recovery_s / 2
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
    assert topics == {"/recovery/hold", "/recovery/events"}
    assert (out / "sweep-1" / "plan.yaml").exists()
