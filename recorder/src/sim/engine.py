"""Time integration of a batch of episodes: pneumatics, bending, contact, sensors.

State per episode: seven chamber pressures and the pressures in their seven lines, the
supply manifold's pressure, the opening of the tested chamber's two valves, and the
chain's joint angles and rates. One step:

1. valves: each opening follows its delayed command with a first-order lag;
2. gas: each chamber a rigid line (where its valves sit) and an isothermal cavity of
   pressure-dependent volume (where a puncture sits) joined by the actuator's internal
   channel, d(p V)/dt = R T (sum of mass flows), linearly implicit (chamber_gas.py);
3. bending: M theta'' + C theta' + K theta = G dp - dV_g/dtheta - J_x^T F_contact,
   BDF2 (implicit, second order) on the linear part (M, C, K at the episode's start),
   the rest (pressure stiffening, gravity, contact) explicit.

M is the mass matrix at the episode's initial pose: the perturbations move the joints by
milliradians, so its change over an episode is second order and left out.

`Integrator.run` sets up each step's constants once per batch (`_GasStep` for steps 1
and 2, `_BendingStep` for step 3) and hands them to the compiled step loop
(`steploop.integrate`), which samples the sensors' ideal quantities (`_Traces`) before
each step.
"""

from __future__ import annotations

import dataclasses
import typing
from dataclasses import dataclass

import numpy as np

from punctures.recorder.kinds import Valve
from punctures.recorder.protocols import Protocol
from punctures.recorder.sim import steploop
from punctures.recorder.sim.mechanics import (
    ChainGeometry,
    absolute_angles,
    gravity_torque,
    mass_matrix,
    reverse_cumsum,
    tip_x,
    tip_x_jacobian,
)
from punctures.recorder.sim.params import SimParams
from punctures.recorder.sim.physics import BatchPhysics
from punctures.recorder.sim.pneumatics import Orifice, channel_lengths_m, split_volume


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
        self.n_chambers = n_chambers
        self._variants: dict[tuple[float, float], Integrator] = {}

    def variant(self, mass_factor: float, stiffening_factor: float) -> Integrator:
        """This integrator for an actuator of another elastomer: its segments' mass and
        its stiffening per kPa scaled (a condition's `elastomer`)."""
        if mass_factor == 1.0 and stiffening_factor == 1.0:
            return self
        key = (mass_factor, stiffening_factor)
        if key not in self._variants:
            me = self.params.mechanics
            mechanics = dataclasses.replace(
                me,
                segment_mass_g=me.segment_mass_g * mass_factor,
                pressure_stiffening_per_kpa=me.pressure_stiffening_per_kpa * stiffening_factor,
            )
            params = dataclasses.replace(self.params, mechanics=mechanics)
            self._variants[key] = Integrator(params, self.n_chambers)
        return self._variants[key]

    # -- statics -------------------------------------------------------------------------

    def _static_torque(
        self,
        theta: np.ndarray,
        gauge: np.ndarray,
        phys: ElasticPhysics,
        wall: np.ndarray,
        tip_force: np.ndarray | None = None,
    ) -> np.ndarray:
        me = self.params.mechanics
        phi = absolute_angles(theta)
        k = phys.stiffness_nm_per_rad * (1 + me.pressure_stiffening_per_kpa * gauge * 1e-3)
        tau = phys.moment_nm_per_pa * gauge - k * theta - gravity_torque(self.geo, phi, me.gravity)
        if tip_force is not None:  # (B,) downward on the tip: a weight without mass
            tau = tau - tip_force[:, None] * reverse_cumsum(self.geo.length * np.sin(phi))
        depth = tip_x(self.geo, phi) - wall
        force = np.where(depth > 0, me.contact_stiffness_n_per_m * depth, 0.0)
        return tau - force[:, None] * tip_x_jacobian(self.geo, phi)

    def equilibrium(
        self,
        gauge: np.ndarray,
        phys: ElasticPhysics,
        wall: np.ndarray,
        tip_force: np.ndarray | None = None,
    ) -> np.ndarray:
        """Joint angles where pressure, elasticity, gravity, a tip load and contact
        balance (Newton)."""
        theta = phys.moment_nm_per_pa * gauge / phys.stiffness_nm_per_rad
        for _ in range(30):
            r = self._static_torque(theta, gauge, phys, wall, tip_force)
            jac = self._torque_jacobian(theta, gauge, phys, wall, r, tip_force)
            delta = np.linalg.solve(jac, -r[..., None])[..., 0]
            theta = theta + delta
            if np.max(np.abs(delta)) < 1e-12:
                break
        return theta

    def _torque_jacobian(
        self,
        theta: np.ndarray,
        gauge: np.ndarray,
        phys: ElasticPhysics,
        wall: np.ndarray,
        torque: np.ndarray,
        tip_force: np.ndarray | None = None,
    ) -> np.ndarray:
        """d(static torque)/d(theta) by forward differences (`torque` at `theta`)."""
        b, k = theta.shape
        eps = 1e-7
        jac = np.empty((b, k, k))
        for j in range(k):
            step = theta.copy()
            step[:, j] += eps
            jac[:, :, j] = (self._static_torque(step, gauge, phys, wall, tip_force) - torque) / eps
        return jac

    def first_mode(
        self,
        theta: np.ndarray,
        gauge: np.ndarray,
        phys: ElasticPhysics,
        wall: np.ndarray,
        tip_force: np.ndarray | None = None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """The undamped first bending mode about the pose `theta`: its angular frequency
        (B,) and its shape (B, K), scaled to 1 m of horizontal tip displacement.

        The stiffness is the static torque's (elasticity, gravity, contact), symmetrised;
        with M = L L^T the problem L^-1 S L^-T y = omega^2 y is symmetric (`eigh`).
        """
        torque = self._static_torque(theta, gauge, phys, wall, tip_force)
        jac = self._torque_jacobian(theta, gauge, phys, wall, torque, tip_force)
        stiffness = -0.5 * (jac + np.swapaxes(jac, 1, 2))
        chol_inv = np.linalg.inv(np.linalg.cholesky(mass_matrix(self.geo, theta)))
        reduced = chol_inv @ stiffness @ np.swapaxes(chol_inv, 1, 2)
        omega2, vectors = np.linalg.eigh(0.5 * (reduced + np.swapaxes(reduced, 1, 2)))
        shape = (np.swapaxes(chol_inv, 1, 2) @ vectors[:, :, :1])[:, :, 0]
        tip = np.sum(tip_x_jacobian(self.geo, absolute_angles(theta)) * shape, axis=-1)
        return np.sqrt(omega2[:, 0]), shape / tip[:, None]

    # -- dynamics ------------------------------------------------------------------------

    def run(self, phys: BatchPhysics, protocol: Protocol, nominal_kpa: float) -> RawTraces:
        """The batch's traces; episodes of another elastomer than the profile's run on
        their own integrator (`variant`), each episode as it would alone."""
        steps_per_ms = round(1.0 / self.params.dt_ms)
        n_steps = round(protocol.duration_ms / self.params.dt_ms)
        out = _Traces.empty(phys.p0_gauge_pa.shape, n_steps, n_steps // steps_per_ms)
        keys = np.stack([phys.segment_mass_factor, phys.stiffening_factor], axis=1)
        groups = np.unique(keys, axis=0)
        if len(groups) == 1:
            self.variant(*groups[0])._run(phys, protocol, nominal_kpa, out, np.arange(phys.size))
            return out.raw()
        for key in groups:
            rows = np.flatnonzero(np.all(keys == key, axis=1))
            self.variant(*key)._run(_take(phys, rows), protocol, nominal_kpa, out, rows)
        return out.raw()

    def _run(
        self,
        phys: BatchPhysics,
        protocol: Protocol,
        nominal_kpa: float,
        out: _Traces,
        rows: np.ndarray,
    ) -> None:
        """Integrate `phys` into the rows `rows` of `out`."""
        p = self.params
        steps_per_ms = round(1.0 / p.dt_ms)
        wall = self._wall(phys, nominal_kpa)
        state = self._initial_state(phys, wall)
        gas = _GasStep.for_batch(p, phys, protocol, self.geo)
        bending = _BendingStep.for_batch(self.geo, p, phys, state, wall)
        steploop.integrate(
            np.array([self.dt, steps_per_ms, *gas.scalars(), *bending.scalars()]),
            self.orifice.constants(),
            gas.inlet,
            gas.exhaust,
            gas.test,
            gas.inlet_delay_s,
            gas.exhaust_delay_s,
            gas.inlet_cda_m2,
            gas.exhaust_cda_m2,
            gas.leak_cda_m2,
            gas.cavity_volume_m3,
            gas.line_volume_m3,
            gas.compliance_m3_per_pa,
            gas.channel_length_m,
            gas.stroke_phase,
            bending.step_matrix,
            bending.k_ref,
            bending.stiffness_nm_per_rad,
            bending.moment_nm_per_pa,
            bending.weight_g,
            bending.length,
            bending.wall,
            _contiguous(phys.tip_force),
            _contiguous(phys.wall_motion),
            np.ascontiguousarray(phys.imu_segment, dtype=np.int64),
            _contiguous(phys.imu_lever),
            _contiguous(state.pabs),
            _contiguous(state.supply),
            _contiguous(state.theta),
            _contiguous(state.omega),
            out.imu_force,
            out.imu_rate,
            out.tip_x_m,
            out.pressure_pa,
            out.force_n,
            np.ascontiguousarray(rows, dtype=np.int64),
        )

    def _wall(self, phys: BatchPhysics, nominal_kpa: float) -> np.ndarray:
        """The object sits where the tip of the intact actuator at nominal pressure would
        be, moved in by the preload; without contact it is out of reach."""
        b, k = phys.p0_gauge_pa.shape
        no_wall = np.full(b, np.inf)
        nominal = np.full((b, k), nominal_kpa * 1e3)
        free_x = tip_x(self.geo, absolute_angles(self.equilibrium(nominal, phys, no_wall)))
        return np.where(phys.contact, free_x - phys.contact_preload_m, np.inf)

    def _initial_state(self, phys: BatchPhysics, wall: np.ndarray) -> _Start:
        """Pre-inflated chambers, closed valves, the chain where it balances, with the
        episode's residual first-mode oscillation from the refill before it."""
        gauge = phys.p0_gauge_pa.copy()
        # the tip load and the moving object where they are at the episode's start
        load = phys.tip_force[:, 0] + phys.tip_force[:, 1] * np.sin(phys.tip_force[:, 3])
        tip_force = load if np.any(load) else None
        wall = wall + phys.wall_motion[:, 0] * np.sin(phys.wall_motion[:, 2])
        rest = self.equilibrium(gauge, phys, wall, tip_force)
        omega_1, shape = self.first_mode(rest, gauge, phys, wall, tip_force)
        return _Start(
            pabs=gauge + self.params.gas.p_atm,
            gauge=gauge,
            supply=phys.supply_gauge_pa + self.params.gas.p_atm,
            theta=rest + phys.residual_tip_m[:, :1] * shape,
            omega=(omega_1 * phys.residual_tip_m[:, 1])[:, None] * shape,
        )


@dataclass(frozen=True)
class _Start:
    """Each episode's state at its first step (the valves start closed)."""

    pabs: np.ndarray  # (B, K) absolute chamber pressures
    gauge: np.ndarray  # (B, K) the same, gauge
    supply: np.ndarray  # (B,) absolute manifold pressure
    theta: np.ndarray  # (B, K) joint angles
    omega: np.ndarray  # (B, K) joint rates


@dataclass(frozen=True)
class _Traces:
    """The buffers the step loop fills, one column per IMU sample or integration step."""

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
    """Steps 1 and 2 of a batch: what stays fixed over its run, in the order
    `steploop.integrate` reads it.

    Only the perturbed chambers' valves move (the tested chamber's and those of its group,
    `Protocol.groups`, all on the protocol's schedule), and only punctured chambers
    (`leak_cda_m2` above 0) leak.
    """

    rt: float  # R T, J/kg
    manifold_gain: float  # R T dt / V_manifold
    lag: float  # the step over the plunger's time constant
    p_atm: float
    pump_free_kg_s: float  # the pump's mass flow against 0 kPa gauge
    pump_stall_pa: float
    pulsation: float  # the pump's relative flow pulsation at its stroke frequency
    stroke_rad_s: float  # 2 pi times the stroke frequency
    channel_diameter_m: float
    viscosity_pa_s: float
    inlet: np.ndarray  # (P, 2) the protocol's (open, close) commands, s
    exhaust: np.ndarray  # (Q, 2)
    test: np.ndarray  # (B, G) the perturbed chambers' indices, the tested first; -1 pads
    inlet_delay_s: np.ndarray  # (B, G, 2)
    exhaust_delay_s: np.ndarray  # (B, G, 2)
    inlet_cda_m2: np.ndarray  # (B, G)
    exhaust_cda_m2: np.ndarray  # (B, G)
    leak_cda_m2: np.ndarray  # (B, K)
    cavity_volume_m3: np.ndarray  # (B, K) at 0 kPa gauge
    line_volume_m3: np.ndarray  # (B, K) the valves' side of the channel, rigid
    compliance_m3_per_pa: np.ndarray  # (B, K) the cavity's
    channel_length_m: np.ndarray  # (K,)
    stroke_phase: np.ndarray  # (B,) the pump's strokes at the episode's start

    @classmethod
    def for_batch(
        cls, params: SimParams, phys: BatchPhysics, protocol: Protocol, geo: ChainGeometry
    ) -> _GasStep:
        gas, pn = params.gas, params.pneumatics
        dt = params.dt_ms * 1e-3
        rt = gas.r_specific * gas.temperature_k
        rho_atm = gas.p_atm / rt
        cavity_m3, line_m3 = split_volume(phys.volume_m3, pn)
        return cls(
            rt=rt,
            manifold_gain=dt * rt / (pn.manifold_volume_ml * 1e-6),
            lag=dt / (pn.valve_time_constant_ms * 1e-3),
            p_atm=gas.p_atm,
            pump_free_kg_s=rho_atm * (pn.pump_flow_lpm * 1e-3 / 60.0),
            pump_stall_pa=pn.pump_stall_kpa * 1e3,
            pulsation=params.variation.pump_pulsation,
            stroke_rad_s=2.0 * np.pi * pn.pump_stroke_hz,
            channel_diameter_m=pn.channel_diameter_mm * 1e-3,
            viscosity_pa_s=gas.viscosity_pa_s,
            inlet=_pulses_s(protocol, Valve.INLET),
            exhaust=_pulses_s(protocol, Valve.EXHAUST),
            test=np.ascontiguousarray(_with_group(phys.test_index, phys.group_index), np.int64),
            inlet_delay_s=_contiguous(_with_group(phys.inlet_delay_s, phys.group_inlet_delay_s)),
            exhaust_delay_s=_contiguous(
                _with_group(phys.exhaust_delay_s, phys.group_exhaust_delay_s)
            ),
            inlet_cda_m2=_contiguous(_with_group(phys.inlet_cda_m2, phys.group_inlet_cda_m2)),
            exhaust_cda_m2=_contiguous(_with_group(phys.exhaust_cda_m2, phys.group_exhaust_cda_m2)),
            leak_cda_m2=_contiguous(phys.puncture_cda_m2),
            cavity_volume_m3=_contiguous(cavity_m3),
            line_volume_m3=_contiguous(line_m3),
            compliance_m3_per_pa=_contiguous(phys.compliance_m3_per_pa),
            channel_length_m=_contiguous(channel_lengths_m(geo.length, pn.channel_lead_mm)),
            stroke_phase=_contiguous(phys.pump_phase_rad),
        )

    def scalars(self) -> tuple[float, ...]:
        return (
            self.rt,
            self.manifold_gain,
            self.lag,
            self.p_atm,
            self.pump_free_kg_s,
            self.pump_stall_pa,
            self.pulsation,
            self.stroke_rad_s,
            self.channel_diameter_m,
            self.viscosity_pa_s,
        )


@dataclass(frozen=True)
class _BendingStep:
    """Step 3 of a batch, with its linear operator fixed at the episode's start.

    BDF2 (second order, L-stable: no numerical damping of the slow modes to speak of,
    the stiff fast modes damped): A v' = M h_v + (2 dt / 3) (f - K h_theta), with one
    product advancing the rates: omega' = P omega + dt Q tau.
    """

    stiffening_per_pa: float
    k_contact: float
    c_contact: float
    gravity: float
    h: float  # 2 dt / 3
    step_matrix: np.ndarray  # (B, K, 2K): [P, h Q]
    k_ref: np.ndarray  # (B, K) the stiffness the operator was built with
    stiffness_nm_per_rad: np.ndarray  # (B, K) at 0 kPa
    moment_nm_per_pa: np.ndarray  # (B, K)
    weight_g: np.ndarray  # (K,) the weight below each joint times its lever, N m
    length: np.ndarray  # (K,) of each segment, m
    wall: np.ndarray  # (B,) the object's position (inf: no contact)

    @classmethod
    def for_batch(
        cls,
        geo: ChainGeometry,
        params: SimParams,
        phys: BatchPhysics,
        start: _Start,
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
            stiffening_per_pa=me.pressure_stiffening_per_kpa * 1e-3,
            k_contact=me.contact_stiffness_n_per_m,
            c_contact=me.contact_damping_ns_per_m,
            gravity=me.gravity,
            h=h,
            step_matrix=_contiguous(np.concatenate([pm, h * q], axis=-1)),
            k_ref=_contiguous(k_ref),
            stiffness_nm_per_rad=_contiguous(phys.stiffness_nm_per_rad),
            moment_nm_per_pa=_contiguous(phys.moment_nm_per_pa),
            weight_g=_contiguous(me.gravity * geo.length * geo.mass_below),
            length=_contiguous(geo.length),
            wall=_contiguous(wall),
        )

    def scalars(self) -> tuple[float, ...]:
        return (self.stiffening_per_pa, self.k_contact, self.c_contact, self.gravity, self.h)


def _pulses_s(protocol: Protocol, valve: Valve) -> np.ndarray:
    """The protocol's commands to one valve as (open, close) times in seconds, (P, 2)."""
    return np.array(
        [
            (c.start_ms * 1e-3, (c.start_ms + c.duration_ms) * 1e-3)
            for c in protocol.commands
            if c.valve is valve
        ],
        dtype=np.float64,
    ).reshape(-1, 2)


def _take(phys: BatchPhysics, rows: np.ndarray) -> BatchPhysics:
    """The episodes `rows` of a batch."""
    return BatchPhysics(
        **{
            f.name: _rows(getattr(phys, f.name), rows, phys.size)
            for f in dataclasses.fields(BatchPhysics)
        }
    )


def _rows(x: np.ndarray, rows: np.ndarray, size: int) -> np.ndarray:
    """`x[rows]`; a group field left at its empty default (a batch built without
    `sample_batch`) stays as it is."""
    return x[rows] if len(x) == size else x


def _with_group(tested: np.ndarray, group: np.ndarray) -> np.ndarray:
    """The tested chamber's (B, ...) values as column 0 before its group's (B, G, ...)."""
    if group.shape[0] != tested.shape[0]:  # a batch built without groups
        group = np.zeros((tested.shape[0], 0, *tested.shape[1:]), dtype=tested.dtype)
    return np.concatenate([tested[:, None], group.astype(tested.dtype)], axis=1)


def _diag(x: np.ndarray) -> np.ndarray:
    return x[:, :, None] * np.eye(x.shape[-1])[None]


def _contiguous(x: np.ndarray) -> np.ndarray:
    """As the compiled loop takes its arrays: C-ordered float64 (one compiled version)."""
    return np.ascontiguousarray(x, dtype=np.float64)
