"""Time integration of a batch of episodes: pneumatics, bending, contact, sensors.

State per episode: seven chamber pressures, the supply manifold's pressure, the opening
of the tested chamber's two valves, and the chain's joint angles and rates. One step:

1. valves: each opening follows its delayed command with a first-order lag;
2. gas: isothermal chambers of pressure-dependent volume,
   dp/dt = R T (m_in - m_out - m_leak) / (V(p) + p dV/dp), explicit Euler;
3. bending: M theta'' + C theta' + K theta = G dp - dV_g/dtheta - J_x^T F_contact,
   BDF2 (implicit, second order) on the linear part (M, C, K at the episode's start),
   the rest (pressure stiffening, gravity, contact) explicit.

M is the mass matrix at the episode's initial pose: the perturbations move the joints by
milliradians, so its change over an episode is second order and left out.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from punctures.recorder.kinds import Valve
from punctures.recorder.protocols import Protocol
from punctures.recorder.sim.mechanics import (
    ChainGeometry,
    absolute_angles,
    gravity_torque,
    mass_matrix,
    reverse_cumsum,
    tip_specific_force_and_rate,
    tip_x,
    tip_x_jacobian,
)
from punctures.recorder.sim.params import SimParams
from punctures.recorder.sim.physics import BatchPhysics
from punctures.recorder.sim.pneumatics import Orifice, pump_mass_flow


@dataclass(frozen=True)
class RawTraces:
    """Ideal sensor quantities of a batch, before any sensor model."""

    imu_force: np.ndarray  # (B, T, 3) specific force at 1 kHz, sensor frame, m/s^2
    imu_rate: np.ndarray  # (B, T, 3) rad/s
    pressure_pa: np.ndarray  # (B, N, K) gauge chamber pressures at every integration step
    force_n: np.ndarray  # (B, N) contact force on the object at every step
    tip_x_m: np.ndarray  # (B, T) horizontal tip position (for tests and docs)


class Integrator:
    """Integrates batches for one parameter set and chain geometry."""

    def __init__(self, params: SimParams, n_chambers: int) -> None:
        self.params = params
        self.geo = ChainGeometry.from_params(params.mechanics, n_chambers)
        self.orifice = Orifice(params.gas)
        self.dt = params.dt_ms * 1e-3

    # -- statics -------------------------------------------------------------------------

    def _static_torque(
        self, theta: np.ndarray, gauge: np.ndarray, phys: BatchPhysics, wall: np.ndarray
    ) -> np.ndarray:
        me = self.params.mechanics
        phi = absolute_angles(theta)
        k = phys.stiffness_nm_per_rad * (1 + me.pressure_stiffening_per_kpa * gauge * 1e-3)
        tau = phys.moment_nm_per_pa * gauge - k * theta - gravity_torque(self.geo, phi, me.gravity)
        depth = tip_x(self.geo, phi) - wall
        force = np.where(depth > 0, me.contact_stiffness_n_per_m * depth, 0.0)
        return tau - force[:, None] * tip_x_jacobian(self.geo, phi)

    def equilibrium(self, gauge: np.ndarray, phys: BatchPhysics, wall: np.ndarray) -> np.ndarray:
        """Joint angles where pressure, elasticity, gravity and contact balance (Newton)."""
        b, k = gauge.shape
        theta = phys.moment_nm_per_pa * gauge / phys.stiffness_nm_per_rad
        eps = 1e-7
        for _ in range(30):
            r = self._static_torque(theta, gauge, phys, wall)
            jac = np.empty((b, k, k))
            for j in range(k):
                step = theta.copy()
                step[:, j] += eps
                jac[:, :, j] = (self._static_torque(step, gauge, phys, wall) - r) / eps
            delta = np.linalg.solve(jac, -r[..., None])[..., 0]
            theta = theta + delta
            if np.max(np.abs(delta)) < 1e-12:
                break
        return theta

    # -- dynamics ------------------------------------------------------------------------

    def run(self, phys: BatchPhysics, protocol: Protocol, nominal_kpa: float) -> RawTraces:
        p, gas, me, pn = self.params, self.params.gas, self.params.mechanics, self.params.pneumatics
        b, k = phys.p0_gauge_pa.shape
        dt, rt = self.dt, gas.r_specific * gas.temperature_k
        rows = np.arange(b)
        test = phys.test_index
        steps_per_ms = round(1.0 / p.dt_ms)
        n_steps = round(protocol.duration_ms / p.dt_ms)

        # The object sits where the tip of the intact actuator at nominal pressure would
        # be, moved in by the preload; without contact it is out of reach.
        no_wall = np.full(b, np.inf)
        nominal = np.full((b, k), nominal_kpa * 1e3)
        free_x = tip_x(self.geo, absolute_angles(self.equilibrium(nominal, phys, no_wall)))
        wall = np.where(phys.contact, free_x - phys.contact_preload_m, np.inf)

        gauge = phys.p0_gauge_pa.copy()
        theta = self.equilibrium(gauge, phys, wall)
        omega = phys.initial_velocity.copy()
        alpha = np.zeros((b, k))
        pabs = gauge + gas.p_atm
        supply = phys.supply_gauge_pa + gas.p_atm
        open_in = np.zeros(b)
        open_ex = np.zeros(b)

        k_ref = phys.stiffness_nm_per_rad * (1 + me.pressure_stiffening_per_kpa * gauge * 1e-3)
        mass = mass_matrix(self.geo, theta)
        damping = phys.damping_s[:, None] * k_ref
        # BDF2 (second order, L-stable: no numerical damping of the slow modes to speak
        # of, the stiff fast modes damped): A v' = M h_v + (2 dt / 3) (f - K h_theta).
        h = 2.0 * dt / 3.0
        q = np.linalg.inv(mass + h * _diag(damping) + h**2 * _diag(k_ref))
        pm = q @ mass
        theta_prev, omega_prev = theta - dt * omega, omega.copy()

        inlet = [
            (c.start_ms * 1e-3, (c.start_ms + c.duration_ms) * 1e-3)
            for c in protocol.commands
            if c.valve is Valve.INLET
        ]
        exhaust = [
            (c.start_ms * 1e-3, (c.start_ms + c.duration_ms) * 1e-3)
            for c in protocol.commands
            if c.valve is Valve.EXHAUST
        ]
        lag = dt / (pn.valve_time_constant_ms * 1e-3)
        vol_s = pn.manifold_volume_ml * 1e-6
        p_atm = np.full(b, gas.p_atm)

        n_imu = n_steps // steps_per_ms
        imu_force = np.empty((b, n_imu, 3))
        imu_rate = np.empty((b, n_imu, 3))
        tipx = np.empty((b, n_imu))
        pressure = np.empty((b, n_steps, k))
        force_n = np.empty((b, n_steps))

        # Only punctured chambers leak: compute their flow on the flat list of them.
        leak_rows, leak_cols = np.nonzero(phys.puncture_cda_m2 > 0)
        leak_cda = phys.puncture_cda_m2[leak_rows, leak_cols]
        p_atm_leak = np.full(len(leak_rows), gas.p_atm)
        # One product advances the rates: omega' = P omega + dt Q tau.
        step_matrix = np.concatenate([pm, h * q], axis=-1)
        weight_g = me.gravity * self.geo.length * self.geo.mass_below
        length = self.geo.length
        stiffening = me.pressure_stiffening_per_kpa * 1e-3
        k_contact, c_contact = me.contact_stiffness_n_per_m, me.contact_damping_ns_per_m
        zero = np.zeros(b)

        for n in range(n_steps):
            t = n * dt
            if n % steps_per_ms == 0 and n // steps_per_ms < n_imu:
                j = n // steps_per_ms
                imu_force[:, j], imu_rate[:, j] = tip_specific_force_and_rate(
                    self.geo, theta, omega, alpha, me.gravity
                )
                tipx[:, j] = tip_x(self.geo, absolute_angles(theta))
            pressure[:, n] = pabs - gas.p_atm

            open_in = _valve_step(open_in, _commanded(t, dt, inlet, phys.inlet_delay_s), lag)
            open_ex = _valve_step(open_ex, _commanded(t, dt, exhaust, phys.exhaust_delay_s), lag)
            net = np.zeros((b, k))
            m_in = zero
            if open_in.any():
                p_test = pabs[rows, test]
                m_in = self.orifice.mass_flow(supply, p_test, open_in * phys.inlet_cda_m2)
                net[rows, test] += m_in
            if open_ex.any():
                p_test = pabs[rows, test]
                net[rows, test] -= self.orifice.mass_flow(
                    p_test, p_atm, open_ex * phys.exhaust_cda_m2
                )
            if len(leak_rows):
                net[leak_rows, leak_cols] -= self.orifice.mass_flow(
                    pabs[leak_rows, leak_cols], p_atm_leak, leak_cda
                )
            capacity = phys.volume_m3 + phys.compliance_m3_per_pa * (2 * pabs - gas.p_atm)
            supply = supply + dt * rt / vol_s * (pump_mass_flow(supply, pn, gas) - m_in)
            pabs = pabs + dt * rt * net / capacity
            gauge = pabs - gas.p_atm

            phi = np.cumsum(theta, axis=-1)
            sin, cos = np.sin(phi), np.cos(phi)
            jx = reverse_cumsum(length * cos)
            depth = np.sum(length * sin, axis=-1) - wall
            speed = np.sum(jx * omega, axis=-1)
            force = np.where(depth > 0, np.maximum(k_contact * depth + c_contact * speed, 0.0), 0.0)
            force_n[:, n] = force
            stiff = phys.stiffness_nm_per_rad * (1 + stiffening * gauge)
            hist_theta = (4.0 * theta - theta_prev) / 3.0
            hist_omega = (4.0 * omega - omega_prev) / 3.0
            tau = (
                phys.moment_nm_per_pa * gauge
                - stiff * theta
                + k_ref * (theta - hist_theta)
                - reverse_cumsum(weight_g * sin)
                - force[:, None] * jx
            )
            new_omega = np.sum(
                step_matrix * np.concatenate([hist_omega, tau], axis=-1)[:, None, :], axis=-1
            )
            alpha = (3.0 * new_omega - 4.0 * omega + omega_prev) / (2.0 * dt)
            theta_prev, omega_prev = theta, omega
            omega = new_omega
            theta = hist_theta + h * new_omega

        return RawTraces(imu_force, imu_rate, pressure, force_n, tipx)


def _diag(x: np.ndarray) -> np.ndarray:
    return x[:, :, None] * np.eye(x.shape[-1])[None]


def _valve_step(opening: np.ndarray, command: np.ndarray, lag: float) -> np.ndarray:
    """First-order plunger travel; a closing valve seats (exactly 0) once nearly shut."""
    opening = opening + lag * (command - opening)
    return np.where((command == 0) & (opening < 1e-6), 0.0, opening)


def _commanded(
    t: float, dt: float, pulses: list[tuple[float, float]], delay: np.ndarray
) -> np.ndarray:
    """Fraction of the step [t, t + dt) during which the valve is driven open.

    Each command's opening and closing are delayed by the valve's response; using the
    fraction of the step keeps sub-step timing (delays, jitter) instead of rounding it.
    """
    out = np.zeros(delay.shape[0])
    for start, end in pulses:
        opened, closed = start + delay[:, 0], end + delay[:, 1]
        out += np.clip(np.minimum(t + dt, closed) - np.maximum(t, opened), 0.0, dt) / dt
    return np.minimum(out, 1.0)
