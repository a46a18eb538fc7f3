"""What any rig offers the recorder.

Two implementations stand behind this interface: the simulated rig
(`punctures.recorder.sim.SimulatedRig`, needs nothing) and the serial rig (an Arduino
Mega 2560 running the project's firmware). Everything above it, from the recorder to
the online diagnosis, is written against `Rig` only.

The contract, in the order a recording session uses it:

1. `describe()`: chambers, sensors, rates and the firmware or simulator version, stored
   with every recording.
2. `apply_condition(condition)`: which chambers are punctured, whether the tip rests on
   an object. The simulated rig applies it; a real rig cannot, so it reports
   `needs_operator` and the recorder prompts a person before calling it.
3. `pre_inflate()`: bring every chamber to the nominal pressure.
4. `run(protocol, chamber)`: perturb one chamber; the rig times the valves on its own
   clock and returns the `EpisodeStream` of what happened. `run_many` runs a list of
   episodes and may do so faster than one by one (the simulator vectorises).
5. `close()`: all valves closed, pump off, resources released. Rigs are context managers.

Beside them, `now_ns()` says where the rig clock is (every stream's time base), so a host
loop can place its own events (a failure, a decision) on the same clock as the samples.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Iterator, Sequence
from dataclasses import asdict, dataclass, field
from typing import TYPE_CHECKING, Any

from punctures.errors import InvalidInput
from punctures.recorder.conditions import Condition, check_chamber
from punctures.recorder.kinds import N_CHAMBERS
from punctures.recorder.protocols import Protocol
from punctures.recorder.streams import EpisodeStream

if TYPE_CHECKING:
    from punctures.recorder.hold import HoldStream

# MPU-6050 register choices (datasheet RM-MPU-6000A, registers 26-28): full-scale ranges
# and the digital low-pass bandwidths (accelerometer) for DLPF_CFG 1..6. With the DLPF on
# the internal sample rate is 1 kHz and the output rate is 1 kHz / (1 + SMPLRT_DIV).
ACCEL_FULL_SCALES_G = (2, 4, 8, 16)
GYRO_FULL_SCALES_DPS = (250, 500, 1000, 2000)
DLPF_BANDWIDTHS_HZ = (184, 94, 44, 21, 10, 5)
IMU_INTERNAL_RATE_HZ = 1000


@dataclass(frozen=True)
class ImuConfig:
    """How the MPU-6050 is configured: output rate, full scales, low-pass bandwidth."""

    rate_hz: float = 1000.0
    accel_full_scale_g: int = 2
    gyro_full_scale_dps: int = 250
    dlpf_hz: int = 94

    def __post_init__(self) -> None:
        divider = IMU_INTERNAL_RATE_HZ / float(self.rate_hz) if self.rate_hz else 0.0
        if not (1 <= divider <= 256 and abs(divider - round(divider)) < 1e-9):
            raise InvalidInput(
                "imu.rate_hz",
                f"{self.rate_hz!r} is not 1000 Hz / N for a whole N in [1, 256] "
                "(the MPU-6050 divides its 1 kHz internal rate), for example 1000, 500, 250, 100",
            )
        if self.accel_full_scale_g not in ACCEL_FULL_SCALES_G:
            raise InvalidInput(
                "imu.accel_full_scale_g",
                f"{self.accel_full_scale_g!r} is not one of {ACCEL_FULL_SCALES_G} g",
            )
        if self.gyro_full_scale_dps not in GYRO_FULL_SCALES_DPS:
            raise InvalidInput(
                "imu.gyro_full_scale_dps",
                f"{self.gyro_full_scale_dps!r} is not one of {GYRO_FULL_SCALES_DPS} deg/s",
            )
        if self.dlpf_hz not in DLPF_BANDWIDTHS_HZ:
            raise InvalidInput(
                "imu.dlpf_hz", f"{self.dlpf_hz!r} is not one of {DLPF_BANDWIDTHS_HZ} Hz"
            )

    @property
    def decimation(self) -> int:
        """Internal samples per output sample (1 + SMPLRT_DIV)."""
        return round(IMU_INTERNAL_RATE_HZ / self.rate_hz)

    @property
    def accel_lsb_per_g(self) -> float:
        return 32768.0 / self.accel_full_scale_g

    @property
    def gyro_lsb_per_dps(self) -> float:
        return 32768.0 / self.gyro_full_scale_dps


@dataclass(frozen=True)
class RigDescription:
    """Facts about a rig that every recording made on it must carry."""

    rig_id: str
    kind: str  # "sim" or "serial"
    version: str  # simulator or firmware version
    n_chambers: int = N_CHAMBERS
    imu: ImuConfig = field(default_factory=ImuConfig)
    pressure_rate_hz: float | None = None  # None: no pressure sensors
    force_rate_hz: float | None = None  # None: no tip-force sensor
    nominal_pressure_kpa: float = 20.0
    parameters: dict[str, Any] = field(default_factory=dict)  # simulator or firmware settings

    @property
    def has_pressure(self) -> bool:
        return self.pressure_rate_hz is not None

    @property
    def has_force(self) -> bool:
        return self.force_rate_hz is not None

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


@dataclass(frozen=True)
class EpisodeRequest:
    """One episode to run: a protocol on one chamber under a condition."""

    protocol: Protocol
    chamber: int
    condition: Condition = field(default_factory=Condition)


class Rig(ABC):
    """The interface between the recorder and a physical or simulated actuator."""

    #: True when conditions are set by a person (a real rig): the recorder must prompt
    #: and wait before `apply_condition`, which then only records what was set up.
    needs_operator: bool = False

    @abstractmethod
    def describe(self) -> RigDescription:
        """The rig's chambers, sensors, rates and versions."""

    @abstractmethod
    def apply_condition(self, condition: Condition) -> None:
        """Set (simulated) or acknowledge (real) punctures and tip contact."""

    @abstractmethod
    def pre_inflate(self) -> None:
        """Bring every chamber to the nominal pressure, then close all valves."""

    @abstractmethod
    def run(self, protocol: Protocol, chamber: int) -> EpisodeStream:
        """Run `protocol` on `chamber` under the current condition and return its stream."""

    @abstractmethod
    def now_ns(self) -> int:
        """The rig clock now, in nanoseconds: the time base of every stream the rig
        returns (sample, valve and episode times), so what a host notes at `now_ns()` sits
        on the same time line as the data. On the simulated rig it is the simulated clock,
        which moves only while the rig runs (the end of the last episode or hold); on a
        serial rig it is the firmware's clock, mapped from the host's by the clock fit."""

    def run_many(self, requests: Sequence[EpisodeRequest]) -> Iterator[EpisodeStream]:
        """Run episodes in order, yielding each stream as soon as it is complete.

        The default runs them one by one, applying each new condition and pre-inflating
        before every episode; the simulator overrides this to integrate many at once.
        """
        current: Condition | None = None
        for request in requests:
            if request.condition != current:
                self.apply_condition(request.condition)
                current = request.condition
            self.pre_inflate()
            yield self.run(request.protocol, request.chamber)

    def hold(self, targets_kpa: Sequence[float | None], duration_s: float) -> HoldStream:
        """Regulate every chamber to its target pressure (None: vent it and shut its
        inlet) for `duration_s` on the rig clock, and return pressures and tip force.

        An optional capability (failure recovery needs it): the rig's own firmware must
        close the pressure loop, a host cannot time on/off valves well enough. Successive
        calls continue one another; an episode or `pre_inflate` in between restarts from
        the pre-inflated state. Rigs that cannot do it refuse with this error.
        """
        raise InvalidInput(
            "--rig",
            f"the {self.describe().kind} rig does not support closed-loop pressure hold "
            "(its firmware has no pressure regulation); use --rig sim",
        )

    def close(self) -> None:  # noqa: B027 - a rig without resources has nothing to release
        """Close every valve, stop the pump, release the port."""

    def check_chamber(self, chamber: int) -> int:
        """`chamber` when this rig's actuator has it, else one error naming its count."""
        rig = self.describe()
        if isinstance(chamber, int) and not isinstance(chamber, bool) and chamber > rig.n_chambers:
            chamber_on_rig("chamber", chamber, rig)
        return check_chamber("chamber", chamber, rig.n_chambers)

    def check_condition(self, condition: Condition) -> Condition:
        """`condition` when every chamber it punctures is one this rig's actuator has."""
        for chamber in condition.failed_chambers:
            chamber_on_rig("punctures.chamber", chamber, self.describe())
        return condition

    def __enter__(self) -> Rig:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def chamber_on_rig(where: str, chamber: int, rig: RigDescription) -> int:
    """`chamber` when the actuator of `rig` has it; else `InvalidInput` at `where` naming
    the rig's chamber count (chamber 8 on a seven-chamber rig, for example)."""
    n = rig.n_chambers
    if not 1 <= chamber <= n:
        raise InvalidInput(
            where,
            f"chamber {chamber} does not exist on this rig: its actuator ({rig.kind} rig "
            f"{rig.rig_id}) has {n} chambers, 1 to {n}",
        )
    return chamber
