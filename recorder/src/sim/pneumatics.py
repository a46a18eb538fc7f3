"""Compressible flow through orifices (valves, punctures) and the pump's supply curve.

The orifice model is the isentropic nozzle of ISO 6358 / Simscape: choked flow when the
downstream/upstream pressure ratio is below the critical ratio (0.528 for air), the
subsonic branch above it, and a linear (laminar) branch near a ratio of 1 where the
subsonic formula's slope is infinite. Flow scales with the effective area Cd * A, so
with the hole's diameter squared.
"""

from __future__ import annotations

import math

import numpy as np

from punctures.recorder.sim.params import GasParams, PneumaticParams


def circle_area_m2(diameter_mm: np.ndarray | float) -> np.ndarray | float:
    return math.pi * (np.asarray(diameter_mm) * 1e-3) ** 2 / 4.0


class Orifice:
    """The isentropic nozzle's constants for one gas; `chamber_gas.orifice_flow` computes
    the mass flow through an orifice of effective area `cda` (m^2) with them."""

    def __init__(self, gas: GasParams) -> None:
        g, rt = gas.gamma, gas.r_specific * gas.temperature_k
        self.critical_ratio = (2.0 / (g + 1.0)) ** (g / (g - 1.0))
        self._choked = math.sqrt(g / rt * (2.0 / (g + 1.0)) ** ((g + 1.0) / (g - 1.0)))
        self._subsonic = math.sqrt(2.0 * g / (rt * (g - 1.0)))
        self._e1, self._e2 = 2.0 / g, (g + 1.0) / g
        self.laminar_ratio = gas.laminar_ratio
        r = gas.laminar_ratio
        # Slope of the subsonic branch's value at the laminar ratio, continued linearly to 0.
        self._laminar = self._subsonic * math.sqrt(r**self._e1 - r**self._e2) / (1.0 - r)

    def constants(self) -> np.ndarray:
        """What `chamber_gas.orifice_flow` computes with, in the order it reads them."""
        return np.array(
            [
                self.critical_ratio,
                self._choked,
                self._subsonic,
                self._e1,
                self._e2,
                self.laminar_ratio,
                self._laminar,
            ]
        )


def channel_lengths_m(segment_length_m: np.ndarray, lead_mm: float) -> np.ndarray:
    """Each chamber's internal channel (K,), m: from the air inlet at the base, past the
    chambers below it, to the middle of its own."""
    length = np.asarray(segment_length_m, dtype=np.float64)
    return lead_mm * 1e-3 + np.cumsum(length) - length / 2.0


# A chamber cast so small that its line would fill it (a unit drawn at the far end of a
# large volume spread) keeps this share of its volume as its cavity.
MIN_CAVITY_SHARE = 0.1


def split_volume(volume_m3: np.ndarray, pneu: PneumaticParams) -> tuple[np.ndarray, np.ndarray]:
    """Each chamber's volume (at 0 kPa gauge, its line included) as its cavity's and its
    line's: the line is the tubing, the same for every chamber; the cavity the rest."""
    pneu.check_line()
    volume = np.asarray(volume_m3, dtype=np.float64)
    line = np.minimum(pneu.line_volume_ml * 1e-6, (1.0 - MIN_CAVITY_SHARE) * volume)
    return volume - line, line


def pump_mass_flow(p_supply: np.ndarray, pneu: PneumaticParams, gas: GasParams) -> np.ndarray:
    """A diaphragm pump's linear curve: free flow at 0 kPa gauge, none at stall."""
    rho_atm = gas.p_atm / (gas.r_specific * gas.temperature_k)
    q_max = pneu.pump_flow_lpm * 1e-3 / 60.0  # m^3/s
    load = (p_supply - gas.p_atm) / (pneu.pump_stall_kpa * 1e3)
    return rho_atm * q_max * np.clip(1.0 - load, 0.0, 1.0)
