"""The names module: every valve kind through every encoding, chambers from one count."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
from google.protobuf import descriptor_pb2
from serial_helpers import in_process

from punctures.datasets.recipes import Selection
from punctures.errors import InvalidInput
from punctures.recorder import messages as msg
from punctures.recorder.conditions import Condition
from punctures.recorder.kinds import CHAMBERS, MAX_CHAMBERS, N_CHAMBERS, VALVE_LABELS, Valve
from punctures.recorder.protocols import SEVERITY, Protocol, ValveCommand
from punctures.recorder.rig import EpisodeRequest
from punctures.recorder.serial import codec
from punctures.recorder.sim import SimulatedRig

PROTOCOL_H = Path(__file__).parent.parent / "recorder/src/firmware/softbot_firmware/src/protocol.h"


def _schema_enum(name: str) -> dict[str, int]:
    """The values of one enum as the recording's schema record stores them."""
    fds = descriptor_pb2.FileDescriptorSet.FromString(msg.schema_data())
    (enum,) = [e for f in fds.file for e in f.enum_type if e.name == name]
    return {v.name: v.number for v in enum.value}


@pytest.mark.parametrize("valve", list(Valve))
def test_every_valve_round_trips_through_text(valve: Valve) -> None:
    assert Valve.from_label(valve.label) is valve
    assert VALVE_LABELS[valve] == valve.label


def test_valve_text_is_the_split_format_s() -> None:
    # The split format's `valve_kind` column holds these words; they are the format.
    assert VALVE_LABELS == ("inlet", "exhaust")
    with pytest.raises(ValueError, match="inlet, exhaust"):
        Valve.from_label("Inlet")


@pytest.mark.parametrize("valve", list(Valve))
def test_every_valve_round_trips_through_the_protobuf_enum(valve: Valve) -> None:
    stored = msg.valve_to_proto(np.array([valve], np.uint8))
    assert stored.tolist() == [msg.VALVE_PROTO[valve]]
    assert msg.valve_from_proto(stored).tolist() == [valve]
    # what the schema record declares for the member is what is stored
    assert _schema_enum("Valve")[f"VALVE_{valve.name}"] == msg.VALVE_PROTO[valve]


def test_protobuf_valve_values_are_the_recording_format() -> None:
    # Files already recorded hold these numbers: the enum must keep mapping to them.
    assert _schema_enum("Valve") == {"VALVE_UNSPECIFIED": 0, "VALVE_INLET": 1, "VALVE_EXHAUST": 2}
    # a value naming no valve is clipped, as the datasets reader always did
    assert msg.valve_from_proto(np.array([0, 3, 255], np.uint8)).tolist() == [0, 1, 1]


@pytest.mark.parametrize("valve", list(Valve))
def test_every_valve_round_trips_through_the_wire_code(valve: Valve) -> None:
    header = PROTOCOL_H.read_text()
    wire = {m: int(v) for m, v in re.findall(r"#define VALVE_(\w+) (\d+)u", header)}
    assert wire[valve.name] == valve.value
    _, body = codec.pulse(3, valve, 1000, 20_000)
    assert body[1] == wire[valve.name]  # PULSE: u8 chamber, u8 valve, ...
    assert Valve(body[1]) is valve


def test_valves_come_back_from_a_recording_as_they_were_executed(tmp_path: Path) -> None:
    from punctures.recorder.plans import parse_plan
    from punctures.recorder.session import SessionInfo, SessionWriter
    from punctures.recorder.session_reader import decode_channel, read_session

    plan = {"name": "t", "protocol": "severity", "blocks": [{"chambers": [2], "repetitions": 1}]}
    (ep,) = parse_plan(plan).episodes()
    rig = SimulatedRig(seed=0)
    (stream,) = rig.run_many([EpisodeRequest(ep.protocol, ep.chamber, ep.condition)])
    path = tmp_path / "s.mcap"
    info = SessionInfo("t", "id", "x", "", 1, 0, 1, 0, "sim", False, "test")
    w = SessionWriter(path, info, rig.describe(), with_pressure=False, with_force=False)
    w.write_episode(stream, ep)
    w.close()
    stored = decode_channel(read_session(path).channel("/valves"), msg.VALVE)["valve"]
    assert stored.tolist() == [1, 1] + [2] * 8  # inlet open/close, four exhaust pulses
    assert msg.valve_from_proto(stored).tolist() == stream.valves.valve.tolist()
    assert stream.valves.valve.tolist() == [Valve.INLET] * 2 + [Valve.EXHAUST] * 8


def test_protocol_commands_name_their_valve() -> None:
    assert [c.valve for c in SEVERITY.commands] == [Valve.INLET] + [Valve.EXHAUST] * 4
    with pytest.raises(TypeError, match="must be a Valve"):
        ValveCommand(0.0, 20.0, "inlet")  # type: ignore[arg-type]


def test_the_chamber_count_is_the_firmware_s_and_drives_the_checks() -> None:
    assert re.search(rf"#define N_CHAMBERS {N_CHAMBERS}u\b", PROTOCOL_H.read_text())
    assert tuple(range(1, N_CHAMBERS + 1)) == CHAMBERS and len(CHAMBERS) == N_CHAMBERS
    assert Condition({N_CHAMBERS: 1.06}).failed_chambers == (N_CHAMBERS,)
    # conditions and selections hold any actuator's chambers; the rig refuses its missing ones
    assert Condition({MAX_CHAMBERS: 1.06}).failed_chambers == (MAX_CHAMBERS,)
    with pytest.raises(InvalidInput, match=rf"\[1, {MAX_CHAMBERS}\]"):
        Condition({MAX_CHAMBERS + 1: 1.06})
    assert Selection().chambers is None  # any chamber of the recording's actuator
    with pytest.raises(InvalidInput, match=rf"\[1, {MAX_CHAMBERS}\]"):
        Selection(chambers=(MAX_CHAMBERS + 1,))
    with pytest.raises(InvalidInput, match=rf"has {N_CHAMBERS} chambers, 1 to {N_CHAMBERS}"):
        SimulatedRig(seed=0).apply_condition(Condition({N_CHAMBERS + 1: 1.06}))


def test_the_rig_and_its_streams_have_n_chambers() -> None:
    rig = SimulatedRig(seed=0)
    assert rig.describe().n_chambers == N_CHAMBERS
    proto = Protocol(record_pressure=True, tail_ms=50)
    (s,) = rig.run_many([EpisodeRequest(proto, N_CHAMBERS, Condition())])
    assert s.pressure is not None and s.pressure.counts.shape[1] == N_CHAMBERS
    assert set(s.valves.chamber) == {N_CHAMBERS}
    # the recorder's pressure message and the wire's pressure frame carry N_CHAMBERS values
    assert msg.pressure_layout(N_CHAMBERS).dtype["counts"].shape == (N_CHAMBERS,)
    body = bytes(4 + 4 + 1) + bytes(2 * N_CHAMBERS)
    assert len(codec.decode_pressure(body)[3]) == N_CHAMBERS


def test_every_valve_round_trips_through_the_firmware() -> None:
    # host -> PULSE wire code -> the firmware's host build runs it -> TLM_VALVE code -> host
    from punctures.recorder.rigs import open_rig
    from punctures.recorder.serial.emulator import Emulator

    short = Protocol(baseline_ms=100, delay_ms=200, tail_ms=100, deflate_pulses=2)
    with Emulator(seed=3) as emu, open_rig(in_process(emu.spec)) as rig:
        rig.apply_condition(Condition())
        rig.pre_inflate()
        s = rig.run(short, 4)
    assert s.valves.valve.tolist() == [Valve.INLET] * 2 + [Valve.EXHAUST] * 4
    assert s.valves.is_open.tolist() == [True, False] * 3
