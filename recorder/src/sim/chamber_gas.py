"""One chamber's gas over one step, compiled: its line, its internal channel, its cavity.

A chamber is two gas volumes in series (docs/simulator.md, section 1): the *line* on
the valves' side (the tubing from the connector and the connector's bores, rigid), where
its inlet and exhaust valves sit, and the *cavity* (the chamber itself, which balloons),
where a puncture sits, joined by the actuator's internal air channel. The channel of a
chamber further from the base is longer, so its cavity fills and empties more slowly
through it: a pulse's air reaches a tip chamber's cavity later and more gradually than
a base chamber's.

Why the step is linearly implicit: the line is small and rigid, and the channel and an
open valve couple it to its neighbours with time constants of a fraction of a
millisecond, far below the 1 ms step, where an explicit step oscillates and diverges.
Each flow is linearised about the step's start (its value and its slopes in the two
pressures) and both pressures are solved together: backward Euler on the linearisation,
one 2 x 2 system. A choked valve's flow does not depend on the pressure downstream, so
its slope is 0 and it enters as it is; a nearly balanced flow enters implicitly and
settles without overshoot.

`orifice_flow` is the orifice model of `pneumatics.py` for one orifice, with its slopes
(its constants from `pneumatics.Orifice`); the step loop (`steploop.integrate`) and the closed-loop hold (`closed_loop.py`) both call
`chamber_step`.
"""

from __future__ import annotations

import math

import numba
import numpy as np

# Entry and exit losses of the channel: a sudden contraction (0.5 velocity heads) and a
# sudden expansion into the chamber (1.0), Idelchik's values for sharp edges.
MINOR_LOSS = 1.5
# Where Blasius' turbulent friction factor 0.316 Re^-1/4 overtakes the laminar 64 / Re:
# the larger of the two is used, so the friction is continuous in the flow.
RE_BLASIUS = (64.0 / 0.316) ** (4.0 / 3.0)


@numba.njit(cache=True, error_model="numpy")
def orifice_flow(
    p_a: float, p_b: float, cda: float, orifice: np.ndarray
) -> tuple[float, float, float]:  # pragma: no cover - compiled
    """Mass flow from side a to side b (kg/s, negative from b to a) through an orifice
    of effective area `cda`, and its slopes in `p_a` and in `p_b`; `orifice` holds the
    constants of `pneumatics.Orifice.constants`."""
    critical, choked, subsonic, e1, e2, laminar_ratio, laminar = orifice
    if p_a >= p_b:
        p_up, p_dn, sign = p_a, p_b, 1.0
    else:
        p_up, p_dn, sign = p_b, p_a, -1.0
    r = p_dn / p_up
    if r > laminar_ratio:
        f = laminar * (1.0 - r)
        df = -laminar
    elif r <= critical:
        f = choked
        df = 0.0
    else:
        root = math.sqrt(max(r**e1 - r**e2, 0.0))
        f = subsonic * root
        df = subsonic * (e1 * r ** (e1 - 1.0) - e2 * r ** (e2 - 1.0)) / (2.0 * root)
    m = cda * p_up * f
    d_dn = cda * df  # of |m| in the downstream pressure (<= 0)
    d_up = cda * (f - r * df)  # of |m| in the upstream pressure (>= 0)
    if sign > 0.0:
        return m, d_up, d_dn
    return -m, -d_dn, -d_up


@numba.njit(cache=True, error_model="numpy")
def channel_flow(
    p_a: float, p_b: float, length: float, diameter: float, viscosity: float, rt: float
) -> tuple[float, float]:  # pragma: no cover - compiled
    """Mass flow from side a to side b through a channel of `length` and `diameter` (m),
    and its slope in `p_a - p_b`.

    Incompressible pipe flow (the channel's Mach number stays below 0.3 over the
    physical ranges): the pressure drop is (f L / d + MINOR_LOSS) rho v^2 / 2 with the
    friction factor f the larger of the laminar 64 / Re and Blasius' 0.316 Re^-1/4, and
    the air's density that of the mean of the two pressures.
    """
    drop = abs(p_a - p_b)
    rho = 0.5 * (p_a + p_b) / rt
    area = math.pi * diameter * diameter / 4.0
    r_lam = 32.0 * viscosity * length / (diameter * diameter)  # Pa per m/s (Poiseuille)
    k_minor = MINOR_LOSS * rho / 2.0  # Pa per (m/s)^2
    if drop == 0.0:
        return 0.0, rho * area / r_lam
    v = 2.0 * drop / (r_lam + math.sqrt(r_lam * r_lam + 4.0 * k_minor * drop))
    slope = r_lam + 2.0 * k_minor * v  # d drop / d v
    if rho * v * diameter / viscosity > RE_BLASIUS:
        # Newton from the laminar speed, which is above the root: the drop is convex and
        # rising in v, so the iterates fall monotonically onto it.
        a = 0.158 * (rho * diameter / viscosity) ** -0.25 * (length / diameter) * rho
        for _ in range(30):
            slope = 1.75 * a * v**0.75 + 2.0 * k_minor * v
            step = (a * v**1.75 + k_minor * v * v - drop) / slope
            v -= step
            if abs(step) <= 1e-12 * v:
                break
        slope = 1.75 * a * v**0.75 + 2.0 * k_minor * v
    m = rho * area * v
    return (m if p_a > p_b else -m), rho * area / slope


@numba.njit(cache=True, error_model="numpy")
def chamber_step(
    cavity: float,
    line: float,
    supply: float,
    inlet_cda: float,
    exhaust_cda: float,
    leak_cda: float,
    p_atm: float,
    cavity_capacity: float,
    line_capacity: float,
    channel_length: float,
    channel_diameter: float,
    viscosity: float,
    rt: float,
    dt: float,
    orifice: np.ndarray,
) -> tuple[float, float, float]:  # pragma: no cover - compiled
    """The cavity's and the line's absolute pressures after one step of `dt`, and the
    mass flow the inlet took from the supply over it.

    Capacities are in kg/Pa, the change of each volume's air mass per pascal (the
    cavity's includes its ballooning); effective areas are 0 for a closed valve or an
    intact wall.
    """
    f_line = 0.0  # net inflows at the step's start, kg/s
    f_cav = 0.0
    s_line = 0.0  # d(net outflow) / d(own pressure), >= 0
    s_cav = 0.0
    m_in = 0.0
    d_in = 0.0
    if inlet_cda > 0.0:
        m_in, _, d_in = orifice_flow(supply, line, inlet_cda, orifice)
        f_line += m_in
        s_line -= d_in
    if exhaust_cda > 0.0:
        m, d_out, _ = orifice_flow(line, p_atm, exhaust_cda, orifice)
        f_line -= m
        s_line += d_out
    if leak_cda > 0.0:
        m, d_out, _ = orifice_flow(cavity, p_atm, leak_cda, orifice)
        f_cav -= m
        s_cav += d_out
    m_ch, g = channel_flow(line, cavity, channel_length, channel_diameter, viscosity, rt)
    f_line -= m_ch
    f_cav += m_ch
    # (c_l / dt + s_l + g) d_line - g d_cav = f_line
    # -g d_line + (c_c / dt + s_c + g) d_cav = f_cav
    a_line = line_capacity / dt + s_line + g
    a_cav = cavity_capacity / dt + s_cav + g
    det = a_line * a_cav - g * g
    d_line = (f_line * a_cav + g * f_cav) / det
    d_cav = (a_line * f_cav + g * f_line) / det
    return cavity + d_cav, line + d_line, m_in + d_in * d_line
