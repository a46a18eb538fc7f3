"""The physical condition of the actuator during an episode: punctures and tip contact.

On the simulated rig a condition is applied by the model; on a real rig a person sets it
(punctures a chamber with a needle, places the fixed object) and the recorder prompts.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from punctures.errors import InvalidInput
from punctures.recorder.kinds import N_CHAMBERS
from punctures.validate import check_int, check_range, from_mapping

# Needles used in the paper go up to 2.00 mm; beyond 5 mm the hole is as large as the
# chamber wall is thick and the chamber is simply open, not punctured.
MAX_DIAMETER_MM = 5.0


def check_chamber(field_name: str, chamber: Any, n_chambers: int = N_CHAMBERS) -> int:
    """A chamber number, 1 to n_chambers as in the paper's Fig. 2."""
    return check_int(field_name, chamber, 1, n_chambers)


@dataclass(frozen=True)
class Condition:
    """Which chambers are punctured (chamber -> hole diameter in mm) and whether the tip
    rests on a fixed object."""

    punctures: Mapping[int, float] = field(default_factory=dict)
    contact: bool = False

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

    def diameter_mm(self, chamber: int) -> float:
        """Puncture diameter of `chamber` in mm, 0 when it is intact."""
        return self.punctures.get(chamber, 0.0)

    @property
    def failed_chambers(self) -> tuple[int, ...]:
        return tuple(self.punctures)

    def to_dict(self) -> dict[str, Any]:
        return {"punctures": dict(self.punctures), "contact": self.contact}

    @classmethod
    def from_dict(cls, data: Any, where: str = "condition") -> Condition:
        return from_mapping(cls, data, where)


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
