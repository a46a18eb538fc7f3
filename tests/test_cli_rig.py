"""The command line of the foundation: --help, --version, `rig`, errors and exit codes."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from punctures import __version__


def run(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "punctures.cli.main", *args],
        capture_output=True,
        text=True,
        timeout=120,
    )


def test_version_and_help():
    assert run("--version").stdout.strip() == f"punctures {__version__}"
    for args in ((), ("rig",), ("rig", "run"), ("rig", "describe"), ("reproduce",)):
        result = run(*args, "--help")
        assert result.returncode == 0, result.stderr
        assert "Usage" in result.stdout


def test_rig_run_json_shows_the_key_observation():
    working = json.loads(run("rig", "run", "--chamber", "3", "--json").stdout)
    punctured = json.loads(
        run("rig", "run", "--chamber", "3", "--puncture", "3:1.06", "--json").stdout
    )
    assert working["imu_samples"] == 1240 and working["valve_events"] == 4
    assert punctured["punctures_mm"] == {"3": 1.06}
    assert punctured["accel_mean_m_s2"] != working["accel_mean_m_s2"]


def test_rig_describe_json():
    d = json.loads(run("rig", "describe", "--json", "--seed", "4").stdout)
    assert d["kind"] == "sim" and d["parameters"]["seed"] == 4


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (("rig", "run", "--chamber", "8"), "--chamber: 8 is outside the allowed range [1, 7]"),
        (("rig", "run", "--chamber", "3", "--set", "delay_ms=-5"), "protocol.delay_ms"),
        (("rig", "run", "--chamber", "3", "--set", "inflate_ms=1e9"), "protocol.inflate_ms"),
        (("rig", "run", "--chamber", "3", "--set", "wobble=1"), "protocol.wobble: unknown field"),
        (("rig", "run", "--chamber", "3", "--puncture", "3:9"), "(0, 5] mm"),
        (("rig", "run", "--chamber", "3", "--puncture", "12:1.0"), "--puncture chamber"),
        (("rig", "run", "--chamber", "3", "--protocol", "nope.yaml"), "file not found"),
        (("rig", "run", "--chamber", "3", "--rig", "usb"), "--rig"),
        (("rig", "run", "--chamber", "x"), "Invalid value for '--chamber'"),
        (("rig", "run", "--bogus"), "No such option: --bogus (see `punctures rig run --help`)"),
        (("record", "paper-dataset1"), "Missing option '--out'"),
        (("nosuch",), "No such command 'nosuch'"),
        (("rig", "run", "--chamber", "3", "--set", "inflate_ms=true"), "expected a number"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(args, needle):
    result = run(*args)
    assert result.returncode == 2
    assert needle in result.stderr
    assert "Traceback" not in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1


def test_unknown_field_in_a_protocol_file(tmp_path):
    path = tmp_path / "bad.yaml"
    path.write_text("delay_ms: 400\npulses: 3\n")
    result = run("rig", "run", "--chamber", "2", "--protocol", str(path))
    assert result.returncode == 2
    assert "protocol.pulses: unknown field" in result.stderr


def test_a_protocol_file_that_is_not_text(tmp_path):
    path = tmp_path / "binary.yaml"
    path.write_bytes(b"\xff\xfe\x00binary")
    result = run("rig", "run", "--chamber", "2", "--protocol", str(path))
    assert result.returncode == 2 and "not a UTF-8 text file" in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1


def test_datasets_list_of_a_named_catalog_that_does_not_exist(tmp_path):
    result = run("datasets", "list", "--catalog", str(tmp_path / "nosuch.yaml"))
    assert result.returncode == 2 and "nosuch.yaml" in result.stderr
