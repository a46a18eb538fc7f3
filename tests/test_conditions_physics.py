"""The simulator's conditions change the physics they claim (docs/simulator.md, "Conditions").

Every comparison runs the same episode (same rig, same seed, same episode number, so
the same draws) under two conditions, through the simulated rig's public interface.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from punctures.recorder.condition_options import (
    ContactMotion,
    ImuMount,
    TemperatureDrift,
    TipLoad,
)
from punctures.recorder.conditions import Condition
from punctures.recorder.materials import Elastomer
from punctures.recorder.protocols import Protocol
from punctures.recorder.rig import EpisodeRequest
from punctures.recorder.sim import SimulatedRig
from punctures.recorder.sim.imu import G0, rotation_matrix

SHORT = Protocol(name="short", baseline_ms=100.0, delay_ms=150.0, tail_ms=30.0)
PULSE_END = 120  # ms: the inflation pulse is over
QUIET = Protocol(name="quiet", baseline_ms=400.0, tail_ms=0.0)


def _traces(conditions, chamber=3, rig=None, protocol=SHORT, edit=None):
    """Each condition on the same episode (episode 0 of a fresh rig): (B, ...) traces."""
    rig = rig or SimulatedRig(seed=5)
    out = [
        rig.true_traces(protocol, [EpisodeRequest(protocol, chamber, c)], edit) for c in conditions
    ]
    raws = [raw for raw, _ in out]
    return raws, [phys for _, phys in out]


def test_nominal_options_leave_the_episode_bit_for_bit():
    rig = SimulatedRig(seed=5)
    plain = rig.run_many([EpisodeRequest(SHORT, 3, Condition())])
    spelled = Condition(elastomer=Elastomer.ECOFLEX_00_50, imu_mount=ImuMount())
    again = SimulatedRig(seed=5).run_many([EpisodeRequest(SHORT, 3, spelled)])
    a, b = next(iter(plain)).imu, next(iter(again)).imu
    assert np.array_equal(a.accel_counts, b.accel_counts)
    assert np.array_equal(a.gyro_counts, b.gyro_counts)


def test_softer_elastomer_bends_further_under_the_same_pressure():
    grades = [Elastomer.ECOFLEX_00_50, Elastomer.ECOFLEX_00_30, Elastomer.ECOFLEX_00_10]
    raws, phys = _traces(
        [Condition(elastomer=g) for g in grades] + [Condition(elastomer="gelatin")]
    )
    bend = [raw.tip_x_m[0, 0] for raw in raws]  # pre-inflated, before the pulse
    # Same pre-inflation (the same draws), stiffness in the order of the vendor's moduli.
    assert np.array_equal(phys[0].p0_gauge_pa, phys[3].p0_gauge_pa)
    assert bend[0] < bend[1] < bend[2] < bend[3]
    # The same pulse of air raises a softer chamber's pressure less (its wall balloons:
    # compliance goes as 1 / E), and each kPa of it swings the tip further.
    step = [raw.pressure_pa[0, 100:200, 2].max() - raw.pressure_pa[0, 0, 2] for raw in raws]
    swing = [raw.tip_x_m[0, 100:250].max() - raw.tip_x_m[0, 0] for raw in raws]
    per_pa = np.array(swing) / np.array(step)
    assert step[0] > step[1] > step[2] > step[3]
    assert per_pa[0] < per_pa[1] < per_pa[2] < per_pa[3]
    # Ecoflex 00-10's 100 % modulus is 8 psi against 00-50's 12: its stiffness is 2/3.
    ratio = phys[2].stiffness_nm_per_rad / phys[0].stiffness_nm_per_rad
    assert ratio == pytest.approx(np.full((1, 7), 8 / 12))


def test_several_punctures_of_different_diameters_all_leak(raw_physics):
    holes = {2: 0.8, 3: 2.0, 6: 1.2}  # 2 and 3 adjacent, 6 not

    def start_inflated(phys):
        return dataclasses.replace(phys, p0_gauge_pa=np.full_like(phys.p0_gauge_pa, 15e3))

    raw, phys = raw_physics(QUIET, [5], [Condition(holes)], edit=start_inflated)
    p = raw.pressure_pa[0] * 1e-3  # kPa, (steps, chambers)
    assert set(np.flatnonzero(phys.puncture_cda_m2[0])) == {1, 2, 5}
    after = p[40]  # 40 ms of leaking: the bigger the hole, the emptier the chamber
    assert after[2] < after[5] < after[1] < 14.0
    intact = [0, 3, 4, 6]  # 5 is tested: its pulses come after the 400 ms baseline
    assert np.ptp(p[:390, intact], axis=0).max() < 1e-6  # the others hold


def test_growing_puncture_leaks_faster_later_in_the_block():
    from punctures.recorder.plans import parse_plan

    plan = parse_plan(
        {
            "name": "growing",
            "blocks": [
                {
                    "name": "grow",
                    "condition": {
                        "punctures": {3: 0.5},
                        "puncture_growth": {"mm_per_episode": 0.1, "max_mm": 1.6},
                    },
                    "chambers": [3],
                    "repetitions": 20,
                    "protocol": {"base": "localisation", "baseline_ms": 100, "delay_ms": 150},
                }
            ],
        }
    )
    episodes = plan.episodes()
    diameters = [e.diameter_mm for e in episodes]
    assert diameters[:3] == pytest.approx([0.5, 0.6, 0.7])
    assert diameters[-1] == 1.6 and max(diameters) == 1.6  # capped at max_mm
    rig = SimulatedRig(seed=5)
    protocol = episodes[0].protocol
    requests = [EpisodeRequest(protocol, 3, e.condition) for e in episodes]
    raw, _ = rig.true_traces(protocol, requests)
    held = raw.pressure_pa[:, PULSE_END + 10, 2]  # the pulse's air, 10 ms after it
    assert held[0] > held[5] > held[-1]


def test_tip_load_pulls_the_tip_straight_and_its_oscillation_moves_it():
    raws, _ = _traces(
        [
            Condition(),
            Condition(tip_load=TipLoad(force_n=0.1)),
            Condition(tip_load=TipLoad(force_n=0.1, amplitude_n=0.05, frequency_hz=8.0)),
        ]
    )
    bent = [raw.tip_x_m[0, :90] for raw in raws]  # the baseline, before the pulse
    assert bent[1].mean() < bent[0].mean()
    # A steady load leaves only the episode's residual ringing; an oscillating one moves it.
    assert np.ptp(bent[1]) < 2 * np.ptp(bent[0])
    assert np.ptp(bent[2]) > 5 * np.ptp(bent[1])


def test_a_ramped_tip_load_bends_the_tip_less_over_the_block():
    load = TipLoad(force_n=0.0, end_force_n=0.2)
    conditions = [Condition(tip_load=load).at(i, 3) for i in range(3)]
    assert [c.tip_load.force_n for c in conditions] == pytest.approx([0.0, 0.1, 0.2])
    raws, _ = _traces(conditions)
    rest = [raw.tip_x_m[0, 0] for raw in raws]
    assert rest[0] > rest[1] > rest[2]


def test_moving_object_presses_harder_and_its_motion_shows_in_the_force():
    raws, _ = _traces(
        [
            Condition(contact=True),
            Condition(contact=True, contact_motion=ContactMotion(shift_mm=2.0)),
            Condition(
                contact=True,
                contact_motion=ContactMotion(amplitude_mm=1.0, frequency_hz=15.0),
            ),
        ]
    )
    force = [raw.force_n[0, :90] for raw in raws]
    # 2 mm deeper: the tip's 300 N/m in series with the actuator, which gives way
    assert force[1].mean() > 1.3 * force[0].mean()
    assert np.ptp(force[2]) > 3 * np.ptp(force[0])  # 1.4 cycles of its motion


def test_warmer_actuator_is_stiffer_and_its_air_leaks_faster():
    params = SimulatedRig().params
    exact = dataclasses.replace(params.variation, puncture_area_cv=0.0)
    rig = SimulatedRig(seed=7, params=dataclasses.replace(params, variation=exact))

    def start_inflated(phys):
        p0 = phys.p0_gauge_pa.copy()
        p0[:, 2] = 20e3
        return dataclasses.replace(phys, p0_gauge_pa=p0)

    warm = TemperatureDrift(offset_k=15.0)
    raws, phys = _traces(
        [Condition({3: 0.5}), Condition({3: 0.5}, temperature=warm)],
        rig=rig,
        protocol=QUIET,
        edit=start_inflated,
    )
    # Rubber elasticity is entropic: +1/T per kelvin on the stiffness.
    gain = phys[1].stiffness_nm_per_rad / phys[0].stiffness_nm_per_rad
    assert gain == pytest.approx(np.full((1, 7), 1 + 15.0 / 293.15), rel=1e-3)
    assert raws[1].tip_x_m[0, 0] < raws[0].tip_x_m[0, 0]
    # An orifice's dp/dt goes as sqrt(T): the leak between two pressures is shorter by it.
    times = [_leak_ms(raw.pressure_pa[0, :390, 2] * 1e-3, 15.0, 3.0) for raw in raws]
    # The same explicit Euler over ~200 steps for both: the ratio is within 0.2 %.
    assert times[0] / times[1] == pytest.approx(np.sqrt(308.15 / 293.15), rel=0.002)


def _leak_ms(trace_kpa: np.ndarray, high: float, low: float) -> float:
    """Steps (ms) taken to fall from `high` to `low`, interpolated between steps."""

    def crossing(level: float) -> float:
        i = int(np.argmax(trace_kpa < level))
        assert i > 0, "the chamber never fell that far"
        a, b = trace_kpa[i - 1], trace_kpa[i]
        return i - 1 + (a - level) / (a - b)

    return crossing(low) - crossing(high)


def test_temperature_drift_over_a_block_changes_the_response_over_it():
    drift = TemperatureDrift(offset_k=-10.0, end_offset_k=10.0)
    conditions = [Condition(temperature=drift).at(i, 5) for i in range(5)]
    assert [c.temperature.offset_k for c in conditions] == pytest.approx([-10, -5, 0, 5, 10])
    raws, _ = _traces(conditions)
    rest = np.array([raw.tip_x_m[0, 0] for raw in raws])
    assert np.all(np.diff(rest) < 0)  # warmer and warmer: stiffer, bent less


def test_turned_imu_reads_gravity_in_the_turned_frame(ideal_imu_params):
    def mean_accel(condition):
        rig = SimulatedRig(seed=3, params=ideal_imu_params)
        stream = next(iter(rig.run_many([EpisodeRequest(SHORT, 3, condition)])))
        return stream.imu.accel_si[10:90].mean(axis=0)

    turn = (0.0, 30.0, 0.0)  # about the bending axis
    nominal = mean_accel(Condition())
    turned = mean_accel(Condition(imu_mount=ImuMount(rotation_deg=turn)))
    predicted = rotation_matrix(np.deg2rad(np.array(turn))).T @ nominal
    # The same noise on both (same draws): only rounding to counts differs, 1/16384 g.
    assert turned == pytest.approx(predicted, abs=2e-3 * G0)
    assert turned[0] < nominal[0] - 0.4 * G0  # the board's x axis tipped 30° towards -z


def test_imu_mounted_nearer_the_base_sees_less_tilt_and_less_motion():
    raws, phys = _traces([Condition(), Condition(imu_mount=ImuMount(offset_mm=45.0))])
    assert phys[1].imu_segment[0] == 3  # three 15 mm segments up from the tip
    tilt = [abs(raw.imu_force[0, :90, 0].mean()) for raw in raws]
    assert tilt[1] < tilt[0]  # a segment nearer the base is less bent from vertical
    swing = [np.ptp(raw.imu_force[0, 95:250, 0]) for raw in raws]
    assert swing[1] < swing[0]


def test_episodes_of_several_elastomers_in_one_batch_are_as_each_alone():
    grades = ["gelatin", "ecoflex-00-50", "ecoflex-00-10", "ecoflex-00-50"]
    requests = [
        EpisodeRequest(SHORT, c, Condition(elastomer=g))
        for c, g in zip([1, 3, 5, 7], grades, strict=True)
    ]
    together = list(SimulatedRig(seed=5, batch_size=64).run_many(requests))
    one_by_one = list(SimulatedRig(seed=5, batch_size=1).run_many(requests))
    for a, b in zip(together, one_by_one, strict=True):
        assert np.array_equal(a.imu.accel_counts, b.imu.accel_counts)
        assert np.array_equal(a.imu.gyro_counts, b.imu.gyro_counts)
    assert not np.array_equal(together[1].imu.accel_counts, together[3].imu.accel_counts)
