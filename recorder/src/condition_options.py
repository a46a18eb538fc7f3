"""The simulator's conditions beyond punctures and contact (docs/simulator.md, "Conditions").

Each is one mapping of a block's `condition:` in a plan. A quantity that changes over a
campaign is given at the block's first episode (`force_n`) and, optionally, at its last
(`end_force_n`), and moves linearly between them in the block's recording order; a
growing puncture grows by a fixed amount per episode up to a maximum. `at(fraction)`
(or `PunctureGrowth.grown`) resolves one episode's value, so every episode of a
recording is labelled with what was applied to it. Quantities that change within an
episode (an oscillating load, an object that moves) run on the rig clock.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any

from punctures.errors import InvalidInput
from punctures.validate import check_range

MAX_TIP_LOAD_N = 0.5  # a 50 g weight: beyond it the actuator hangs straight at any pressure
MAX_LOAD_HZ = 50.0  # well above the first bending mode (6-25 Hz)
MAX_SHIFT_MM = 10.0  # the object's placement: the preload range of docs/simulator.md
MAX_MOTION_MM = 5.0
MAX_MOTION_HZ = 20.0
MAX_TEMPERATURE_K = 15.0  # 5-35 °C around the lab's 20 °C (gas.temperature_k's range)
MAX_IMU_OFFSET_MM = 50.0  # inside the shortest actuator of the model's range (56 mm)


def _ramp(start: float, end: float | None, fraction: float) -> float:
    return start if end is None else start + (end - start) * fraction


def _end(name: str, value: float | None, low: float, high: float, unit: str) -> float | None:
    return None if value is None else check_range(name, value, low, high, unit=unit)


@dataclass(frozen=True)
class PunctureGrowth:
    """Every puncture of the block widens by `mm_per_episode` after each episode (a
    needle hole tearing under repeated inflation), up to `max_mm`."""

    mm_per_episode: float
    max_mm: float

    def __post_init__(self) -> None:
        from punctures.recorder.conditions import MAX_DIAMETER_MM

        rate = check_range(
            "mm_per_episode", self.mm_per_episode, 0.0, 0.5, low_inclusive=False, unit="mm"
        )
        top = check_range(
            "max_mm", self.max_mm, 0.0, MAX_DIAMETER_MM, low_inclusive=False, unit="mm"
        )
        object.__setattr__(self, "mm_per_episode", rate)
        object.__setattr__(self, "max_mm", top)

    def grown(self, diameter_mm: float, episodes_before: int) -> float:
        return min(diameter_mm + self.mm_per_episode * episodes_before, self.max_mm)


@dataclass(frozen=True)
class TipLoad:
    """A vertical force on the tip, downward positive (a cable or a pushing object: its
    inertia is not the actuator's), `force_n` at the block's start, `end_force_n` at its
    end, plus `amplitude_n` at `frequency_hz` on the rig clock."""

    force_n: float = 0.0
    end_force_n: float | None = None
    amplitude_n: float = 0.0
    frequency_hz: float = 1.0

    def __post_init__(self) -> None:
        top, unit = MAX_TIP_LOAD_N, "N (a 50 g weight)"
        object.__setattr__(
            self, "force_n", check_range("force_n", self.force_n, -top, top, unit=unit)
        )
        end = _end("end_force_n", self.end_force_n, -top, top, unit)
        object.__setattr__(self, "end_force_n", end)
        object.__setattr__(
            self, "amplitude_n", check_range("amplitude_n", self.amplitude_n, 0.0, top, unit=unit)
        )
        hz = check_range(
            "frequency_hz", self.frequency_hz, 0.0, MAX_LOAD_HZ, low_inclusive=False, unit="Hz"
        )
        object.__setattr__(self, "frequency_hz", hz)

    def at(self, fraction: float) -> TipLoad:
        return replace(
            self, force_n=_ramp(self.force_n, self.end_force_n, fraction), end_force_n=None
        )


@dataclass(frozen=True)
class ContactMotion:
    """The fixed object moves: `shift_mm` towards the actuator at the block's start,
    `end_shift_mm` at its end, plus `amplitude_mm` at `frequency_hz` on the rig clock
    (a table that vibrates, an object that is pushed)."""

    shift_mm: float = 0.0
    end_shift_mm: float | None = None
    amplitude_mm: float = 0.0
    frequency_hz: float = 1.0

    def __post_init__(self) -> None:
        top = MAX_SHIFT_MM
        object.__setattr__(
            self, "shift_mm", check_range("shift_mm", self.shift_mm, -top, top, unit="mm")
        )
        end = _end("end_shift_mm", self.end_shift_mm, -top, top, "mm")
        object.__setattr__(self, "end_shift_mm", end)
        amp = check_range("amplitude_mm", self.amplitude_mm, 0.0, MAX_MOTION_MM, unit="mm")
        object.__setattr__(self, "amplitude_mm", amp)
        hz = check_range(
            "frequency_hz", self.frequency_hz, 0.0, MAX_MOTION_HZ, low_inclusive=False, unit="Hz"
        )
        object.__setattr__(self, "frequency_hz", hz)

    def at(self, fraction: float) -> ContactMotion:
        shift = _ramp(self.shift_mm, self.end_shift_mm, fraction)
        return replace(self, shift_mm=shift, end_shift_mm=None)


@dataclass(frozen=True)
class TemperatureDrift:
    """The actuator and its air `offset_k` warmer than the lab's nominal temperature at
    the block's start, `end_offset_k` at its end."""

    offset_k: float = 0.0
    end_offset_k: float | None = None

    def __post_init__(self) -> None:
        top, unit = MAX_TEMPERATURE_K, "K from the lab's 20 °C"
        object.__setattr__(
            self, "offset_k", check_range("offset_k", self.offset_k, -top, top, unit=unit)
        )
        object.__setattr__(
            self, "end_offset_k", _end("end_offset_k", self.end_offset_k, -top, top, unit)
        )

    def at(self, fraction: float) -> TemperatureDrift:
        offset = _ramp(self.offset_k, self.end_offset_k, fraction)
        return TemperatureDrift(offset)


@dataclass(frozen=True)
class ImuMount:
    """The IMU board glued `offset_mm` from the tip towards the base, its axes turned by
    the rotation vector `rotation_deg` (x, y, z, degrees) from the design's."""

    offset_mm: float = 0.0
    rotation_deg: Sequence[float] = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        offset = check_range("offset_mm", self.offset_mm, 0.0, MAX_IMU_OFFSET_MM, unit="mm")
        object.__setattr__(self, "offset_mm", offset)
        rot = self.rotation_deg
        if isinstance(rot, (str, bytes)) or not isinstance(rot, Sequence) or len(rot) != 3:
            raise InvalidInput(
                "rotation_deg", f"expected three angles [x, y, z] in degrees, got {rot!r}"
            )
        angles = tuple(
            check_range(f"rotation_deg[{i}]", a, -180.0, 180.0, unit="deg")
            for i, a in enumerate(rot)
        )
        object.__setattr__(self, "rotation_deg", angles)


def option_dict(option: Any) -> dict[str, Any]:
    """An option as the plan and the labels write it: fields left at None are left out."""
    out: dict[str, Any] = {}
    for name, value in vars(option).items():
        if value is not None:
            out[name] = list(value) if isinstance(value, tuple) else value
    return out
