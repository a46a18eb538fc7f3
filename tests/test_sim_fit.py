"""`punctures sim fit`: a rig profile fitted to recordings recovers the rig that made them.

A hidden rig (its profile moves every identifiable quantity 20-50 % from the default, and
some that are not identifiable, which the fit must absorb as documented) records a small
calibration campaign; the fit sees the recordings only. Tolerances are stated with each
check; the standard errors the fit reports are far smaller, the tolerances cover what
the documented simplifications leave (one stiffness for all segments, the capacity the
orifices absorb, the IMU's sensitivity errors).
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
from recorder_helpers import cli_output, write_plan

from punctures.recorder.sim.fit import solver
from punctures.recorder.sim.fit.model import nominal_spec
from punctures.recorder.sim.params import SimParams
from punctures.recorder.sim.profiles import RigProfile, load_profile, save_profile
from punctures.recorder.sim.unit_spec import RigUnitSpec

CHAMBERS = (2, 4, 6)
REPETITIONS = 8
P_NOMINAL_PA = 20e3
P_ATM = 101_325.0

# The hidden rig's episode-to-episode variation, 20-50 % from the defaults (the pump's
# pulsation, which a fit does not estimate, stays at its default).
HIDDEN_VARIATION = {
    "valve_open_jitter_ms": 0.45,
    "valve_close_jitter_ms": 0.3,
    "temperature_episode_std_k": 0.3,
    "residual_tip_mm": 0.014,
    "supply_std_kpa": 2.6,
    "pressure_episode_std_kpa": 0.8,
    "pressure_chamber_std_kpa": 0.21,
}
# What a calibration of 24 episodes determines: the pre-inflation spreads, the valves'
# opening jitter, the residual motion (and the sensor noises).
DETERMINED = {
    "variation.pressure_episode_std_kpa",
    "variation.pressure_chamber_std_kpa",
    "variation.valve_open_jitter_ms",
    "variation.residual_tip_mm",
}

PLAN = """\
name: calibration-small
protocol: {{base: localisation, name: calibration, record_pressure: true}}
blocks:
  - name: intact
    condition: {{punctures: {{}}, contact: false}}
    chambers: [{chambers}]
    repetitions: {repetitions}
"""


def small_plan(tmp: Path, repetitions: int = REPETITIONS, protocol: str = "") -> Path:
    text = PLAN.format(chambers=", ".join(map(str, CHAMBERS)), repetitions=repetitions)
    if protocol:
        text = text.replace(
            "{base: localisation, name: calibration, record_pressure: true}", protocol
        )
    return write_plan(tmp, text, f"plan-{repetitions}-{len(protocol)}.yaml")


def hidden_profile() -> RigProfile:
    """Every identifiable quantity 20-50 % from the default (per chamber in a pattern),
    the capacity moved too (the orifices must absorb it), a real IMU part."""
    d = SimParams()
    params = dataclasses.replace(
        d,
        mechanics=dataclasses.replace(d.mechanics, damping_s=d.mechanics.damping_s * 1.4),
        variation=dataclasses.replace(d.variation, **HIDDEN_VARIATION),
        imu_noise=dataclasses.replace(
            d.imu_noise, accel_noise_ug_per_rthz=520.0, gyro_noise_dps_per_rthz=0.0065
        ),
        pressure_sensor=dataclasses.replace(d.pressure_sensor, noise_kpa=0.11),
    )
    up = [1.2, 1.5, 1.3, 1.45, 1.25, 1.35, 1.4]
    down = [0.8, 0.5, 0.7, 0.55, 0.75, 0.65, 0.6]
    nominal = nominal_spec(d, 7)
    chambers = tuple(
        dataclasses.replace(
            c,
            volume_ml=c.volume_ml * 1.3,
            compliance_ml_per_kpa=c.compliance_ml_per_kpa * 0.75,
            moment_nm_per_kpa=c.moment_nm_per_kpa * (up if i % 2 else down)[i],
            stiffness_nm_per_rad=c.stiffness_nm_per_rad * (1.25 + 0.02 * (i % 4)),
            inlet_cda_mm2=c.inlet_cda_mm2 * (down if i % 2 else up)[i],
            exhaust_cda_mm2=c.exhaust_cda_mm2 * (up if i % 3 else down)[i],
            inlet_open_delay_ms=c.inlet_open_delay_ms * up[i],
            inlet_close_delay_ms=c.inlet_close_delay_ms * down[i],
            exhaust_open_delay_ms=c.exhaust_open_delay_ms * down[(i + 3) % 7] * 1.3,
            exhaust_close_delay_ms=c.exhaust_close_delay_ms * up[(i + 2) % 7],
        )
        for i, c in enumerate(nominal.chambers)
    )
    imu = dataclasses.replace(
        nominal.imu,
        accel_offset_mg=(30.0, -25.0, 40.0),
        gyro_offset_dps=(1.5, -2.0, 1.0),
        mounting_deg=(1.5, -1.0, 2.0),
        accel_sensitivity=((1.01, 0.004, -0.003), (0.005, 0.99, 0.002), (-0.004, 0.003, 1.008)),
        gyro_sensitivity=((0.992, -0.004, 0.003), (0.002, 1.01, -0.005), (0.004, 0.006, 0.995)),
    )
    return RigProfile(name="hidden", params=params, unit=RigUnitSpec(chambers, imu))


def record(tmp: Path, plan: Path, profile: Path, name: str, seed: int = 5) -> Path:
    out = tmp / name
    code, _, err = cli_output(
        [
            "record",
            str(plan),
            "--rig",
            f"sim:profile={profile}",
            "--out",
            str(out),
            "--seed",
            str(seed),
        ]
    )
    assert code == 0, err
    return out


@pytest.fixture(scope="module")
def fitted(tmp_path_factory: pytest.TempPathFactory) -> dict:
    tmp = tmp_path_factory.mktemp("simfit")
    hidden = save_profile(hidden_profile(), tmp / "hidden.yaml")
    recordings = record(tmp, small_plan(tmp), tmp / "hidden.yaml", "recordings")
    out = tmp / "fitted.yaml"
    code, stdout, err = cli_output(["sim", "fit", str(recordings), "--out", str(out), "--json"])
    assert code == 0, err
    return {
        "tmp": tmp,
        "hidden": hidden,
        "profile": load_profile(out),
        "summary": json.loads(stdout),
        "recordings": recordings,
        "log": err,
    }


def _capacity(c: object) -> float:
    """A chamber's gas capacity d(pV)/dp at the nominal pressure, mL."""
    p = P_ATM + P_NOMINAL_PA
    return c.volume_ml + c.compliance_ml_per_kpa * 1e-3 * (2 * p - P_ATM)  # type: ignore[attr-defined]


def test_fit_recovers_every_identifiable_quantity(fitted: dict) -> None:
    hidden, got = fitted["hidden"], fitted["profile"]
    assert got.unit is not None and hidden.unit is not None
    true_c, fit_c = hidden.unit.chambers, got.unit.chambers
    mean_k = np.mean([true_c[c - 1].stiffness_nm_per_rad for c in range(1, 8)])
    # one stiffness for the chain: within 5 % of the hidden segments' mean
    assert fit_c[0].stiffness_nm_per_rad == pytest.approx(mean_k, rel=0.05)
    for c in CHAMBERS:
        t, f = true_c[c - 1], fit_c[c - 1]
        # the moment over the stiffness (the step a kPa bends the chain by): 5 %
        assert f.moment_nm_per_kpa / f.stiffness_nm_per_rad == pytest.approx(
            t.moment_nm_per_kpa / t.stiffness_nm_per_rad, rel=0.05
        ), c
        # orifice over capacity (what the pressure sees): 15 %. Through the internal
        # channel the pressure's shape also sees the capacity (fitted as the compliance),
        # which eight repetitions pin down to about 10 % (chamber 4's exhaust: 11 %; all
        # seven chambers of the full calibration plan: within 8 %, docs/simulator.md)
        for valve in ("inlet_cda_mm2", "exhaust_cda_mm2"):
            assert getattr(f, valve) / _capacity(f) == pytest.approx(
                getattr(t, valve) / _capacity(t), rel=0.15
            ), (c, valve)
        # the valves' delays: 1 ms
        for delay in (
            "inlet_open_delay_ms",
            "inlet_close_delay_ms",
            "exhaust_open_delay_ms",
            "exhaust_close_delay_ms",
        ):
            assert getattr(f, delay) == pytest.approx(getattr(t, delay), abs=1.0), (c, delay)
    # chambers without recordings keep the design values (but the chain's one stiffness)
    design = nominal_spec(SimParams(), 7).chambers[0]
    assert dataclasses.replace(fit_c[0], stiffness_nm_per_rad=design.stiffness_nm_per_rad) == design
    assert got.params.mechanics.damping_s == pytest.approx(
        hidden.params.mechanics.damping_s, rel=0.10
    )
    # the IMU part: offsets of the gyro (0.15 deg/s) and how bending leaks into the other
    # axes (the product of mounting and sensitivity, which is what an IMU shows)
    t_imu, f_imu = hidden.unit.rig_unit().imu, got.unit.rig_unit().imu
    assert np.allclose(np.rad2deg(f_imu.gyro_bias), np.rad2deg(t_imu.gyro_bias), atol=0.15)
    for (i, j), tol in (((0, 1), 0.003), ((2, 1), 0.003)):
        assert f_imu.gyro_matrix[i, j] == pytest.approx(t_imu.gyro_matrix[i, j], abs=tol)
    for (i, j), tol in (((1, 0), 0.015), ((2, 0), 0.015)):
        assert f_imu.accel_matrix[i, j] == pytest.approx(t_imu.accel_matrix[i, j], abs=tol)


def test_fit_estimates_the_spread_and_the_noise(fitted: dict) -> None:
    hidden, got, summary = fitted["hidden"], fitted["profile"], fitted["summary"]

    def value(p: RigProfile, key: str) -> float:
        group, name = key.split(".")
        return float(getattr(getattr(p.params, group), name))

    # sensor noise: 10 %
    for key in (
        "imu_noise.accel_noise_ug_per_rthz",
        "imu_noise.gyro_noise_dps_per_rthz",
        "pressure_sensor.noise_kpa",
    ):
        assert value(got, key) == pytest.approx(value(hidden, key), rel=0.10), key
    kept, determined = set(summary["spread_kept"]), set(summary["spread"])
    assert determined >= DETERMINED
    # a spread from 24 episodes is itself uncertain (their draws' own spread scatters by
    # some 15 %): within 35 % or three of the fit's bootstrap standard errors
    errors = summary["spread_standard_error"]
    for key in determined:
        tolerance = max(0.35 * value(hidden, key), 3 * errors[key])
        assert value(got, key) == pytest.approx(value(hidden, key), abs=tolerance), key
    # the supply's spread changes a pulse's air mass as the valves' jitter does: not
    # estimated, and neither is what the recordings do not determine; kept, and said so
    assert "variation.supply_std_kpa" in kept
    for key in kept:
        assert value(got, key) == value(load_profile("uncalibrated"), key)
        assert f"  {key}: " in got.provenance.log and "the base's value kept" in got.provenance.log


def test_fitted_traces_match_the_recordings_within_the_noise_floor(fitted: dict) -> None:
    summary = fitted["summary"]
    # residuals in standard errors of the recorded means: 1 is the floor
    assert summary["residual_rms"] < 1.3
    noise_density = fitted["hidden"].params.imu_noise
    for axis, (rms, floor) in enumerate(zip(summary["imu_rms"], summary["imu_floor"], strict=True)):
        assert rms < 1.5 * floor, axis
    # the floor is the recordings' own: white IMU noise (as filtered) and the episodes'
    # variation over the square root of the repetitions. On the axes the bending does not
    # move (accelerometer y, gyro x and z) it is the IMU noise alone: there the residuals
    # are at the hidden part's white noise, 400-520 ug/sqrt(Hz) through a 94 Hz low-pass
    accel_noise = noise_density.accel_noise_ug_per_rthz * 1e-6 * 9.80665 * np.sqrt(94 * 1.11)
    assert summary["imu_rms"][1] == pytest.approx(accel_noise / np.sqrt(REPETITIONS), rel=0.15)
    for axis in (1, 3, 5):
        assert summary["imu_rms"][axis] < 1.2 * summary["imu_noise_floor"][axis], axis
    # and a campaign recorded on the fitted profile repeats the recorded means
    tmp = fitted["tmp"]
    again = record(tmp, small_plan(tmp), tmp / "fitted.yaml", "again", seed=11)
    from punctures.recorder.sim.fit.recordings import read_recordings

    a, b = read_recordings([fitted["recordings"]]), read_recordings([again])
    for c in CHAMBERS:
        diff = a.imu_si[a.chamber == c].mean(axis=0) - b.imu_si[b.chamber == c].mean(axis=0)
        diff -= diff[:150].mean(axis=0)  # drift and the pre-inflation move the offsets
        rms = np.sqrt(np.mean(diff**2, axis=0))
        assert np.all(rms < 2.0 * np.sqrt(2) * np.array(summary["imu_floor"])), (c, rms)


def test_provenance_says_what_was_fitted_and_what_was_kept(fitted: dict) -> None:
    prov = fitted["profile"].provenance
    assert prov.method == "sim fit" and prov.seed == 0
    assert prov.targets["chambers"] == list(CHAMBERS) and prov.targets["pressure"] is True
    assert len(prov.recordings) == 1
    for text in (
        "moment_nm_per_kpa",
        "compliance_ml_per_kpa",
        "chamber volume",
        "internal channels and lines",
        "segment and tip masses",
    ):
        assert text in prov.log
    history = [float(v) for v in prov.log.splitlines()[0].split("objective ")[1].split(" -> ")]
    assert history[-1] < 0.01 * history[0]  # the objective fell


def test_without_pressure_the_fit_keeps_what_only_pressure_identifies(
    fitted: dict, tmp_path: Path
) -> None:
    plan = write_plan(
        tmp_path,
        "name: imu-only\nprotocol: localisation\nblocks:\n  - name: intact\n"
        "    condition: {punctures: {}, contact: false}\n    chambers: [3]\n    repetitions: 5\n",
    )
    recordings = record(tmp_path, plan, fitted["tmp"] / "hidden.yaml", "imu-only")
    out = tmp_path / "imu-only.yaml"
    code, stdout, err = cli_output(["sim", "fit", str(recordings), "--out", str(out), "--json"])
    assert code == 0, err
    summary, got = json.loads(stdout), load_profile(out)
    assert summary["pressure"] is False and summary["pressure_rms_kpa"] is None
    assert summary["residual_rms"] < 1.3
    assert got.unit is not None and fitted["hidden"].unit is not None
    design, fit, true = (
        nominal_spec(SimParams(), 7).chambers[2],
        got.unit.chambers[2],
        fitted["hidden"].unit.chambers[2],
    )
    for kept in (
        "inlet_cda_mm2",
        "inlet_close_delay_ms",
        "exhaust_close_delay_ms",
        "compliance_ml_per_kpa",
    ):
        assert getattr(fit, kept) == getattr(design, kept), kept
    # the IMU sees a short pulse's middle, not its edges: the opening delay absorbs the
    # closing delay's error, and their mean is recovered (1 ms)
    for valve in ("inlet", "exhaust"):
        mid = [
            (getattr(c, f"{valve}_open_delay_ms") + getattr(c, f"{valve}_close_delay_ms")) / 2
            for c in (fit, true)
        ]
        assert mid[0] == pytest.approx(mid[1], abs=1.0), valve
    assert "inlet orifice, closing delays" in got.provenance.log
    assert "chamber compliance" in got.provenance.log
    assert got.params.pressure_sensor.noise_kpa == SimParams().pressure_sensor.noise_kpa


# -- bad input: one line, exit 2, nothing written ------------------------------------


def _refused(args: list[str], out: Path, *words: str) -> None:
    code, _, err = cli_output(["sim", "fit", *args, "--out", str(out)])
    assert code == 2, err
    assert err.startswith("error: ") and err.count("\n") == 1, err
    for word in words:
        assert word in err, err
    assert not out.exists()


def test_recordings_of_another_protocol_are_refused(fitted: dict, tmp_path: Path) -> None:
    other = record(
        tmp_path,
        small_plan(tmp_path, 4, protocol="localisation"),
        fitted["tmp"] / "hidden.yaml",
        "o",
    )
    _refused([str(fitted["recordings"]), str(other)], tmp_path / "p.yaml", "another protocol")


def test_recordings_at_another_imu_rate_are_refused(fitted: dict, tmp_path: Path) -> None:
    from punctures.recorder.campaign_recorder import record_episodes
    from punctures.recorder.plans import load_plan
    from punctures.recorder.rig import EpisodeRequest, ImuConfig
    from punctures.recorder.sim import SimulatedRig

    plan = load_plan(small_plan(tmp_path, 4))
    rig = SimulatedRig(3, imu=ImuConfig(rate_hz=500.0))
    eps = plan.episodes()
    streams = list(rig.run_many([EpisodeRequest(e.protocol, e.chamber, e.condition) for e in eps]))
    record_episodes(tmp_path / "slow", plan, streams, rig.describe(), seed=3)
    _refused(
        [str(fitted["recordings"]), str(tmp_path / "slow")], tmp_path / "p.yaml", "IMU", "500 Hz"
    )


def test_too_few_repetitions_are_refused(fitted: dict, tmp_path: Path) -> None:
    few = record(tmp_path, small_plan(tmp_path, 3), fitted["tmp"] / "hidden.yaml", "few")
    _refused([str(few)], tmp_path / "p.yaml", "too few repetitions", "chamber 2: 3")


def test_missing_or_unreadable_recordings_are_refused(tmp_path: Path) -> None:
    _refused([str(tmp_path / "nowhere")], tmp_path / "p.yaml", "no such file or folder")
    junk = tmp_path / "session-0001.mcap"
    junk.write_bytes(b"not an mcap file at all")
    _refused([str(junk)], tmp_path / "p.yaml", str(junk))
    (tmp_path / "empty").mkdir()
    _refused([str(tmp_path / "empty")], tmp_path / "p.yaml", "no session files")


def test_an_out_file_that_cannot_be_written_is_refused_first(tmp_path: Path) -> None:
    _refused([str(tmp_path)], tmp_path / "missing" / "p.yaml", "is not a folder")
    _refused([str(tmp_path)], tmp_path / "p.txt", "is not a .yaml file")


def test_an_existing_profile_is_not_replaced(fitted: dict, tmp_path: Path) -> None:
    out = tmp_path / "p.yaml"
    out.write_text("mine\n")
    code, _, err = cli_output(["sim", "fit", str(fitted["recordings"]), "--out", str(out)])
    assert code == 2 and "already exists" in err
    assert out.read_text() == "mine\n"


def test_a_fit_that_does_not_converge_writes_nothing(
    fitted: dict, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(solver, "MAX_ITERATIONS", 2)
    out = tmp_path / "p.yaml"
    code, _, err = cli_output(["sim", "fit", str(fitted["recordings"]), "--out", str(out)])
    assert code == 1, err
    assert "did not converge" in err and "nothing written" in err
    assert not out.exists()
