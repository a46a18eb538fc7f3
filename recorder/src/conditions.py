"""The physical condition of the actuator during an episode: punctures and tip contact,
and on the simulated rig the material, loads, temperature and IMU mount.

On the simulated rig a condition is applied by the model; on a real rig a person sets it
(punctures a chamber with a needle, places the fixed object) and the recorder prompts.
The options beyond punctures and contact (`condition_options`, `materials`) are the
simulator's: a plan that uses them records on the simulated rig only.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from typing import Any

from punctures.errors import InvalidInput
from punctures.recorder.condition_options import (
    ContactMotion,
    ImuMount,
    PunctureGrowth,
    TemperatureDrift,
    TipLoad,
    option_dict,
)
from punctures.recorder.kinds import MAX_CHAMBERS
from punctures.recorder.materials import PROFILE_ELASTOMER, Elastomer
from punctures.validate import check_int, check_range, from_mapping

# The simulator's options: field -> its dataclass (built from a plan's mapping).
OPTIONS: dict[str, type] = {
    "puncture_growth": PunctureGrowth,
    "tip_load": TipLoad,
    "contact_motion": ContactMotion,
    "temperature": TemperatureDrift,
    "imu_mount": ImuMount,
}

# Needles used in the paper go up to 2.00 mm; beyond 5 mm the hole is as large as the
# chamber wall is thick and the chamber is simply open, not punctured.
MAX_DIAMETER_MM = 5.0


def check_chamber(field_name: str, chamber: Any, n_chambers: int = MAX_CHAMBERS) -> int:
    """A chamber number, 1 to n_chambers as in the paper's Fig. 2 (by default any
    actuator's: the rig a condition is applied on refuses chambers it does not have)."""
    return check_int(field_name, chamber, 1, n_chambers)


@dataclass(frozen=True)
class Condition:
    """Which chambers are punctured (chamber -> hole diameter in mm), whether the tip
    rests on a fixed object, and the simulator's options (module docstring): the
    actuator's elastomer, a puncture that grows, a load on the tip, an object that
    moves, a temperature drift, a shifted IMU mount. An option left at None is absent."""

    punctures: Mapping[int, float] = field(default_factory=dict)
    contact: bool = False
    elastomer: Elastomer = PROFILE_ELASTOMER
    puncture_growth: PunctureGrowth | None = None
    tip_load: TipLoad | None = None
    contact_motion: ContactMotion | None = None
    temperature: TemperatureDrift | None = None
    imu_mount: ImuMount | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.punctures, Mapping):
            raise InvalidInput(
                "punctures", "expected a mapping of chamber number to diameter in mm"
            )
        clean: dict[int, float] = {}
        for chamber, diameter in self.punctures.items():
            c = check_chamber("punctures.chamber", chamber)
            d = check_range(
                f"punctures.{c}", diameter, 0.0, MAX_DIAMETER_MM, low_inclusive=False, unit="mm"
            )
            clean[c] = d
        object.__setattr__(self, "punctures", dict(sorted(clean.items())))
        if not isinstance(self.contact, bool):
            raise InvalidInput("contact", f"expected true or false, got {self.contact!r}")
        object.__setattr__(self, "elastomer", _elastomer(self.elastomer))
        for name, cls in OPTIONS.items():
            value = getattr(self, name)
            if value is not None and not isinstance(value, cls):
                object.__setattr__(self, name, from_mapping(cls, value, name))
        self._check_together()

    def _check_together(self) -> None:
        growth = self.puncture_growth
        if growth is not None:
            if not self.punctures:
                raise InvalidInput(
                    "puncture_growth", "no puncture to grow; list it under punctures"
                )
            for c, d in self.punctures.items():
                if d > growth.max_mm:
                    raise InvalidInput(
                        "puncture_growth.max_mm",
                        f"{growth.max_mm:g} mm is below chamber {c}'s {d:g} mm puncture; "
                        "give a maximum at least as large as every puncture",
                    )
        if self.contact_motion is not None and not self.contact:
            raise InvalidInput(
                "contact_motion",
                "the object can only move when the tip rests on it; set contact: true",
            )

    def diameter_mm(self, chamber: int) -> float:
        """Puncture diameter of `chamber` in mm, 0 when it is intact."""
        return self.punctures.get(chamber, 0.0)

    @property
    def failed_chambers(self) -> tuple[int, ...]:
        return tuple(self.punctures)

    @property
    def simulator_only(self) -> tuple[str, ...]:
        """The options set that only the simulated rig can apply."""
        names = [name for name in OPTIONS if getattr(self, name) is not None]
        if self.elastomer is not PROFILE_ELASTOMER:
            names.insert(0, "elastomer")
        return tuple(names)

    @property
    def varies(self) -> bool:
        """Whether some option changes from one episode of the block to the next."""
        return (
            self.puncture_growth is not None
            or (self.tip_load is not None and self.tip_load.end_force_n is not None)
            or (self.contact_motion is not None and self.contact_motion.end_shift_mm is not None)
            or (self.temperature is not None and self.temperature.end_offset_k is not None)
        )

    def at(self, position: int, count: int) -> Condition:
        """The condition applied to the block's episode `position` (0-based, recording
        order) of `count`: grown punctures, ramps at their value. Without anything that
        varies, the condition itself."""
        if not self.varies:
            return self
        fraction = position / (count - 1) if count > 1 else 0.0
        growth = self.puncture_growth
        punctures = (
            {c: growth.grown(d, position) for c, d in self.punctures.items()}
            if growth is not None
            else self.punctures
        )
        return replace(
            self,
            punctures=punctures,
            puncture_growth=None,
            tip_load=self.tip_load.at(fraction) if self.tip_load else None,
            contact_motion=self.contact_motion.at(fraction) if self.contact_motion else None,
            temperature=self.temperature.at(fraction) if self.temperature else None,
        )

    def to_dict(self) -> dict[str, Any]:
        """Punctures and contact, and the options that are set (none: the form of
        recordings made before there were options)."""
        out: dict[str, Any] = {"punctures": dict(self.punctures), "contact": self.contact}
        if self.elastomer is not PROFILE_ELASTOMER:
            out["elastomer"] = self.elastomer.value
        for name in OPTIONS:
            value = getattr(self, name)
            if value is not None:
                out[name] = option_dict(value)
        return out

    @classmethod
    def from_dict(cls, data: Any, where: str = "condition") -> Condition:
        return from_mapping(cls, data, where)


def _elastomer(value: Any) -> Elastomer:
    if isinstance(value, Elastomer):
        return value
    try:
        return Elastomer(value)
    except ValueError:
        names = ", ".join(e.value for e in Elastomer)
        raise InvalidInput("elastomer", f"{value!r} is not one of {names}") from None


def parse_puncture(spec: str) -> tuple[int, float]:
    """Parse the CLI form `CHAMBER:DIAMETER_MM`, for example `3:1.06`."""
    chamber, sep, diameter = spec.partition(":")
    if not sep:
        raise InvalidInput("--puncture", f"{spec!r} is not CHAMBER:DIAMETER_MM, for example 3:1.06")
    try:
        c, d = int(chamber), float(diameter)
    except ValueError:
        raise InvalidInput(
            "--puncture", f"{spec!r} is not CHAMBER:DIAMETER_MM, for example 3:1.06"
        ) from None
    c = check_chamber("--puncture chamber", c)
    d = check_range("--puncture diameter", d, 0.0, MAX_DIAMETER_MM, low_inclusive=False, unit="mm")
    return c, d
