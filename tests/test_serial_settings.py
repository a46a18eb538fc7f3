"""Opening a serial rig: the spec's options and the host's refusals before sending."""

from __future__ import annotations

import pytest

from punctures.errors import InvalidInput
from punctures.recorder.serial.settings import parse_spec


def test_options_parse() -> None:
    s = parse_spec("serial:/dev/ttyACM0?rate_hz=500&accel_g=4&max_pulse_ms=50&force=0")
    assert s.port == "/dev/ttyACM0" and s.imu.rate_hz == 500 and s.imu.accel_full_scale_g == 4
    assert s.max_pulse_ms == 50 and s.force is False
    assert s.dlpf_cfg == 2 and s.accel_fs_sel == 1


@pytest.mark.parametrize(
    ("spec", "field"),
    [
        ("serial:/dev/x?rate_hz=333", "--rig imu.rate_hz"),
        ("serial:/dev/x?accel_g=3", "--rig imu.accel_full_scale_g"),
        ("serial:/dev/x?gyro_dps=100", "--rig imu.gyro_full_scale_dps"),
        ("serial:/dev/x?max_pulse_ms=5000", "--rig max_pulse_ms"),
        ("serial:/dev/x?heartbeat_timeout_ms=10", "--rig heartbeat_timeout_ms"),
        ("serial:/dev/x?bogus=1", "--rig"),
    ],
)
def test_impossible_configuration_is_refused(spec: str, field: str) -> None:
    with pytest.raises(InvalidInput) as err:
        parse_spec(spec)
    assert err.value.field == field
