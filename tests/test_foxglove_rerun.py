"""`rerun mcap convert` on a recording's ROS 2 copy gives plottable series.

Runs the installed `rerun` CLI (rerun-sdk's, pinned) on `punctures recordings ros2`'s
output and reads the .rrd back: the IMU is a `Scalars` series of six values per sample
(rerun's own names `gyroscope/x` ... `accelerometer/z`) equal to the toolkit's SI values,
each chamber's pressure a `Measurements` series in Pa, the tip force and the valves'
states `Scalars` series, all on the recording's wall-clock log times. The recording
itself converts to protobuf struct columns only (the reason for the copy).
"""

from __future__ import annotations

import json
import os
import subprocess
from pathlib import Path

import numpy as np
import pytest
from recorder_helpers import cli_output, rerun_binary, write_plan

from punctures.recorder import messages as msg
from punctures.recorder import units
from punctures.recorder.session_reader import decode_channel, read_session
from punctures.viewer.readback import read_rrd

PLAN = """\
name: tiny
protocol: severity
blocks:
  - name: contact
    condition: {punctures: {2: 1.3}, contact: true}
    chambers: [2]
    repetitions: 1
"""


def _convert(mcap: Path, rrd: Path) -> None:
    env = {**os.environ, "RERUN_ANALYTICS": "off"}
    done = subprocess.run(
        [rerun_binary(), "mcap", "convert", str(mcap), "-o", str(rrd)],
        capture_output=True,
        text=True,
        env=env,
        timeout=120,
        check=False,
    )
    assert done.returncode == 0, done.stderr


@pytest.fixture(scope="module")
def session(tmp_path_factory: pytest.TempPathFactory) -> Path:
    tmp = tmp_path_factory.mktemp("rerun")
    code, _, err = cli_output(["record", str(write_plan(tmp, PLAN)), "--out", str(tmp / "rec")])
    assert code == 0, err
    return tmp / "rec" / "session-0001.mcap"


def test_the_ros2_copy_converts_to_plottable_series(session: Path, tmp_path: Path) -> None:
    out = tmp_path / "ros2.mcap"
    code, stdout, err = cli_output(
        ["recordings", "ros2", str(session), "--out", str(out), "--json"]
    )
    assert code == 0, err
    copied = json.loads(stdout)
    assert copied["copy"] == str(out) and copied["messages"]["/imu"] > 0
    rrd = tmp_path / "ros2.rrd"
    _convert(out, rrd)
    data = read_rrd(rrd)
    read = read_session(session)
    offset = read.scan.clock_offset_ns

    imu_ch = read.channel("/imu")
    imu = decode_channel(imu_ch, msg.IMU)
    si = units.imu_si(imu)
    rows = np.array(data["/imu"].values["Scalars:scalars"])
    assert rows.shape == (len(imu), 6)
    names = data["/imu"].values["SeriesLines:names"][0]
    assert names[0] == "gyroscope/x" and names[3] == "accelerometer/x"
    np.testing.assert_allclose(rows[:, :3], si[3:].T, rtol=1e-12)  # rad/s
    np.testing.assert_allclose(rows[:, 3:], si[:3].T, rtol=1e-12)  # m/s^2
    log = data["/imu"].time("message_log_time")
    assert np.array_equal(log, np.sort(imu_ch.log_time) + offset)  # type: ignore[union-attr]
    assert log[0] > 1_600_000_000 * 10**9  # a date, not 1970

    kpa = units.pressure_kpa(decode_channel(read.channel("/pressure"), msg.pressure_layout(7)))
    for c in range(1, 8):
        entity = data[f"/pressure/chamber_{c}"]
        pa = np.array([v[0] for v in entity.values["Measurements:values"]])
        np.testing.assert_allclose(pa, kpa[:, c - 1] * 1e3, rtol=1e-12)
        assert entity.values["Measurements:units"][0] == ["Pa"]

    newton = units.force_n(decode_channel(read.channel("/tip_force"), msg.FORCE))
    np.testing.assert_allclose(data["/tip_force/effort"].scalars(), newton, rtol=1e-12)

    valves = np.array(data["/valves/position"].values["Scalars:scalars"])
    events = decode_channel(read.channel("/valves"), msg.VALVE)
    assert valves.shape == (len(events), 14)
    assert set(np.unique(valves)) <= {0.0, 1.0} and valves.max() == 1.0
    assert valves[-1].sum() == 0  # every valve shut at the episode's end

    # the recording as it is: struct columns, nothing to plot
    plain = tmp_path / "plain.rrd"
    _convert(session, plain)
    assert "Scalars:scalars" not in read_rrd(plain)["/imu"].values


def test_ros2_refuses_bad_input(session: Path, tmp_path: Path) -> None:
    out = tmp_path / "taken.mcap"
    out.write_bytes(b"keep")
    code, _, err = cli_output(["recordings", "ros2", str(session), "--out", str(out)])
    assert code == 2 and "exists; give a new file" in err and out.read_bytes() == b"keep"
    code, _, err = cli_output(["recordings", "ros2", str(tmp_path), "--out", str(tmp_path / "x")])
    assert code == 2 and "no such session file" in err
    text = tmp_path / "notes.mcap"
    text.write_text("not a recording")
    code, _, err = cli_output(["recordings", "ros2", str(text), "--out", str(tmp_path / "y")])
    assert code == 2 and not (tmp_path / "y").exists()
