"""Closed-loop pressure hold: the simulated rig's firmware regulating every chamber.

The episode path (`engine.Integrator.run`) moves only the tested chamber's valves, on a
schedule. Failure recovery needs the other mode a real rig with pressure sensors has:
the firmware reads every chamber's pressure sensor and switches that chamber's inlet
and exhaust valves to hold a per-chamber target, for as long as the host asks, while the
tip presses on the fixed object and a puncture may open at any time.

The physics is the episode path's (docs/simulator.md sections 1-3, the same orifice,
pump, chamber and chain equations and the same BDF2 step), for one actuator over an
arbitrary time, with three additions (docs/simulator.md section 8):

- all fourteen valves move, each with its own dead times (opening and closing, from the
  rig unit) and first-order plunger lag; the pump feeds every open inlet from the one
  manifold, so a chamber that cannot be filled drains the supply of the others;
- a bang-bang regulator with hysteresis and lead, at `control_period_ms`, on the
  pressure sensor's quantised, noisy, sample-and-hold readings (what firmware sees);
- the BDF2 linear part is refreshed at the start of every call (targets change the
  pressure stiffening a lot over tens of seconds; within one call it is frozen).

State persists between calls, so a host can run a control loop by calling `advance`
with new targets every few tens of milliseconds.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from punctures.recorder.sim.chamber_gas import chamber_step
from punctures.recorder.sim.engine import Integrator
from punctures.recorder.sim.mechanics import absolute_angles, mass_matrix, tip_x
from punctures.recorder.sim.physics import RigUnit
from punctures.recorder.sim.pneumatics import (
    channel_lengths_m,
    circle_area_m2,
    pump_mass_flow,
    split_volume,
)
from punctures.validate import check_range

HISTORY_STEPS = 64  # valve command history kept for the dead times (64 ms at 1 ms)


@dataclass(frozen=True)
class RegulatorParams:
    """The firmware's pressure regulator (what a real rig's firmware would run).

    On/off valves cannot be throttled, so the regulator is bang-bang with hysteresis:
    an inlet opens when the reading falls `inlet_band_kpa` below the target and closes
    when the reading, extrapolated `lead_ms` ahead by its rate, reaches the target (the
    lead covers the valve's closing delay, ~4 ms, plunger travel, ~1.5 ms, and the lag of
    the averaged reading, ~3 ms, which would otherwise overshoot by ~2.5 kPa at a fill
    rate of ~300 kPa/s). The exhaust
    opens `exhaust_band_kpa` above the target and closes at it; the wider band keeps the
    two valves from fighting over the sensor's noise (0.08 kPa per sample, 0.04 kPa on
    the average of the last `average_samples` samples the regulator reads).
    """

    inlet_band_kpa: float = 0.2  # ~5 sigma of the averaged reading's noise
    exhaust_band_kpa: float = 0.4
    average_samples: int = 4  # the firmware averages its last 4 ADC samples (8 ms)
    lead_ms: float = 8.5  # closing delay 4 + travel 1.5 + the average's lag 3
    rate_window_ms: float = 10.0  # the rate estimate's baseline (noise / window)
    control_period_ms: float = 1.0  # 1 kHz loop

    def __post_init__(self) -> None:
        check_range("inlet_band_kpa", self.inlet_band_kpa, 0.0, 10.0, low_inclusive=False)
        check_range("exhaust_band_kpa", self.exhaust_band_kpa, 0.0, 10.0, low_inclusive=False)
        check_range("lead_ms", self.lead_ms, 0.0, 50.0)
        check_range("rate_window_ms", self.rate_window_ms, 1.0, 50.0)
        check_range("average_samples", self.average_samples, 1, 32)
        check_range("control_period_ms", self.control_period_ms, 1.0, 20.0)

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass
class HoldTraces:
    """True quantities of one `advance` call, at every integration step."""

    pressure_pa: np.ndarray  # (N, K) gauge
    force_n: np.ndarray  # (N,)
    measured_kpa: np.ndarray  # (N, K) the latest raw sensor sample (the regulator averages)
    inlet_cmd: np.ndarray  # (N, K) bool, as commanded (before dead times)
    exhaust_cmd: np.ndarray  # (N, K) bool


class ClosedLoopActuator:
    """One actuator under pressure regulation; `advance` integrates a stretch of time."""

    def __init__(
        self,
        integrator: Integrator,
        unit: RigUnit,
        nominal_kpa: float,
        punctures_mm: np.ndarray,
        contact: bool,
        regulator: RegulatorParams,
        rng: np.random.Generator,
    ) -> None:
        p = integrator.params
        self.integ, self.unit, self.reg, self.rng = integrator, unit, regulator, rng
        self.gas, self.me, self.pn = p.gas, p.mechanics, p.pneumatics
        self.dt = integrator.dt
        self.steps_per_ms = round(1.0 / p.dt_ms)
        k = len(unit.volume_m3)
        self.k = k
        # The shape of BatchPhysics for one episode, with the unit's own values.
        self._phys = _UnitPhysics(
            moment_nm_per_pa=unit.moment_nm_per_pa[None],
            stiffness_nm_per_rad=unit.stiffness_nm_per_rad[None],
        )
        self.set_punctures(punctures_mm)
        # Pre-inflated: intact chambers at the nominal pressure, punctured ones at ambient.
        gauge = np.where(punctures_mm > 0, 0.0, nominal_kpa * 1e3)[None]
        no_wall = np.full(1, np.inf)
        nominal = np.full((1, k), nominal_kpa * 1e3)
        free_x = tip_x(
            integrator.geo, absolute_angles(integrator.equilibrium(nominal, self._phys, no_wall))
        )
        self.wall = free_x - self.me.contact_preload_mm * 1e-3 if contact else np.full(1, np.inf)
        self.theta = integrator.equilibrium(gauge, self._phys, self.wall)
        self.omega = np.zeros((1, k))
        self.theta_prev, self.omega_prev = self.theta.copy(), self.omega.copy()
        self.pabs = gauge + self.gas.p_atm
        self.line = self.pabs.copy()  # each chamber's line, on the valves' side of its channel
        self.supply = np.full(1, 0.95e3 * self.pn.pump_stall_kpa + self.gas.p_atm)
        # Valves as one (2K,) row: the K inlets, then the K exhausts.
        self.opening = np.zeros(2 * k)
        self.cmd = np.zeros(2 * k, bool)
        self.hist = np.zeros((HISTORY_STEPS, 2 * k), bool)
        self.step = 0
        self.reading_kpa = gauge[0] * 1e-3
        self.samples = np.tile(self.reading_kpa, (int(regulator.average_samples), 1))
        self.n_samples = 0
        self.reading_hist = np.tile(self.reading_kpa, (HISTORY_STEPS, 1))
        # Dead times in steps (rounded to the step: the hold mode does not keep the
        # sub-step timing the episode path keeps), inlets then exhausts.
        self.d_on = np.rint(unit.open_delay_s.T.reshape(-1) / self.dt).astype(int)
        self.d_off = np.rint(unit.close_delay_s.T.reshape(-1) / self.dt).astype(int)
        self.slower_opening = self.d_on >= self.d_off

    def set_punctures(self, punctures_mm: np.ndarray) -> None:
        """A hole opens (or the condition changes) from the next step on."""
        self.leak_cda = self.pn.puncture_cd * np.asarray(circle_area_m2(punctures_mm))[None]

    # -- the firmware ---------------------------------------------------------------------

    def _regulate(self, targets: np.ndarray, vent: np.ndarray, reading: np.ndarray) -> None:
        """One control tick: bang-bang with hysteresis, lead on the inlet's closing."""
        r = self.reg
        window = max(1, min(round(r.rate_window_ms * self.steps_per_ms), HISTORY_STEPS - 1))
        past = self.reading_hist[(self.step - window) % HISTORY_STEPS]
        rate = (reading - past) / (window * self.dt)  # kPa/s
        ahead = reading + np.maximum(rate, 0.0) * (r.lead_ms * 1e-3)
        k = self.k
        cmd = self.cmd
        # inlets: open below the band, close when the extrapolated reading reaches target
        cmd[:k] = ((reading < targets - r.inlet_band_kpa) | (cmd[:k] & (ahead < targets))) & ~vent
        # exhausts: open above the (wider) band, close at the target
        cmd[k:] = (reading > targets + r.exhaust_band_kpa) | (cmd[k:] & (reading > targets)) | vent

    @property
    def cmd_in(self) -> np.ndarray:
        return self.cmd[: self.k]

    @property
    def cmd_ex(self) -> np.ndarray:
        return self.cmd[self.k :]

    # -- integration ----------------------------------------------------------------------

    def advance(self, targets_kpa: np.ndarray, vent: np.ndarray, n_steps: int) -> HoldTraces:
        """Integrate `n_steps` steps with these targets (one actuator, 1-D arrays)."""
        gas, me, pn, integ = self.gas, self.me, self.pn, self.integ
        dt, rt, k = self.dt, gas.r_specific * gas.temperature_k, self.k
        unit, geo = self.unit, integ.geo
        moment = unit.moment_nm_per_pa
        stiffness = unit.stiffness_nm_per_rad
        ps = integ.params.pressure_sensor
        sensor_steps = max(1, round(1.0 / (ps.rate_hz * dt)))
        control_steps = max(1, round(self.reg.control_period_ms * self.steps_per_ms))
        p_atm = gas.p_atm
        theta, omega = self.theta[0], self.omega[0]
        theta_prev, omega_prev = self.theta_prev[0], self.omega_prev[0]
        pabs, line, supply = self.pabs[0].copy(), self.line[0].copy(), float(self.supply[0])
        # BDF2's linear part at the current state (module docstring).
        k_ref = stiffness * (1 + me.pressure_stiffening_per_kpa * (pabs - p_atm) * 1e-3)
        mass = mass_matrix(geo, theta[None])[0]
        h = 2.0 * dt / 3.0
        q = np.linalg.inv(mass + np.diag(h * me.damping_s * k_ref + h**2 * k_ref))
        pm, hq = q @ mass, h * q
        upper = np.triu(np.ones((k, k)))  # reverse_cumsum(x) = upper @ x
        lower = upper.T  # cumsum(x) = lower @ x
        weight_g = me.gravity * geo.length * geo.mass_below
        length, stiffening = geo.length, me.pressure_stiffening_per_kpa * 1e-3
        k_contact, c_contact = me.contact_stiffness_n_per_m, me.contact_damping_ns_per_m
        wall = float(self.wall[0])
        lag = dt / (pn.valve_time_constant_ms * 1e-3)
        gain_s = dt * rt / (pn.manifold_volume_ml * 1e-6)
        orifice = self.integ.orifice.constants()
        cavity_m3, line_m3 = split_volume(unit.volume_m3, pn)
        line_capacity = line_m3 / rt
        channel_m = channel_lengths_m(geo.length, pn.channel_lead_mm)
        channel_d, viscosity = pn.channel_diameter_mm * 1e-3, gas.viscosity_pa_s
        cda = np.concatenate([unit.inlet_cda_m2, unit.exhaust_cda_m2, self.leak_cda[0]])
        d_on, d_off, slower_opening = self.d_on, self.d_off, self.slower_opening
        cols = np.arange(2 * k)
        noise = ps.noise_kpa * self.rng.standard_normal((n_steps // sensor_steps + 1, k))
        out = HoldTraces(
            np.empty((n_steps, k)),
            np.empty(n_steps),
            np.empty((n_steps, k)),
            np.empty((n_steps, k), bool),
            np.empty((n_steps, k), bool),
        )
        opening = self.opening
        for n in range(n_steps):
            step = self.step
            gauge = pabs - p_atm
            if step % sensor_steps == 0:  # a new ADC sample, held until the next
                kpa = gauge * 1e-3 + noise[n // sensor_steps]
                counts = np.clip(np.rint(kpa * ps.counts_per_kpa + ps.offset_counts), 0, 1023)
                self.samples[self.n_samples % len(self.samples)] = (
                    counts - ps.offset_counts
                ) / ps.counts_per_kpa
                self.n_samples += 1
                self.reading_kpa = self.samples.mean(axis=0)
            if step % control_steps == 0:
                self._regulate(targets_kpa, vent, self.reading_kpa)
            slot = step % HISTORY_STEPS
            self.reading_hist[slot] = self.reading_kpa
            self.hist[slot] = self.cmd
            out.pressure_pa[n] = gauge
            out.measured_kpa[n] = self.samples[(self.n_samples - 1) % len(self.samples)]
            out.inlet_cmd[n], out.exhaust_cmd[n] = self.cmd[:k], self.cmd[k:]

            # valves: dead times (AND of the delayed commands when opening is the slower
            # of the two, OR when closing is), then first-order plunger travel
            late_on = self.hist[(step - d_on) % HISTORY_STEPS, cols]
            late_off = self.hist[(step - d_off) % HISTORY_STEPS, cols]
            drive = np.where(slower_opening, late_on & late_off, late_on | late_off)
            opening = opening + lag * (drive - opening)
            opening[opening < 1e-6] = 0.0
            # gas: each chamber's line (its valves) through its channel to its cavity
            # (a hole), the inlets fed from the one manifold (chamber_gas.py)
            capacity = (cavity_m3 + unit.compliance_m3_per_pa * (2 * pabs - p_atm)) / rt
            valve_cda = cda[: 2 * k] * opening
            m_in = 0.0
            for j in range(k):
                pabs[j], line[j], m_j = chamber_step(
                    pabs[j],
                    line[j],
                    supply,
                    valve_cda[j],
                    valve_cda[k + j],
                    cda[2 * k + j],
                    p_atm,
                    capacity[j],
                    line_capacity[j],
                    channel_m[j],
                    channel_d,
                    viscosity,
                    rt,
                    dt,
                    orifice,
                )
                m_in += m_j
            supply = supply + gain_s * (float(pump_mass_flow(np.asarray(supply), pn, gas)) - m_in)
            gauge = pabs - p_atm

            # bending: as engine.Integrator.run, for one actuator
            phi = lower @ theta
            sin, cos = np.sin(phi), np.cos(phi)
            jx = upper @ (length * cos)
            depth = float(length @ sin) - wall
            force = 0.0
            if depth > 0:
                force = max(k_contact * depth + c_contact * float(jx @ omega), 0.0)
            out.force_n[n] = force
            stiff = stiffness * (1 + stiffening * gauge)
            hist_theta = (4.0 * theta - theta_prev) / 3.0
            hist_omega = (4.0 * omega - omega_prev) / 3.0
            tau = (
                moment * gauge
                - stiff * theta
                + k_ref * (theta - hist_theta)
                - upper @ (weight_g * sin)
                - force * jx
            )
            new_omega = pm @ hist_omega + hq @ tau
            theta_prev, omega_prev = theta, omega
            omega = new_omega
            theta = hist_theta + h * new_omega
            self.step += 1
        self.theta, self.omega = theta[None], omega[None]
        self.theta_prev, self.omega_prev = theta_prev[None], omega_prev[None]
        self.pabs, self.line, self.supply = pabs[None], line[None], np.array([supply])
        self.opening = opening
        return out

    @property
    def valves_open(self) -> bool:
        """Whether any valve is commanded or still physically open."""
        return bool(self.cmd.any() or self.opening.any())


@dataclass(frozen=True)
class _UnitPhysics:
    """`engine.ElasticPhysics` (what `Integrator.equilibrium` reads) for one actuator."""

    moment_nm_per_pa: np.ndarray
    stiffness_nm_per_rad: np.ndarray
