"""How a serial rig is opened: `serial:PORT[?key=value&...]`, validated before any byte
is sent, so an impossible configuration is refused with the option that is wrong."""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from typing import Any

from punctures.errors import InvalidInput
from punctures.recorder.rig import DLPF_BANDWIDTHS_HZ, ImuConfig
from punctures.recorder.serial import codec
from punctures.validate import check_int, check_range

# MPX5050GP read by the Mega's 10-bit ADC (the same part the simulator models):
# counts = 1023 (0.018 kPa + 0.04).
PRESSURE_COUNTS_PER_KPA = 1023 * 0.018
PRESSURE_OFFSET_COUNTS = 1023 * 0.04
HX711_RATE_HZ = 80.0


@dataclass(frozen=True)
class SerialSettings:
    """Everything about a serial rig the host decides; the defaults suit the paper's rig."""

    port: str
    imu: ImuConfig = field(default_factory=ImuConfig)
    pressure: bool = True  # use the pressure sensors when the device has them
    pressure_period_ms: int = 2  # 500 Hz
    force: bool = True
    force_n_per_count: float = 4.56e-6  # load-cell calibration (HX711 gain 128)
    force_offset_counts: float = 8000.0  # tare
    heartbeat_timeout_ms: int = 500
    max_pulse_ms: int = 200
    max_inflate_ms: int = 2000
    pressure_limit_kpa: float = 45.0  # 0: no limit
    fill_ms: int = 150  # pre-inflation: inlet open per chamber (stops early at nominal)
    nominal_pressure_kpa: float = 20.0
    start_margin_ms: int = 150  # pulses are planned this far ahead of the device clock
    handshake_s: float = 4.0  # the Mega resets when the port opens: ~1.5 s of bootloader
    silence_s: float = 2.0  # no byte for this long (status comes every 0.1 s): device gone
    rig_id: str = ""

    def __post_init__(self) -> None:
        check_range("pressure_period_ms", self.pressure_period_ms, 1, 255, unit="ms")
        check_int(
            "heartbeat_timeout_ms",
            self.heartbeat_timeout_ms,
            codec.FW_MIN_HEARTBEAT_MS,
            codec.FW_MAX_HEARTBEAT_MS,
        )
        check_int("max_pulse_ms", self.max_pulse_ms, 1, codec.FW_MAX_PULSE_MS)
        check_int("max_inflate_ms", self.max_inflate_ms, self.max_pulse_ms, codec.FW_MAX_INFLATE_MS)
        check_range("pressure_limit_kpa", self.pressure_limit_kpa, 0.0, 50.0, unit="kPa")
        check_int("fill_ms", self.fill_ms, 1, self.max_inflate_ms)
        check_range(
            "nominal_pressure_kpa", self.nominal_pressure_kpa, 0.0, 45.0, low_inclusive=False
        )
        check_int("start_margin_ms", self.start_margin_ms, 20, 5000)
        check_range("handshake_s", self.handshake_s, 0.1, 60.0, unit="s")
        check_range("silence_s", self.silence_s, 0.2, 60.0, unit="s")

    @property
    def dlpf_cfg(self) -> int:
        return DLPF_BANDWIDTHS_HZ.index(self.imu.dlpf_hz) + 1

    @property
    def accel_fs_sel(self) -> int:
        return (2, 4, 8, 16).index(self.imu.accel_full_scale_g)

    @property
    def gyro_fs_sel(self) -> int:
        return (250, 500, 1000, 2000).index(self.imu.gyro_full_scale_dps)

    @property
    def pressure_limit_counts(self) -> int:
        if self.pressure_limit_kpa == 0:
            return 0
        return min(
            1023, round(self.pressure_limit_kpa * PRESSURE_COUNTS_PER_KPA + PRESSURE_OFFSET_COUNTS)
        )

    @property
    def nominal_counts(self) -> int:
        return round(self.nominal_pressure_kpa * PRESSURE_COUNTS_PER_KPA + PRESSURE_OFFSET_COUNTS)


_IMU_KEYS = {
    "rate_hz": "rate_hz",
    "accel_g": "accel_full_scale_g",
    "gyro_dps": "gyro_full_scale_dps",
    "dlpf_hz": "dlpf_hz",
}


CHAMBERS_OPTION = "chambers"


def parse_spec(spec: str) -> SerialSettings:
    """`serial:/dev/ttyACM0?rate_hz=500&accel_g=4` -> settings; errors name the option."""
    body = spec[len("serial:") :]
    port, _, query = body.partition("?")
    if not port:
        raise InvalidInput("--rig", f"{spec!r} names no port, for example serial:/dev/ttyACM0")
    imu: dict[str, Any] = {}
    other: dict[str, Any] = {}
    known = {f.name: f for f in fields(SerialSettings) if f.name not in ("port", "imu")}
    for item in filter(None, query.split("&")):
        key, sep, value = item.partition("=")
        if not sep:
            raise InvalidInput("--rig", f"option {item!r} is not KEY=VALUE")
        if key == CHAMBERS_OPTION:
            _check_chambers(value)
        elif key in _IMU_KEYS:
            imu[_IMU_KEYS[key]] = _number(key, value)
        elif key in known:
            kind = known[key].type
            if kind == "bool":
                if value not in ("0", "1", "true", "false"):
                    raise InvalidInput(f"--rig {key}", f"expected 0 or 1, got {value!r}")
                other[key] = value in ("1", "true")
            elif kind == "str":
                other[key] = value
            else:
                other[key] = _number(key, value)
        else:
            options = ", ".join([*_IMU_KEYS, *known, CHAMBERS_OPTION])
            raise InvalidInput("--rig", f"unknown serial option {key!r}; known: {options}")
    try:
        return SerialSettings(port=port, imu=ImuConfig(**imu), **other)
    except InvalidInput as err:
        raise InvalidInput(f"--rig {err.field}", err.message) from None


def _check_chambers(value: str) -> None:
    """The serial rig's chamber count is its firmware's: `chambers=7` says so, any other
    count is refused (the simulated rig has others: `--rig sim:chambers=N`)."""
    if value != str(codec.N_CHAMBERS):
        raise InvalidInput(
            "--rig chambers",
            f"the serial rig's firmware drives {codec.N_CHAMBERS} chambers (a valve pair each), "
            f"not {value}; record other actuators on the simulated rig, --rig sim:chambers={value}",
        )


def _number(key: str, value: str) -> int | float:
    try:
        x = float(value)
    except ValueError:
        raise InvalidInput(f"--rig {key}", f"expected a number, got {value!r}") from None
    return int(x) if x.is_integer() else x
