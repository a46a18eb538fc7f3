"""The physical quantities of one batch of episodes, and how a rig's variation sets them.

`RigUnit` is one built actuator (its chambers, valves and IMU differ from the nominal
design by fixed amounts, drawn once from the rig's seed). `BatchPhysics` holds, for each
episode of a batch, every quantity the integrator needs, with the episode-to-episode
variation (pre-inflation pressure, valve jitter, pump phase, silicone temperature, hole
size, residual motion) drawn from that episode's own generator, so an episode is the
same whatever batch it is simulated in.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from punctures.recorder.conditions import Condition
from punctures.recorder.sim.imu import MpuImperfections, rotation_matrix, sample_imperfections
from punctures.recorder.sim.params import SimParams
from punctures.recorder.sim.pneumatics import circle_area_m2


@dataclass(frozen=True)
class RigUnit:
    """Per-chamber and per-valve deviations of one physical actuator from the design."""

    volume_m3: np.ndarray  # (K,) at 0 kPa gauge
    compliance_m3_per_pa: np.ndarray  # (K,)
    moment_nm_per_pa: np.ndarray  # (K,)
    stiffness_nm_per_rad: np.ndarray  # (K,) at 0 kPa gauge
    inlet_cda_m2: np.ndarray  # (K,)
    exhaust_cda_m2: np.ndarray  # (K,)
    open_delay_s: np.ndarray  # (K, 2) inlet, exhaust
    close_delay_s: np.ndarray  # (K, 2)
    imu: MpuImperfections
    # Phase of the lab's temperature cycle on the rig clock (drawn with the unit, like the
    # IMU's drift phase; a unit stated by hand may leave it at 0).
    temperature_phase_rad: float = 0.0

    @classmethod
    def sample(cls, params: SimParams, n_chambers: int, rng: np.random.Generator) -> RigUnit:
        pn, me, va = params.pneumatics, params.mechanics, params.variation

        def spread(
            nominal: np.ndarray | float, cv: float, shape: tuple[int, ...] = (n_chambers,)
        ) -> np.ndarray:
            # Lognormal keeps physical quantities positive for any cv.
            return nominal * _lognormal(cv, rng.standard_normal(shape))

        area = circle_area_m2(pn.valve_orifice_mm) * pn.valve_cd
        return cls(
            volume_m3=spread(pn.chamber_volume_ml * 1e-6, va.chamber_volume_cv),
            compliance_m3_per_pa=spread(pn.chamber_compliance_ml_per_kpa * 1e-9, va.compliance_cv),
            moment_nm_per_pa=spread(me.moment_nm_per_kpa * 1e-3, va.moment_cv),
            stiffness_nm_per_rad=spread(me.bending_stiffness_nm_per_rad, va.stiffness_cv),
            inlet_cda_m2=spread(area, va.orifice_cv),
            exhaust_cda_m2=spread(area, va.orifice_cv),
            open_delay_s=1e-3
            * np.maximum(
                pn.valve_open_delay_ms
                + va.valve_delay_std_ms * rng.standard_normal((n_chambers, 2)),
                0.5,
            ),
            close_delay_s=1e-3
            * np.maximum(
                pn.valve_close_delay_ms
                + va.valve_delay_std_ms * rng.standard_normal((n_chambers, 2)),
                0.5,
            ),
            imu=sample_imperfections(params.imu_noise, rng),
            temperature_phase_rad=float(rng.uniform(0.0, 2.0 * np.pi)),
        )


@dataclass(frozen=True)
class BatchPhysics:
    """Everything the integrator needs for B episodes; arrays lead with the batch axis."""

    test_index: np.ndarray  # (B,) 0-based index of the chamber under test
    p0_gauge_pa: np.ndarray  # (B, K) chamber pressure at the start
    puncture_cda_m2: np.ndarray  # (B, K), 0 for intact chambers
    supply_gauge_pa: np.ndarray  # (B,) manifold pressure at the start
    pump_phase_rad: np.ndarray  # (B,) of the pump's strokes at the episode's start
    volume_m3: np.ndarray  # (B, K)
    compliance_m3_per_pa: np.ndarray  # (B, K)
    moment_nm_per_pa: np.ndarray  # (B, K)
    stiffness_nm_per_rad: np.ndarray  # (B, K) at the episode's silicone temperature
    damping_s: np.ndarray  # (B,) Rayleigh stiffness-proportional coefficient
    temperature_offset_k: np.ndarray  # (B,) silicone temperature less the nominal
    inlet_cda_m2: np.ndarray  # (B,) of the chamber under test
    exhaust_cda_m2: np.ndarray  # (B,)
    inlet_delay_s: np.ndarray  # (B, 2) open, close delay of its inlet valve
    exhaust_delay_s: np.ndarray  # (B, 2)
    contact: np.ndarray  # (B,) bool
    contact_preload_m: np.ndarray  # (B,) object placed this far inside the free tip position
    residual_tip_m: np.ndarray  # (B, 2) first-mode tip displacement, and rate / omega_1
    # The condition's options (docs/simulator.md, "Conditions"); the nominal values
    # leave the episode as it was before there were options.
    segment_mass_factor: np.ndarray  # (B,) the elastomer's density on the segments' mass
    stiffening_factor: np.ndarray  # (B,) on `pressure_stiffening_per_kpa`
    tip_force: np.ndarray  # (B, 4) downward tip force N, its amplitude N, rad/s, phase
    wall_motion: np.ndarray  # (B, 3) the object's amplitude m, rad/s, phase
    imu_segment: np.ndarray  # (B,) 0-based segment the IMU sits on
    imu_lever: np.ndarray  # (B, K) length of each segment up to the IMU, m
    imu_rotation: np.ndarray  # (B, 3, 3) the mount's turn: measured = R ideal
    campaign_time_s: np.ndarray  # (B,) episode start on the rig clock
    # Chambers perturbed with the chamber under test (`Protocol.groups`): 0-based, -1 pads
    # a batch whose episodes perturb fewer; their valves as the tested chamber's above.
    group_index: np.ndarray = field(default_factory=lambda: np.zeros((0, 0), np.int64))  # (B, G)
    group_inlet_cda_m2: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))  # (B, G)
    group_exhaust_cda_m2: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    group_inlet_delay_s: np.ndarray = field(default_factory=lambda: np.zeros((0, 0, 2)))
    group_exhaust_delay_s: np.ndarray = field(default_factory=lambda: np.zeros((0, 0, 2)))

    @property
    def size(self) -> int:
        return len(self.test_index)


def sample_batch(
    params: SimParams,
    unit: RigUnit,
    chambers: Sequence[int],
    conditions: Sequence[Condition],
    nominal_pressure_kpa: float,
    rngs: Sequence[np.random.Generator],
    campaign_time_s: Sequence[float],
    together: Sequence[Sequence[int]] | None = None,
) -> BatchPhysics:
    """Draw each episode's variation from its own generator and stack the batch.

    The draws of one episode are made in a fixed order (pneumatic start, elasticity,
    valve jitter, contact and motion): changing it changes every simulated episode.
    `campaign_time_s` is each episode's start on the rig clock (the lab's temperature).
    The condition's options draw nothing: they act on the drawn quantities afterwards
    (`_options`), so an episode under a nominal condition is what it always was.
    `together` gives, per episode, the other chambers perturbed with it; their valve
    jitter is drawn last, so the chamber under test's draws are those of the episode
    without them.
    """
    rows: dict[str, list[np.ndarray]] = {}
    others = [tuple(t) for t in together] if together is not None else [()] * len(chambers)
    group_rows: list[list[Row]] = []
    for chamber, condition, rng, time_s, also in zip(
        chambers, conditions, rngs, campaign_time_s, others, strict=True
    ):
        i = chamber - 1
        episode = {
            **_pneumatic_start(params, unit, i, condition, nominal_pressure_kpa, rng),
            **_elasticity(params, unit, time_s, rng, _offset_k(condition)),
            **_valves(params, unit, i, rng),
            **_contact_and_motion(params, condition, rng),
        }
        del episode["index"]
        drawn_inlet = float(episode["inlet_cda_m2"])
        episode.update(_options(params, condition, episode, time_s, len(unit.volume_m3)))
        for name, value in episode.items():
            rows.setdefault(name, []).append(np.asarray(value))
        # the options' gas factor (warmer air flows faster) on the group's valves alike
        gas = float(episode["inlet_cda_m2"]) / drawn_inlet if drawn_inlet else 1.0
        group_rows.append([_gas_scaled(_valves(params, unit, c - 1, rng), gas) for c in also])
    rows["campaign_time_s"] = [np.asarray(t, dtype=float) for t in campaign_time_s]
    stacked = {name: np.stack(values) for name, values in rows.items()}
    return BatchPhysics(**stacked, **_groups(group_rows))


def _gas_scaled(valves: Row, factor: float) -> Row:
    return {
        **valves,
        "inlet_cda_m2": float(valves["inlet_cda_m2"]) * factor,
        "exhaust_cda_m2": float(valves["exhaust_cda_m2"]) * factor,
    }


def _groups(group_rows: list[list[Row]]) -> dict[str, np.ndarray]:
    """The other perturbed chambers' valves as (B, G) arrays, -1 / 0 padded."""
    b, g = len(group_rows), max((len(r) for r in group_rows), default=0)
    index = np.full((b, g), -1, dtype=np.int64)
    inlet, exhaust = np.zeros((b, g)), np.zeros((b, g))
    inlet_delay, exhaust_delay = np.zeros((b, g, 2)), np.zeros((b, g, 2))
    for e, valves in enumerate(group_rows):
        for j, v in enumerate(valves):
            index[e, j] = int(v["index"])
            inlet[e, j] = v["inlet_cda_m2"]
            exhaust[e, j] = v["exhaust_cda_m2"]
            inlet_delay[e, j] = v["inlet_delay_s"]
            exhaust_delay[e, j] = v["exhaust_delay_s"]
    return {
        "group_index": index,
        "group_inlet_cda_m2": inlet,
        "group_exhaust_cda_m2": exhaust,
        "group_inlet_delay_s": inlet_delay,
        "group_exhaust_delay_s": exhaust_delay,
    }


Row = dict[str, np.ndarray | float | int | bool]


def _pneumatic_start(
    params: SimParams,
    unit: RigUnit,
    i: int,
    condition: Condition,
    nominal_pressure_kpa: float,
    rng: np.random.Generator,
) -> Row:
    """Chamber and manifold pressures at the start, the chambers' gas volumes, the holes."""
    va, k = params.variation, len(unit.volume_m3)
    # Timed filling reaches the nominal pressure only approximately; a punctured
    # chamber cannot hold it and has leaked to ambient before the episode starts.
    p0 = 1e3 * (
        nominal_pressure_kpa
        + va.pressure_episode_std_kpa * rng.standard_normal()
        + va.pressure_chamber_std_kpa * rng.standard_normal(k)
    )
    diameters = np.array([condition.diameter_mm(c + 1) for c in range(k)])
    p0 = np.where(diameters > 0, 0.0, p0)
    supply = 1e3 * params.pneumatics.pump_stall_kpa * 0.95
    supply += 1e3 * va.supply_std_kpa * rng.standard_normal()
    # Each hole's effective area this episode (drawn for every chamber, so the number of
    # draws does not depend on the condition).
    hole = _lognormal(va.puncture_area_cv, rng.standard_normal(k))
    return {
        "test_index": i,
        "p0_gauge_pa": p0,
        "puncture_cda_m2": params.pneumatics.puncture_cd * circle_area_m2(diameters) * hole,
        "supply_gauge_pa": supply,
        "pump_phase_rad": rng.uniform(0.0, 2.0 * np.pi),
        "volume_m3": unit.volume_m3,
        "compliance_m3_per_pa": unit.compliance_m3_per_pa,
    }


def _offset_k(condition: Condition) -> float:
    return condition.temperature.offset_k if condition.temperature is not None else 0.0


def _elasticity(
    params: SimParams, unit: RigUnit, time_s: float, rng: np.random.Generator, offset_k: float
) -> Row:
    """Bending moment per pressure, stiffness and damping at the episode's silicone
    temperature: the lab's slow cycle on the rig clock plus the episode's scatter, plus
    the condition's temperature offset."""
    va, me = params.variation, params.mechanics
    cycle = np.sin(2 * np.pi * time_s / va.temperature_period_s + unit.temperature_phase_rad)
    dt_k = va.temperature_drift_k * cycle + va.temperature_episode_std_k * rng.standard_normal()
    dt_k = dt_k + offset_k
    return {
        "moment_nm_per_pa": unit.moment_nm_per_pa,
        "stiffness_nm_per_rad": unit.stiffness_nm_per_rad * (1 + me.modulus_per_k * dt_k),
        "damping_s": me.damping_s * np.exp(me.damping_per_k * dt_k),
        "temperature_offset_k": dt_k,
    }


def _valves(params: SimParams, unit: RigUnit, i: int, rng: np.random.Generator) -> Row:
    """The tested chamber's valves: their areas and their delays with this episode's jitter
    (opening and closing of the inlet, then of the exhaust)."""
    va = params.variation
    scale = 1e-3 * np.array([va.valve_open_jitter_ms, va.valve_close_jitter_ms] * 2)
    jitter = scale * rng.standard_normal(4)
    return {
        "index": i,
        "inlet_cda_m2": unit.inlet_cda_m2[i],
        "exhaust_cda_m2": unit.exhaust_cda_m2[i],
        "inlet_delay_s": np.maximum(
            [unit.open_delay_s[i, 0] + jitter[0], unit.close_delay_s[i, 0] + jitter[1]], 0.0
        ),
        "exhaust_delay_s": np.maximum(
            [unit.open_delay_s[i, 1] + jitter[2], unit.close_delay_s[i, 1] + jitter[3]], 0.0
        ),
    }


def _contact_and_motion(params: SimParams, condition: Condition, rng: np.random.Generator) -> Row:
    """Where the object is (when there is one) and how the chain is moving at the start."""
    va, me = params.variation, params.mechanics
    return {
        "contact": condition.contact,
        "contact_preload_m": 1e-3
        * max(me.contact_preload_mm + va.contact_preload_std_mm * rng.standard_normal(), 0.0),
        "residual_tip_m": 1e-3 * va.residual_tip_mm * rng.standard_normal(2),
    }


def _options(params: SimParams, condition: Condition, episode: Row, time_s: float, k: int) -> Row:
    """The condition's options on one episode's drawn quantities (docs/simulator.md,
    "Conditions"): the elastomer relative to the profile's Ecoflex 00-50, the warmer
    air's faster flows, the object's shift and motion, the tip load, the IMU's mount."""
    if not condition.simulator_only:  # most episodes: the same row every time
        return _nominal_options(params.mechanics.segment_length_mm, k)
    ratios = condition.elastomer.ratios()
    gas_factor = 1.0
    if condition.temperature is not None:
        t = params.gas.temperature_k
        # dp/dt of an orifice's flow goes with R T m, m with 1 / sqrt(R T): sqrt(T).
        gas_factor = float(np.sqrt((t + condition.temperature.offset_k) / t))
    out: Row = {
        "segment_mass_factor": ratios.density,
        "stiffening_factor": 1.0 / ratios.stiffness,
        "tip_force": np.zeros(4),
        "wall_motion": np.zeros(3),
    }
    if not ratios.nominal:
        # Moment per kPa is the pressure on the section (geometry); compliance, the wall
        # stretching, goes with 1 / E as the stiffness goes with E.
        out["stiffness_nm_per_rad"] = np.asarray(episode["stiffness_nm_per_rad"]) * ratios.stiffness
        out["damping_s"] = float(episode["damping_s"]) * ratios.damping
        out["compliance_m3_per_pa"] = np.asarray(episode["compliance_m3_per_pa"]) / ratios.stiffness
    if gas_factor != 1.0:
        for name in ("puncture_cda_m2", "inlet_cda_m2", "exhaust_cda_m2"):
            out[name] = np.asarray(episode[name]) * gas_factor
    load = condition.tip_load
    if load is not None:
        omega = 2 * np.pi * load.frequency_hz
        out["tip_force"] = np.array([load.force_n, load.amplitude_n, omega, omega * time_s])
    motion = condition.contact_motion
    if motion is not None:
        omega = 2 * np.pi * motion.frequency_hz
        out["contact_preload_m"] = float(episode["contact_preload_m"]) + 1e-3 * motion.shift_mm
        out["wall_motion"] = np.array([1e-3 * motion.amplitude_mm, omega, omega * time_s])
    out.update(_imu_mount(params, condition, k))
    return out


@functools.cache
def _nominal_options(segment_length_mm: float, k: int) -> Row:
    """`_options` of a condition without options (its arrays are only ever read)."""
    lever = np.full(k, segment_length_mm * 1e-3)
    return {
        "segment_mass_factor": 1.0,
        "stiffening_factor": 1.0,
        "tip_force": np.zeros(4),
        "wall_motion": np.zeros(3),
        "imu_segment": k - 1,
        "imu_lever": lever,
        "imu_rotation": np.eye(3),
    }


def _imu_mount(params: SimParams, condition: Condition, k: int) -> Row:
    """Where along the chain the IMU sits (its segment and the lever of each segment up
    to it) and how its axes are turned."""
    length = params.mechanics.segment_length_mm * 1e-3
    mount = condition.imu_mount
    offset = 0.0 if mount is None else mount.offset_mm * 1e-3
    position = k * length - offset  # from the base
    segment = min(max(int(np.ceil(position / length - 1e-9)) - 1, 0), k - 1)
    lever = np.zeros(k)
    lever[:segment] = length
    lever[segment] = length * ((position - segment * length) / length if offset else 1.0)
    rotation = np.eye(3)
    if mount is not None:
        rotation = rotation_matrix(np.deg2rad(np.asarray(mount.rotation_deg))).T
    return {"imu_segment": segment, "imu_lever": lever, "imu_rotation": rotation}


def _lognormal(cv: float, z: np.ndarray) -> np.ndarray:
    """Positive factors of mean 1 and (for small cv) coefficient of variation cv."""
    return np.exp(cv * z - cv**2 / 2)
