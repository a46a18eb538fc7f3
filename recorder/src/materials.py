"""The elastomers an actuator may be cast from, with the figures their makers publish.

A rig profile (calibrated or not) describes the paper's actuator, cast in Ecoflex 00-50.
A condition's `elastomer` names another material; the simulator scales the profile's
values by the ratios of this table (`Material.relative_to`), so a grade composes with any
profile instead of replacing its fitted values (docs/simulator.md, "Conditions").

Ecoflex figures: Smooth-On's Ecoflex Series technical bulletin (ASTM D412 die C for the
100 % modulus and elongation, ASTM D-2240 Shore 00, ASTM D-1475 specific gravity).
Gelatin: a 10-15 wt % gelatin hydrogel of the kind cast into biodegradable soft
actuators, Young's modulus about 20 kPa (reported values span 10-40 kPa with the
concentration and the bloom of the gelatin) and density 1.05 g/mL (mostly water).
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

PSI_KPA = 6.894757


@dataclass(frozen=True)
class Material:
    """Published figures of one elastomer and the small-strain Young's modulus they give."""

    label: str
    shore_00: float | None  # hardness on the Shore 00 scale (None: not published)
    modulus_100_kpa: float | None  # engineering stress at 100 % strain (secant modulus)
    youngs_kpa: float  # small-strain Young's modulus
    specific_gravity: float  # g/mL
    elongation_pct: float | None  # elongation at break

    def relative_to(self, other: Material) -> MaterialRatios:
        """How this material changes the physics of an actuator cast in `other`."""
        stiffness = self.youngs_kpa / other.youngs_kpa
        density = self.specific_gravity / other.specific_gravity
        return MaterialRatios(
            stiffness=stiffness,
            density=density,
            # The same loss factor keeps each mode's damping ratio: a stiffness-
            # proportional coefficient scales as 1 / omega, omega as sqrt(K / m).
            damping=math.sqrt(density / stiffness),
        )


@dataclass(frozen=True)
class MaterialRatios:
    """Factors on a profile's values (docs/simulator.md, "Conditions")."""

    stiffness: float  # bending stiffness EI / L (and 1 / this on chamber compliance)
    density: float  # segment mass
    damping: float  # the Rayleigh coefficient beta

    @property
    def nominal(self) -> bool:
        return self.stiffness == 1.0 and self.density == 1.0


def _neo_hookean_youngs(modulus_100_kpa: float) -> float:
    """Small-strain E from the 100 % secant modulus of an incompressible neo-Hookean
    solid: nominal stress mu (lambda - lambda^-2) at lambda = 2 is 1.75 mu = 0.583 E."""
    return modulus_100_kpa / (1.75 / 3.0)


def _ecoflex(
    label: str, shore: float, modulus_psi: float, gravity: float, elongation: float
) -> Material:
    m100 = modulus_psi * PSI_KPA
    return Material(label, shore, m100, _neo_hookean_youngs(m100), gravity, elongation)


class Elastomer(enum.Enum):
    """The material an actuator is cast in (`condition.elastomer`)."""

    ECOFLEX_00_10 = "ecoflex-00-10"
    ECOFLEX_00_30 = "ecoflex-00-30"
    ECOFLEX_00_35 = "ecoflex-00-35"
    ECOFLEX_00_50 = "ecoflex-00-50"
    GELATIN = "gelatin"

    @property
    def material(self) -> Material:
        return MATERIALS[self]

    def ratios(self) -> MaterialRatios:
        """Factors on a profile's values; a profile describes an Ecoflex 00-50 actuator."""
        return self.material.relative_to(MATERIALS[PROFILE_ELASTOMER])


PROFILE_ELASTOMER = Elastomer.ECOFLEX_00_50  # the paper's actuator (section III-B)

MATERIALS: dict[Elastomer, Material] = {
    Elastomer.ECOFLEX_00_10: _ecoflex("Ecoflex 00-10", 10, 8.0, 1.04, 800),
    Elastomer.ECOFLEX_00_30: _ecoflex("Ecoflex 00-30", 30, 10.0, 1.07, 900),
    Elastomer.ECOFLEX_00_35: _ecoflex("Ecoflex 00-35 FAST", 35, 10.0, 1.07, 900),
    Elastomer.ECOFLEX_00_50: _ecoflex("Ecoflex 00-50", 50, 12.0, 1.07, 980),
    Elastomer.GELATIN: Material("gelatin hydrogel", None, None, 20.0, 1.05, None),
}
