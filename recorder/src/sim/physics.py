"""The physical quantities of one batch of episodes, and how a rig's variation sets them.

`RigUnit` is one built actuator (its chambers, valves and IMU differ from the nominal
design by fixed amounts, drawn once from the rig's seed). `BatchPhysics` holds, for each
episode of a batch, every quantity the integrator needs, with the episode-to-episode
variation (pre-inflation pressure, valve jitter, temperature) drawn from that episode's
own generator, so an episode is the same whatever batch it is simulated in.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from punctures.recorder.conditions import Condition
from punctures.recorder.sim.imu import MpuImperfections, sample_imperfections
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

    @classmethod
    def sample(cls, params: SimParams, n_chambers: int, rng: np.random.Generator) -> RigUnit:
        pn, me, va = params.pneumatics, params.mechanics, params.variation

        def spread(nominal: float, cv: float, shape: tuple[int, ...] = (n_chambers,)) -> np.ndarray:
            # Lognormal keeps physical quantities positive for any cv.
            return nominal * np.exp(cv * rng.standard_normal(shape) - cv**2 / 2)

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
        )


@dataclass(frozen=True)
class BatchPhysics:
    """Everything the integrator needs for B episodes; arrays lead with the batch axis."""

    test_index: np.ndarray  # (B,) 0-based index of the chamber under test
    p0_gauge_pa: np.ndarray  # (B, K) chamber pressure at the start
    puncture_cda_m2: np.ndarray  # (B, K), 0 for intact chambers
    supply_gauge_pa: np.ndarray  # (B,) manifold pressure at the start
    volume_m3: np.ndarray  # (B, K)
    compliance_m3_per_pa: np.ndarray  # (B, K)
    moment_nm_per_pa: np.ndarray  # (B, K)
    stiffness_nm_per_rad: np.ndarray  # (B, K)
    damping_s: np.ndarray  # (B,) Rayleigh stiffness-proportional coefficient
    inlet_cda_m2: np.ndarray  # (B,) of the chamber under test
    exhaust_cda_m2: np.ndarray  # (B,)
    inlet_delay_s: np.ndarray  # (B, 2) open, close delay of its inlet valve
    exhaust_delay_s: np.ndarray  # (B, 2)
    contact: np.ndarray  # (B,) bool
    contact_preload_m: np.ndarray  # (B,) object placed this far inside the free tip position
    initial_velocity: np.ndarray  # (B, K) rad/s
    campaign_time_s: np.ndarray  # (B,) episode start on the rig clock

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
) -> BatchPhysics:
    """Draw each episode's variation from its own generator and stack the batch."""
    va, me = params.variation, params.mechanics
    k = len(unit.volume_m3)
    rows: dict[str, list[np.ndarray]] = {}

    def put(name: str, value: np.ndarray | float) -> None:
        rows.setdefault(name, []).append(np.asarray(value))

    for chamber, condition, rng in zip(chambers, conditions, rngs, strict=True):
        i = chamber - 1
        # Timed filling reaches the nominal pressure only approximately; a punctured
        # chamber cannot hold it and has leaked to ambient before the episode starts.
        p0 = 1e3 * (
            nominal_pressure_kpa
            + va.pressure_episode_std_kpa * rng.standard_normal()
            + va.pressure_chamber_std_kpa * rng.standard_normal(k)
        )
        diameters = np.array([condition.diameter_mm(c + 1) for c in range(k)])
        p0 = np.where(diameters > 0, 0.0, p0)
        put("test_index", i)
        put("p0_gauge_pa", p0)
        put("puncture_cda_m2", params.pneumatics.puncture_cd * circle_area_m2(diameters))
        put(
            "supply_gauge_pa",
            1e3 * params.pneumatics.pump_stall_kpa * 0.95
            + 1e3 * va.supply_std_kpa * rng.standard_normal(),
        )
        put("volume_m3", unit.volume_m3)
        put("compliance_m3_per_pa", unit.compliance_m3_per_pa)
        put("moment_nm_per_pa", unit.moment_nm_per_pa)
        put(
            "stiffness_nm_per_rad",
            unit.stiffness_nm_per_rad * (1 + va.stiffness_episode_cv * rng.standard_normal()),
        )
        put("damping_s", me.damping_s * np.exp(va.damping_episode_cv * rng.standard_normal()))
        put("inlet_cda_m2", unit.inlet_cda_m2[i])
        put("exhaust_cda_m2", unit.exhaust_cda_m2[i])
        jitter = 1e-3 * va.valve_jitter_ms * rng.standard_normal(4)
        put(
            "inlet_delay_s",
            np.maximum(
                [unit.open_delay_s[i, 0] + jitter[0], unit.close_delay_s[i, 0] + jitter[1]], 0.0
            ),
        )
        put(
            "exhaust_delay_s",
            np.maximum(
                [unit.open_delay_s[i, 1] + jitter[2], unit.close_delay_s[i, 1] + jitter[3]], 0.0
            ),
        )
        put("contact", condition.contact)
        put(
            "contact_preload_m",
            1e-3
            * max(me.contact_preload_mm + va.contact_preload_std_mm * rng.standard_normal(), 0.0),
        )
        put("initial_velocity", va.initial_velocity_std_rad_s * rng.standard_normal(k))
    rows["campaign_time_s"] = [np.asarray(t, dtype=float) for t in campaign_time_s]
    return BatchPhysics(**{name: np.stack(values) for name, values in rows.items()})
