"""The parameters a calibration fits, their bounds, and the optimiser's coordinates.

What is fitted is what the paper's Dataset 1 statistics can see and the model only
estimates. Dataset 1 measures how a punctured chamber's response to the perturbation
pulses stands out against how closely working episodes repeat, so two kinds of
parameter set its statistics:

- the episode-to-episode variation magnitudes (`variation.*`): how closely one episode
  repeats the last;
- the estimated physics of the actuator and its pneumatics (`PHYSICAL`): how large a
  puncture's signature is against that spread and against the IMU's noise floor, and
  how it differs between chambers (the pulse's pressure step through the chamber's
  volume and compliance and the valves' timing, the pre-inflation pressure a puncture
  loses, the bending moment, stiffness and damping that turn pressure into tip
  motion, the noise floor of the IMU as mounted on the rig).

Every one is bounded by its documented physical range (`params.param_ranges`,
docs/simulator.md section 6) and nothing else: no bound is chosen for the fit. Left
fixed, with the reason (`not_fitted`): every parameter with a datasheet or physics
source (D, P), unless its documented range is itself a statement about the rig rather
than the part (the silicone's modulus: the range spans the casting silicones, and the
paper's actuator is the softest of them, Ecoflex 00-50; the IMU's noise densities: the
range is the datasheet's typical value plus what a board and its supply add); the rig
unit's spreads between chambers and valves (drawn once per built rig, not per episode);
periods and phases; and what a Dataset 1 campaign does not exercise (tip contact, the
pressure and force sensors, the rig clock between episodes).

The optimiser works on the log of each parameter, scaled so that the physical range
is [0, 1]: every fitted quantity is a scale (a magnitude, a volume, a stiffness), a
tenth as much is as far from the default as ten times as much, and every coordinate has
the same extent. A range that starts at 0 starts, in these coordinates, at `LOG_FLOOR`
of its top: a thousandth of the largest physical spread is no spread at all for the
statistics.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from punctures.errors import InvalidInput
from punctures.recorder.sim.params import PhysicalRange, SimParams, Source, param_ranges

LOG_FLOOR = 1e-3
VARIATION = "variation"

# The estimated physics a Dataset 1 campaign exercises, and what it sets there.
PHYSICAL: dict[str, str] = {
    "pneumatics.chamber_volume_ml": "the pressure step of a 20 ms pulse's air mass",
    "pneumatics.chamber_compliance_ml_per_kpa": "the pressure step of a pulse (ballooning)",
    "pneumatics.channel_diameter_mm": (
        "how slowly a pulse's air reaches the cavity through the internal channel, the "
        "more so the further the chamber is from the base"
    ),
    "pneumatics.line_volume_ml": "how much of a pulse's air waits in the line for the channel",
    "pneumatics.puncture_cd": "how fast a pulse's air leaves through the hole",
    "pneumatics.valve_close_delay_ms": "how long a 20 ms command holds the valve open",
    "pneumatics.valve_time_constant_ms": "how sharply a valve opens and closes",
    "pneumatics.manifold_volume_ml": "how far the supply sags during an inflation pulse",
    "pneumatics.nominal_pressure_kpa": "the pre-inflation a punctured chamber has lost",
    "mechanics.bending_stiffness_nm_per_rad": (
        "tip motion per moment, and against gravity; the paper's Ecoflex 00-50 is the "
        "softest silicone of the documented range"
    ),
    "mechanics.pressure_stiffening_per_kpa": "how much an inflated chamber stiffens",
    "mechanics.moment_nm_per_kpa": "the bending moment of a chamber's pressure",
    "mechanics.damping_s": "how long the actuator rings after a pulse (silicone loss)",
    "mechanics.segment_mass_g": "the chain's inertia and gravity load",
    "imu_noise.accel_noise_ug_per_rthz": (
        "the accelerometer's noise floor; the range is the datasheet's typical value "
        "plus board and supply noise"
    ),
    "imu_noise.gyro_noise_dps_per_rthz": (
        "the gyroscope's noise floor; the range is the datasheet's typical value plus "
        "board and supply noise"
    ),
}

# The estimated parameters left fixed, and why: fitting them would move them at random
# (Dataset 1 does not see them) or they are not a per-episode quantity.
# A campaign is recorded on one rig unit, drawn from the seed: a spread between its
# chambers fitted to one campaign would fit that draw, not the spread of built rigs.
_UNIT_SPREAD = "rig-unit spread, drawn once per built rig, not episode-to-episode variation"
_NOT_EXERCISED: dict[str, str] = {
    "variation.contact_preload_std_mm": "Dataset 1 has no tip contact",
    "variation.temperature_period_s": "a period of the lab's temperature cycle, not a magnitude",
    "variation.chamber_volume_cv": _UNIT_SPREAD,
    "variation.compliance_cv": _UNIT_SPREAD,
    "variation.moment_cv": _UNIT_SPREAD,
    "variation.stiffness_cv": _UNIT_SPREAD,
    "variation.orifice_cv": _UNIT_SPREAD,
    "variation.valve_delay_std_ms": _UNIT_SPREAD,
    "imu_noise.misalignment_deg_std": _UNIT_SPREAD,
    "imu_noise.drift_period_s": "a period of the lab's temperature cycle, not a magnitude",
    "gas.temperature_k": "the lab air's temperature only scales R T, as the volumes do",
    "pneumatics.pump_stroke_hz": "a frequency; the pulsation's magnitude is fitted",
    "mechanics.segment_length_mm": "the geometry, which the stiffness and moment absorb",
    "pneumatics.channel_lead_mm": "the channels' common length, which their bore absorbs",
    "mechanics.segment_width_mm": "the geometry, which the stiffness and moment absorb",
    "mechanics.contact_stiffness_n_per_m": "Dataset 1 has no tip contact",
    "mechanics.contact_damping_ns_per_m": "Dataset 1 has no tip contact",
    "mechanics.contact_preload_mm": "Dataset 1 has no tip contact",
    "pressure_sensor.noise_kpa": "Dataset 1 records no pressure",
    "force_sensor.noise_n": "Dataset 1 records no force",
    "inter_episode_s": "the rig clock between episodes, not the episodes",
}


def not_fitted() -> dict[str, str]:
    """Every parameter a calibration leaves as it is, by dotted key, with the reason."""
    out: dict[str, str] = {}
    for key, rng in param_ranges().items():
        if key in PHYSICAL or _is_variation(key):
            continue
        if key in _NOT_EXERCISED:
            out[key] = _NOT_EXERCISED[key]
        elif rng.source != Source.ESTIMATE:
            out[key] = f"documented ({rng.source.value}: {rng.why}), not an estimate"
        else:  # an estimate nobody has classified yet: refuse to guess
            raise AssertionError(f"{key}: an estimate the calibration neither fits nor excludes")
    return out


def _is_variation(key: str) -> bool:
    return key.startswith(VARIATION + ".") and key not in _NOT_EXERCISED


@dataclass(frozen=True)
class FittedParameter:
    """One fitted parameter: its dotted key, its physical range and log-coordinate span."""

    key: str  # "variation.valve_open_jitter_ms", "mechanics.damping_s"
    range: PhysicalRange

    @property
    def group(self) -> str | None:
        """The `SimParams` group the parameter is in (None for a top-level field)."""
        return self.key.split(".", 1)[0] if "." in self.key else None

    @property
    def field(self) -> str:
        return self.key.rsplit(".", 1)[-1]

    @property
    def log_low(self) -> float:
        return math.log(max(self.range.low, LOG_FLOOR * self.range.high))

    @property
    def log_high(self) -> float:
        return math.log(self.range.high)

    def to_unit(self, value: float) -> float:
        """The optimiser's coordinate of `value` (0 at the range's floor, 1 at its top)."""
        if value <= 0:
            return 0.0
        u = (math.log(value) - self.log_low) / (self.log_high - self.log_low)
        return min(max(u, 0.0), 1.0)

    def from_unit(self, u: float) -> float:
        """The value at coordinate `u`, clipped into [0, 1] and so into the range."""
        u = min(max(float(u), 0.0), 1.0)
        value = math.exp(self.log_low + u * (self.log_high - self.log_low))
        return min(max(value, self.range.low), self.range.high)

    def value_of(self, params: SimParams) -> float:
        holder: Any = getattr(params, self.group) if self.group else params
        return float(getattr(holder, self.field))


@dataclass(frozen=True)
class ParameterSpace:
    """The fitted parameters in a fixed order, around a base `SimParams`."""

    base: SimParams
    parameters: tuple[FittedParameter, ...]

    @property
    def keys(self) -> tuple[str, ...]:
        return tuple(p.key for p in self.parameters)

    @property
    def dimension(self) -> int:
        return len(self.parameters)

    def bounds(self) -> list[tuple[float, float]]:
        """The optimiser's bounds: [0, 1] for every coordinate (the physical ranges)."""
        return [(0.0, 1.0)] * self.dimension

    def values(self, params: SimParams) -> dict[str, float]:
        return {p.key: p.value_of(params) for p in self.parameters}

    def start(self) -> np.ndarray:
        """The base parameters' coordinates: where the fit starts."""
        start = self.values(self.base)
        return np.array([p.to_unit(start[p.key]) for p in self.parameters])

    def params_at(self, u: np.ndarray) -> SimParams:
        """The base parameters with the fitted ones set from coordinates `u`."""
        if len(u) != self.dimension:
            raise ValueError(f"expected {self.dimension} coordinates, got {len(u)}")
        base, start = self.values(self.base), self.start()
        groups: dict[str | None, dict[str, float]] = {}
        for p, x, x0 in zip(self.parameters, u, start, strict=True):
            # at the start's coordinate, the base value itself (exp(log(x)) is not always x)
            groups.setdefault(p.group, {})[p.field] = base[p.key] if x == x0 else p.from_unit(x)
        top: dict[str, Any] = dict(groups.pop(None, {}))
        for group, changes in groups.items():
            assert group is not None
            top[group] = replace(getattr(self.base, group), **changes)
        return replace(self.base, **top)


def fittable() -> dict[str, PhysicalRange]:
    """Every parameter a calibration may fit, by dotted key, with its physical range:
    the episode-to-episode variation magnitudes, then the estimated physics."""
    ranges = param_ranges()
    variation = {k: r for k, r in ranges.items() if _is_variation(k)}
    return {**variation, **{k: ranges[k] for k in PHYSICAL}}


def calibration_space(
    base: SimParams | None = None, keys: Sequence[str] | None = None
) -> ParameterSpace:
    """The fittable parameters of `base` (default: the defaults); `keys` fits only those
    (`variation.valve_open_jitter_ms`, `mechanics.damping_s`, ...), the others stay."""
    ranges = fittable()
    chosen = list(ranges) if not keys else list(dict.fromkeys(keys))
    for key in chosen:
        if key not in ranges:
            why = not_fitted().get(key)
            raise InvalidInput(
                "--fit",
                f"{key!r} is not fitted ({why})"
                if why
                else f"{key!r} is not a parameter of the simulated rig; fittable: "
                + ", ".join(ranges),
            )
    return ParameterSpace(base or SimParams(), tuple(FittedParameter(k, ranges[k]) for k in chosen))
