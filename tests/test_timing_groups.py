"""Simultaneous perturbation: groups of non-neighbouring chambers perturbed in one episode."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
from recorder_helpers import run_cli

from punctures.errors import InvalidInput
from punctures.pipeline.episodes import from_streams
from punctures.recorder.conditions import Condition
from punctures.recorder.kinds import Valve
from punctures.recorder.protocols import LOCALISATION, Protocol, get_protocol
from punctures.recorder.rig import EpisodeRequest
from punctures.recorder.serial.emulator import Emulator
from punctures.recorder.sim import SimulatedRig

GROUPS = ((1, 4, 7), (2, 5), (3, 6))
GROUPED = dataclasses.replace(LOCALISATION, groups=GROUPS)


def test_group_of_puts_the_chamber_under_test_first() -> None:
    assert GROUPED.group_of(4) == (4, 1, 7)
    assert GROUPED.group_of(6) == (6, 3)
    assert dataclasses.replace(LOCALISATION, groups=((1, 4),)).group_of(2) == (2,)
    assert LOCALISATION.group_of(3) == (3,)


@pytest.mark.parametrize(
    ("groups", "words"),
    [
        ([[1, 2]], ("groups[0]", "chambers 1 and 2 are neighbours")),
        ([[3, 5, 4]], ("groups[0]", "chambers 3 and 4 are neighbours")),
        ([[1, 4], [4, 7]], ("groups[1]", "chamber 4 is already in another group")),
        ([[1, 1]], ("groups[0]", "the same")),
        ([[0, 3]], ("groups[0]", "outside the allowed range [1, 255]")),
        ([[]], ("groups[0]", "non-empty list")),
        ("1,4,7", ("groups", "list of chamber lists")),
    ],
)
def test_bad_groups_are_refused_naming_them(groups: object, words: tuple[str, ...]) -> None:
    with pytest.raises(InvalidInput) as err:
        get_protocol({"base": "localisation", "groups": groups})
    line = str(err.value)
    assert "\n" not in line
    for w in words:
        assert w in line, line


def test_groups_round_trip_and_stay_out_of_protocols_without_them() -> None:
    data = GROUPED.to_dict()
    assert data["groups"] == [[1, 4, 7], [2, 5], [3, 6]]
    assert Protocol.from_dict(data) == GROUPED
    assert "groups" not in LOCALISATION.to_dict()  # plans without groups keep their sha256


def test_a_group_episode_opens_every_valve_of_the_group_on_one_schedule() -> None:
    rig = SimulatedRig(3)
    condition = Condition({4: 1.06})
    stream = next(rig.run_many([EpisodeRequest(GROUPED, 4, condition)]))
    assert stream.chamber == 4  # labelled by its chamber under test
    v = stream.valves
    assert sorted(set(v.chamber.tolist())) == [1, 4, 7]
    for chamber in (1, 4, 7):
        mine = v.chamber == chamber
        t_ms = (v.t_ns[mine] - stream.start_ns) * 1e-6
        assert t_ms.tolist() == pytest.approx([200.0, 220.0, 720.0, 740.0])
        assert v.valve[mine].tolist() == [Valve.INLET, Valve.INLET, Valve.EXHAUST, Valve.EXHAUST]
        assert v.is_open[mine].tolist() == [True, False, True, False]
    assert np.all(np.diff(v.t_ns) >= 0)
    episodes = from_streams([stream])
    assert episodes.chamber.tolist() == [4] and episodes.is_punctured.tolist() == [True]
    # chamber 1 of the same group, intact, is labelled working under the same condition
    other = from_streams([next(rig.run_many([EpisodeRequest(GROUPED, 1, condition)]))])
    assert other.is_punctured.tolist() == [False]


def test_a_group_with_a_chamber_the_rig_lacks_is_refused() -> None:
    protocol = dataclasses.replace(LOCALISATION, groups=((2, 9),))
    with pytest.raises(InvalidInput, match="chamber"):
        next(SimulatedRig(0).run_many([EpisodeRequest(protocol, 2, Condition())]))


def _response(rig: SimulatedRig, protocol: Protocol, chamber: int, closed: bool = False):
    """The noise-free tip position and gyroscope over one episode (valves shut: at rest)."""

    def edit(p):
        if not closed:
            return p
        return dataclasses.replace(
            p, inlet_cda_m2=0 * p.inlet_cda_m2, exhaust_cda_m2=0 * p.exhaust_cda_m2
        )

    raw, _ = rig.true_traces(protocol, [EpisodeRequest(protocol, chamber, Condition())], edit)
    return np.stack([raw.tip_x_m[0], raw.imu_rate[0, :, 1]])


def test_chambers_1_and_4_together_move_the_tip_as_the_sum_less_what_they_share() -> None:
    """Measured on the simulator: the bending of two non-neighbouring chambers adds up to
    within about 5 % of the peak; the rest is the supply manifold feeding both inlets at
    once (each gets less gas) and the chain's geometry, so the pair moves the tip less
    than the sum, never more."""
    rig = SimulatedRig(0)
    rest = _response(rig, LOCALISATION, 1, closed=True)
    one = _response(rig, LOCALISATION, 1) - rest
    four = _response(rig, LOCALISATION, 4) - rest
    pair = _response(rig, dataclasses.replace(LOCALISATION, groups=((1, 4),)), 1) - rest
    total = one + four
    peak = np.abs(total).max(axis=1)
    residual = np.abs(pair - total).max(axis=1) / peak
    assert np.all(residual < 0.08), residual  # tip position, gyroscope
    assert np.all(residual > 0.01), residual  # not an exact sum: they share one supply
    assert np.abs(pair[0]).max() < np.abs(total[0]).max()
    assert np.abs(pair[0]).max() > 1.5 * max(np.abs(one[0]).max(), np.abs(four[0]).max())


def test_groups_are_refused_on_the_serial_rig(tmp_path: Path, capsys: pytest.CaptureFixture[str]):
    protocol = tmp_path / "grouped.yaml"
    protocol.write_text("base: localisation\ngroups: [[1, 4, 7]]\n")
    with Emulator(seed=2) as emulator:
        args = ["rig", "run", "--chamber", "1", "--protocol", str(protocol), "--rig", emulator.spec]
        code, _, err = run_cli(args, capsys)
        assert not any(n.startswith("PULSE") for n in emulator.notes)
    assert code == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "protocol.groups" in lines[0] and "--rig sim" in lines[0], err
