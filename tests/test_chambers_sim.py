"""The chamber count is the actuator's: the simulated rig's `mechanics.chambers`, its
physics, the rig specs and profiles that set it, and the serial rig that refuses it."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from recorder_helpers import run_cli

from punctures.errors import InvalidInput
from punctures.recorder.conditions import Condition
from punctures.recorder.protocols import LOCALISATION
from punctures.recorder.rig import EpisodeRequest
from punctures.recorder.rigs import campaign_rig, open_rig, rig_chambers, rig_profile
from punctures.recorder.serial.settings import parse_spec
from punctures.recorder.serial.world import World
from punctures.recorder.sim import SimulatedRig
from punctures.recorder.sim.params import MechanicalParams, SimParams, VariationParams
from punctures.recorder.sim.profiles import RigProfile, load_profile, parse_profile, with_chambers
from punctures.recorder.sim.unit_spec import RigUnitSpec


def _ideal(n_chambers: int) -> SimulatedRig:
    """A rig of `n_chambers` without spread or episode variation: the physics alone."""
    still = VariationParams(
        **{
            f.name: 0.0
            for f in dataclasses.fields(VariationParams)
            if not f.name.endswith("period_s")
        }
    )
    params = SimParams(mechanics=MechanicalParams(chambers=n_chambers), variation=still)
    return SimulatedRig(seed=0, params=params)


def _tip_peaks_mm(n_chambers: int) -> np.ndarray:
    """Peak horizontal tip displacement of the localisation pulse, chamber by chamber."""
    rig = _ideal(n_chambers)
    requests = [EpisodeRequest(LOCALISATION, c, Condition()) for c in range(1, n_chambers + 1)]
    raw, _ = rig.true_traces(LOCALISATION, requests)
    return np.abs(raw.tip_x_m - raw.tip_x_m[:, :1]).max(axis=1) * 1e3


def test_the_base_chamber_moves_the_tip_most_by_its_longer_lever_arm() -> None:
    """The same chamber turns its joint by about the same angle; the tip moves by that
    angle times the chain below the joint, (n - k + 1) segments: chamber 1 of a 9-chamber
    actuator moves the tip most, chamber 9 least, and more than a shorter chain's base."""
    nine, seven = _tip_peaks_mm(9), _tip_peaks_mm(7)
    assert len(nine) == 9 and len(seven) == 7
    assert np.all(np.diff(nine) < 0), nine  # base to tip, each moves the tip less
    # the lever arms' ratio is 9 : 1; the chain's dynamics add to it, gravity takes away
    assert 0.5 * 9 < nine[0] / nine[8] < 2 * 9, nine
    assert nine[0] > 1.1 * seven[0]  # 9 segments below joint 1, not 7
    # the tip chamber drives one segment in both actuators: about the same motion
    assert nine[8] == pytest.approx(seven[6], rel=0.2)


def test_the_chamber_count_shapes_the_rig_and_its_streams() -> None:
    rig = SimulatedRig(seed=3, params=SimParams(mechanics=MechanicalParams(chambers=5)))
    d = rig.describe()
    assert d.n_chambers == 5 and d.parameters["sim"]["mechanics"]["chambers"] == 5
    assert rig.unit.volume_m3.shape == (5,)
    proto = dataclasses.replace(LOCALISATION, record_pressure=True)
    (s,) = rig.run_many([EpisodeRequest(proto, 5, Condition({5: 1.06}))])
    assert s.pressure is not None and s.pressure.counts.shape[1] == 5
    with pytest.raises(InvalidInput, match=r"chamber 6 does not exist on this rig.*5 chambers"):
        rig.run(LOCALISATION, 6)
    with pytest.raises(InvalidInput, match=r"punctures\.chamber: chamber 6 does not exist"):
        rig.apply_condition(Condition({6: 1.06}))
    with pytest.raises(InvalidInput, match="expected 5 targets"):
        rig.hold([20.0] * 7, 0.1)


@pytest.mark.parametrize("bad", [8.5, 0, 13, "9"])
def test_a_chamber_count_is_a_whole_number_in_range(bad: object) -> None:
    with pytest.raises(InvalidInput, match="chambers"):
        MechanicalParams(chambers=bad)  # type: ignore[arg-type]


def test_a_profile_sets_the_count_within_its_physical_range() -> None:
    head = b"format: punctures-rig-profile\nversion: 1\nname: nine\n"
    nine = parse_profile(head + b"params: {mechanics: {chambers: 9}}\n", "nine.yaml")
    assert nine.params.mechanics.chambers == 9
    with pytest.raises(InvalidInput, match=r"mechanics\.chambers: 2 is outside .*\[3, 12\]"):
        parse_profile(head + b"params: {mechanics: {chambers: 2}}\n", "two.yaml")
    # a stated unit states one entry per chamber of the actuator
    unit = RigUnitSpec.of(SimulatedRig(seed=0).unit).to_dict()
    with pytest.raises(InvalidInput, match=r"unit\.chambers: expected a list of 9 chambers"):
        RigUnitSpec.from_dict(unit, "unit", 9)
    stated = RigProfile("unit7", unit=RigUnitSpec.from_dict(unit))
    with pytest.raises(InvalidInput, match="states its built 7-chamber unit"):
        with_chambers(stated, 9)


def test_a_rig_spec_overrides_only_the_chamber_count_of_its_profile() -> None:
    base = load_profile("paper-calibrated")
    spec = "sim:profile=paper-calibrated,chambers=9"
    nine = rig_profile(spec)
    assert nine is not None and nine.params.mechanics.chambers == 9
    assert nine.name == base.name and nine.sha256 == base.sha256
    assert dataclasses.replace(nine.params.mechanics, chambers=7) == base.params.mechanics
    assert nine.params.pneumatics == base.params.pneumatics
    assert nine.params.variation == base.params.variation
    assert rig_chambers(spec) == 9 and rig_chambers("sim:chambers=5") == 5
    assert rig_chambers("sim") == 7
    with open_rig("sim:chambers=5", seed=1) as rig:
        assert rig.describe().n_chambers == 5
    assert campaign_rig(spec) == spec  # the campaign is known by its spec


@pytest.mark.parametrize(
    ("spec", "needle"),
    [
        ("sim:chambers=13", "'13' is not a chamber count from 3 to 12"),
        ("sim:chambers=nine", "'nine' is not a chamber count"),
        ("sim:chambers=9,chambers=5", "chambers is given twice"),
        ("sim:colour=red", "takes profile=NAME|FILE and chambers=N"),
    ],
)
def test_bad_sim_specs_are_refused(spec: str, needle: str) -> None:
    with pytest.raises(InvalidInput, match=needle.replace("|", r"\|")):
        open_rig(spec)


def test_the_serial_rig_refuses_another_count_in_one_line(capsys) -> None:
    assert parse_spec("serial:/dev/ttyACM0?chambers=7").port == "/dev/ttyACM0"
    with pytest.raises(InvalidInput, match=r"firmware drives 7 chambers.*not 9"):
        parse_spec("serial:/dev/ttyACM0?chambers=9")
    code, _, err = run_cli(
        ["rig", "describe", "--rig", "serial:/dev/nonexistent-port?chambers=9"], capsys
    )
    lines = err.strip().splitlines()
    assert code == 2 and len(lines) == 1, err
    assert "7 chambers" in lines[0] and "--rig sim:chambers=9" in lines[0]
    # the firmware's emulated world is the firmware's seven-chamber actuator
    with pytest.raises(InvalidInput, match="firmware drives 7 chambers"):
        World(params=SimParams(mechanics=MechanicalParams(chambers=9)))


def test_rig_run_takes_the_rig_s_chambers(capsys) -> None:
    code, out, _ = run_cli(
        ["rig", "run", "--rig", "sim:chambers=9", "--chamber", "9", "--puncture", "9:1.06"],
        capsys,
    )
    assert code == 0 and "chamber: 9" in out
    code, _, err = run_cli(["rig", "run", "--rig", "sim:chambers=5", "--chamber", "7"], capsys)
    assert code == 2 and "--chamber: 7 is outside the allowed range [1, 5]" in err
