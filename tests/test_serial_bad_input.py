"""Bad input on the serial path: one clear line, exit 2, valves left closed."""

from __future__ import annotations

import os
import threading
import tty
from pathlib import Path

import pytest
from recorder_helpers import run_cli, write_plan

from punctures.recorder.serial import codec
from punctures.recorder.serial.emulator import Emulator


@pytest.fixture(scope="module")
def emulator():
    with Emulator(seed=5) as emu:
        yield emu


def _one_line_exit_2(code: int, err: str, *words: str) -> None:
    assert code == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), err
    assert "Traceback" not in err
    for w in words:
        assert w in lines[0], lines[0]


def test_wrong_port(capsys: pytest.CaptureFixture[str]) -> None:
    code, _, err = run_cli(["rig", "describe", "--rig", "serial:/dev/no-such-port"], capsys)
    _one_line_exit_2(code, err, "/dev/no-such-port", "cable")


def test_other_protocol_version(capsys: pytest.CaptureFixture[str]) -> None:
    master, slave = os.openpty()
    tty.setraw(slave)
    stop = threading.Event()

    def device() -> None:  # answers HELLO as a firmware of protocol version 2 would
        parser = codec.FrameParser()
        while not stop.is_set():
            try:
                data = os.read(master, 4096)
            except OSError:
                return
            for f in parser.feed(data):
                if f.type == codec.CMD_HELLO:
                    os.write(
                        master,
                        codec.encode_frame(
                            codec.TLM_HELLO,
                            0,
                            f.seq.to_bytes(2, "little") + (2).to_bytes(2, "little"),
                        ),
                    )

    t = threading.Thread(target=device, daemon=True)
    t.start()
    try:
        code, _, err = run_cli(["rig", "describe", "--rig", f"serial:{os.ttyname(slave)}"], capsys)
    finally:
        stop.set()
        os.close(master)
        os.close(slave)
    _one_line_exit_2(code, err, "protocol version 2", "version 1", "flash")


def test_impossible_configuration(emulator: Emulator, capsys: pytest.CaptureFixture[str]) -> None:
    code, _, err = run_cli(["rig", "describe", "--rig", f"{emulator.spec}?rate_hz=333"], capsys)
    _one_line_exit_2(code, err, "rate_hz")
    code, _, err = run_cli(["rig", "describe", "--rig", f"{emulator.spec}?accel_g=3"], capsys)
    _one_line_exit_2(code, err, "accel_full_scale_g")


def test_out_of_range_valve_command(emulator: Emulator, capsys: pytest.CaptureFixture[str]) -> None:
    args = ["rig", "run", "--chamber", "3", "--set", "inflate_ms=500", "--rig", emulator.spec]
    code, _, err = run_cli(args, capsys)
    _one_line_exit_2(code, err, "max_pulse_ms", "500")
    assert sum(emulator.valve_states().values()) == 0
    assert not any(n.startswith("PULSE") for n in emulator.notes)  # refused before sending
    code, _, err = run_cli(["rig", "run", "--chamber", "8", "--rig", emulator.spec], capsys)
    _one_line_exit_2(code, err, "chamber")
    assert sum(emulator.valve_states().values()) == 0


def test_record_with_bad_serial_port(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    plan = write_plan(tmp_path)
    code, _, err = run_cli(
        ["record", str(plan), "--out", str(tmp_path / "o"), "--rig", "serial:/dev/nope"], capsys
    )
    _one_line_exit_2(code, err, "/dev/nope")
