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

`Integrator.run` sets up each step's constants once per batch (`_GasStep` for steps 1
and 2, `_BendingStep` for step 3) and then loops over the steps, sampling the sensors'
ideal quantities (`_Traces`) before each.
"""

from __future__ import annotations

import typing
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
from punctures.recorder.sim.params import GasParams, PneumaticParams, SimParams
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


class ElasticPhysics(typing.Protocol):
    """What the statics read of a batch: `BatchPhysics` has it, and so has the
    closed-loop actuator's single unit."""

    @property
    def moment_nm_per_pa(self) -> np.ndarray: ...  # (B, K)

    @property
    def stiffness_nm_per_rad(self) -> np.ndarray: ...  # (B, K)


class Integrator:
    """Integrates batches for one parameter set and chain geometry."""

    def __init__(self, params: SimParams, n_chambers: int) -> None:
        self.params = params
        self.geo = ChainGeometry.from_params(params.mechanics, n_chambers)
        self.orifice = Orifice(params.gas)
        self.dt = params.dt_ms * 1e-3

    # -- statics -------------------------------------------------------------------------

    def _static_torque(
        self, theta: np.ndarray, gauge: np.ndarray, phys: ElasticPhysics, wall: np.ndarray
    ) -> np.ndarray:
        me = self.params.mechanics
        phi = absolute_angles(theta)
        k = phys.stiffness_nm_per_rad * (1 + me.pressure_stiffening_per_kpa * gauge * 1e-3)
        tau = phys.moment_nm_per_pa * gauge - k * theta - gravity_torque(self.geo, phi, me.gravity)
        depth = tip_x(self.geo, phi) - wall
        force = np.where(depth > 0, me.contact_stiffness_n_per_m * depth, 0.0)
        return tau - force[:, None] * tip_x_jacobian(self.geo, phi)

    def equilibrium(self, gauge: np.ndarray, phys: ElasticPhysics, wall: np.ndarray) -> np.ndarray:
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
        p = self.params
        steps_per_ms = round(1.0 / p.dt_ms)
        n_steps = round(protocol.duration_ms / p.dt_ms)
        n_imu = n_steps // steps_per_ms
        wall = self._wall(phys, nominal_kpa)
        state = self._initial_state(phys, wall)
        gas = _GasStep.for_batch(self.orifice, p, phys, protocol)
        bending = _BendingStep.for_batch(self.geo, p, phys, state, wall)
        out = _Traces.empty(phys.p0_gauge_pa.shape, n_steps, n_imu)
        for n in range(n_steps):
            if n % steps_per_ms == 0 and n // steps_per_ms < n_imu:
                self._sample_imu(out, n // steps_per_ms, state)
            out.pressure_pa[:, n] = state.pabs - p.gas.p_atm
            gas.advance(state, n * self.dt)
            out.force_n[:, n] = bending.advance(state)
        return out.raw()

    def _wall(self, phys: BatchPhysics, nominal_kpa: float) -> np.ndarray:
        """The object sits where the tip of the intact actuator at nominal pressure would
        be, moved in by the preload; without contact it is out of reach."""
        b, k = phys.p0_gauge_pa.shape
        no_wall = np.full(b, np.inf)
        nominal = np.full((b, k), nominal_kpa * 1e3)
        free_x = tip_x(self.geo, absolute_angles(self.equilibrium(nominal, phys, no_wall)))
        return np.where(phys.contact, free_x - phys.contact_preload_m, np.inf)

    def _initial_state(self, phys: BatchPhysics, wall: np.ndarray) -> _State:
        """Pre-inflated chambers, closed valves, the chain at rest where it balances (with
        the episode's small initial rates)."""
        gas = self.params.gas
        b, k = phys.p0_gauge_pa.shape
        gauge = phys.p0_gauge_pa.copy()
        theta = self.equilibrium(gauge, phys, wall)
        omega = phys.initial_velocity.copy()
        return _State(
            pabs=gauge + gas.p_atm,
            gauge=gauge,
            supply=phys.supply_gauge_pa + gas.p_atm,
            open_in=np.zeros(b),
            open_ex=np.zeros(b),
            theta=theta,
            omega=omega,
            alpha=np.zeros((b, k)),
            theta_prev=theta - self.dt * omega,
            omega_prev=omega.copy(),
        )

    def _sample_imu(self, out: _Traces, j: int, s: _State) -> None:
        """The tip's kinematics at the IMU's j-th 1 kHz sample."""
        out.imu_force[:, j], out.imu_rate[:, j] = tip_specific_force_and_rate(
            self.geo, s.theta, s.omega, s.alpha, self.params.mechanics.gravity
        )
        out.tip_x_m[:, j] = tip_x(self.geo, absolute_angles(s.theta))


@dataclass
class _State:
    """What one integration step changes, for every episode of the batch."""

    pabs: np.ndarray  # (B, K) absolute chamber pressures
    gauge: np.ndarray  # (B, K) the same, gauge
    supply: np.ndarray  # (B,) absolute manifold pressure
    open_in: np.ndarray  # (B,) opening of the tested chamber's inlet, 0..1
    open_ex: np.ndarray  # (B,) and of its exhaust
    theta: np.ndarray  # (B, K) joint angles
    omega: np.ndarray  # (B, K) joint rates
    alpha: np.ndarray  # (B, K) joint accelerations (the IMU's tangential part)
    theta_prev: np.ndarray  # (B, K) the previous step's, for BDF2
    omega_prev: np.ndarray  # (B, K)


@dataclass(frozen=True)
class _Traces:
    """The buffers `run` fills, one column per IMU sample or integration step."""

    imu_force: np.ndarray
    imu_rate: np.ndarray
    tip_x_m: np.ndarray
    pressure_pa: np.ndarray
    force_n: np.ndarray

    @classmethod
    def empty(cls, shape: tuple[int, ...], n_steps: int, n_imu: int) -> _Traces:
        b, k = shape
        return cls(
            imu_force=np.empty((b, n_imu, 3)),
            imu_rate=np.empty((b, n_imu, 3)),
            tip_x_m=np.empty((b, n_imu)),
            pressure_pa=np.empty((b, n_steps, k)),
            force_n=np.empty((b, n_steps)),
        )

    def raw(self) -> RawTraces:
        return RawTraces(
            self.imu_force, self.imu_rate, self.pressure_pa, self.force_n, self.tip_x_m
        )


@dataclass(frozen=True)
class _GasStep:
    """Steps 1 and 2 of a batch, with what stays fixed over its run.

    Only the tested chamber's valves move, and only punctured chambers leak: their flow
    is computed on the flat list of them.
    """

    orifice: Orifice
    gas: GasParams
    pneumatics: PneumaticParams
    dt: float
    rt: float  # R T of the gas, J/kg
    rows: np.ndarray  # (B,) 0..B-1
    test: np.ndarray  # (B,) index of the chamber under test
    inlet: list[tuple[float, float]]  # the protocol's (open, close) commands, s
    exhaust: list[tuple[float, float]]
    inlet_delay_s: np.ndarray  # (B, 2)
    exhaust_delay_s: np.ndarray  # (B, 2)
    lag: float  # the step over the plunger's time constant
    inlet_cda_m2: np.ndarray  # (B,)
    exhaust_cda_m2: np.ndarray  # (B,)
    ambient: np.ndarray  # (B,) p_atm
    leak_rows: np.ndarray  # (L,) batch row of each punctured chamber
    leak_cols: np.ndarray  # (L,) its chamber index
    leak_cda_m2: np.ndarray  # (L,)
    leak_ambient: np.ndarray  # (L,) p_atm
    volume_m3: np.ndarray  # (B, K)
    compliance_m3_per_pa: np.ndarray  # (B, K)
    manifold_m3: float
    no_flow: np.ndarray  # (B,) zeros: the inlet flow while the inlet is shut

    @classmethod
    def for_batch(
        cls, orifice: Orifice, params: SimParams, phys: BatchPhysics, protocol: Protocol
    ) -> _GasStep:
        gas, pn = params.gas, params.pneumatics
        b = phys.size
        dt = params.dt_ms * 1e-3
        leak_rows, leak_cols = np.nonzero(phys.puncture_cda_m2 > 0)
        return cls(
            orifice=orifice,
            gas=gas,
            pneumatics=pn,
            dt=dt,
            rt=gas.r_specific * gas.temperature_k,
            rows=np.arange(b),
            test=phys.test_index,
            inlet=_pulses_s(protocol, Valve.INLET),
            exhaust=_pulses_s(protocol, Valve.EXHAUST),
            inlet_delay_s=phys.inlet_delay_s,
            exhaust_delay_s=phys.exhaust_delay_s,
            lag=dt / (pn.valve_time_constant_ms * 1e-3),
            inlet_cda_m2=phys.inlet_cda_m2,
            exhaust_cda_m2=phys.exhaust_cda_m2,
            ambient=np.full(b, gas.p_atm),
            leak_rows=leak_rows,
            leak_cols=leak_cols,
            leak_cda_m2=phys.puncture_cda_m2[leak_rows, leak_cols],
            leak_ambient=np.full(len(leak_rows), gas.p_atm),
            volume_m3=phys.volume_m3,
            compliance_m3_per_pa=phys.compliance_m3_per_pa,
            manifold_m3=pn.manifold_volume_ml * 1e-6,
            no_flow=np.zeros(b),
        )

    def advance(self, s: _State, t: float) -> None:
        """The valves toward their delayed commands, then the gas by one Euler step."""
        dt, rt, rows, test = self.dt, self.rt, self.rows, self.test
        s.open_in = _valve_step(
            s.open_in, _commanded(t, dt, self.inlet, self.inlet_delay_s), self.lag
        )
        s.open_ex = _valve_step(
            s.open_ex, _commanded(t, dt, self.exhaust, self.exhaust_delay_s), self.lag
        )
        net = np.zeros(s.pabs.shape)
        m_in = self.no_flow
        if s.open_in.any():
            p_test = s.pabs[rows, test]
            m_in = self.orifice.mass_flow(s.supply, p_test, s.open_in * self.inlet_cda_m2)
            net[rows, test] += m_in
        if s.open_ex.any():
            p_test = s.pabs[rows, test]
            net[rows, test] -= self.orifice.mass_flow(
                p_test, self.ambient, s.open_ex * self.exhaust_cda_m2
            )
        if len(self.leak_rows):
            net[self.leak_rows, self.leak_cols] -= self.orifice.mass_flow(
                s.pabs[self.leak_rows, self.leak_cols], self.leak_ambient, self.leak_cda_m2
            )
        p_atm = self.gas.p_atm
        capacity = self.volume_m3 + self.compliance_m3_per_pa * (2 * s.pabs - p_atm)
        pump = pump_mass_flow(s.supply, self.pneumatics, self.gas)
        s.supply = s.supply + dt * rt / self.manifold_m3 * (pump - m_in)
        s.pabs = s.pabs + dt * rt * net / capacity
        s.gauge = s.pabs - p_atm


@dataclass(frozen=True)
class _BendingStep:
    """Step 3 of a batch, with its linear operator fixed at the episode's start.

    BDF2 (second order, L-stable: no numerical damping of the slow modes to speak of,
    the stiff fast modes damped): A v' = M h_v + (2 dt / 3) (f - K h_theta), with one
    product advancing the rates: omega' = P omega + dt Q tau.
    """

    dt: float
    h: float  # 2 dt / 3
    step_matrix: np.ndarray  # (B, K, 2K): [P, h Q]
    k_ref: np.ndarray  # (B, K) the stiffness the operator was built with
    stiffness_nm_per_rad: np.ndarray  # (B, K) at 0 kPa
    stiffening_per_pa: float
    moment_nm_per_pa: np.ndarray  # (B, K)
    weight_g: np.ndarray  # (K,) the weight below each joint times its lever, N m
    length: np.ndarray  # (K,) of each segment, m
    wall: np.ndarray  # (B,) the object's position (inf: no contact)
    k_contact: float
    c_contact: float

    @classmethod
    def for_batch(
        cls,
        geo: ChainGeometry,
        params: SimParams,
        phys: BatchPhysics,
        start: _State,
        wall: np.ndarray,
    ) -> _BendingStep:
        me = params.mechanics
        dt = params.dt_ms * 1e-3
        k_ref = phys.stiffness_nm_per_rad * (
            1 + me.pressure_stiffening_per_kpa * start.gauge * 1e-3
        )
        mass = mass_matrix(geo, start.theta)
        damping = phys.damping_s[:, None] * k_ref
        h = 2.0 * dt / 3.0
        q = np.linalg.inv(mass + h * _diag(damping) + h**2 * _diag(k_ref))
        pm = q @ mass
        return cls(
            dt=dt,
            h=h,
            step_matrix=np.concatenate([pm, h * q], axis=-1),
            k_ref=k_ref,
            stiffness_nm_per_rad=phys.stiffness_nm_per_rad,
            stiffening_per_pa=me.pressure_stiffening_per_kpa * 1e-3,
            moment_nm_per_pa=phys.moment_nm_per_pa,
            weight_g=me.gravity * geo.length * geo.mass_below,
            length=geo.length,
            wall=wall,
            k_contact=me.contact_stiffness_n_per_m,
            c_contact=me.contact_damping_ns_per_m,
        )

    def advance(self, s: _State) -> np.ndarray:
        """The chain by one step under the new pressures; returns the contact force (B,)."""
        length, theta, omega = self.length, s.theta, s.omega
        phi = np.cumsum(theta, axis=-1)
        sin, cos = np.sin(phi), np.cos(phi)
        jx = reverse_cumsum(length * cos)
        depth = np.sum(length * sin, axis=-1) - self.wall
        speed = np.sum(jx * omega, axis=-1)
        force = np.where(
            depth > 0, np.maximum(self.k_contact * depth + self.c_contact * speed, 0.0), 0.0
        )
        stiff = self.stiffness_nm_per_rad * (1 + self.stiffening_per_pa * s.gauge)
        hist_theta = (4.0 * theta - s.theta_prev) / 3.0
        hist_omega = (4.0 * omega - s.omega_prev) / 3.0
        tau = (
            self.moment_nm_per_pa * s.gauge
            - stiff * theta
            + self.k_ref * (theta - hist_theta)
            - reverse_cumsum(self.weight_g * sin)
            - force[:, None] * jx
        )
        new_omega = np.sum(
            self.step_matrix * np.concatenate([hist_omega, tau], axis=-1)[:, None, :], axis=-1
        )
        s.alpha = (3.0 * new_omega - 4.0 * omega + s.omega_prev) / (2.0 * self.dt)
        s.theta_prev, s.omega_prev = theta, omega
        s.omega = new_omega
        s.theta = hist_theta + self.h * new_omega
        return force


def _pulses_s(protocol: Protocol, valve: Valve) -> list[tuple[float, float]]:
    """The protocol's commands to one valve as (open, close) times in seconds."""
    return [
        (c.start_ms * 1e-3, (c.start_ms + c.duration_ms) * 1e-3)
        for c in protocol.commands
        if c.valve is valve
    ]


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
