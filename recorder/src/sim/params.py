"""Every parameter of the simulated rig, with its value, its physical range and its source.

`docs/simulator.md` explains the equations these feed. Each field is declared with
`quantity(default, low, high, unit, source, why)`: the default is the model's value, and
the range is what a physical rig of this design can have (a datasheet's tolerance band,
the physics, or the spread of cast silicone actuators). The range is what a profile is
validated against and what a fit may explore (`physical_range`, `param_ranges`); the
defaults themselves are never checked against it, so a test may still build an ideal
part (no noise) from Python. All are plain frozen dataclasses, so a whole `SimParams` is
written into every recording's metadata and can be reloaded from it.
"""

from __future__ import annotations

import dataclasses
import enum
import math
from dataclasses import asdict, dataclass, field, fields, is_dataclass
from typing import Any

from punctures.errors import InvalidInput
from punctures.recorder.kinds import MAX_CHAMBERS
from punctures.validate import check_int, check_range, from_mapping


class Source(enum.Enum):
    """Where a value and its range come from (the letters of docs/simulator.md, section 6)."""

    DATASHEET = "D"  # a datasheet or vendor sheet
    PHYSICS = "P"  # physics or a standard
    ESTIMATE = "E"  # an estimate for a cast silicone actuator of the paper's size


@dataclass(frozen=True)
class PhysicalRange:
    """The values a parameter can physically take: [low, high] in `unit`, and why."""

    low: float
    high: float
    unit: str
    source: Source
    why: str

    def __post_init__(self) -> None:
        if not (math.isfinite(self.low) and math.isfinite(self.high) and self.low <= self.high):
            raise ValueError(f"a physical range needs low <= high, got [{self.low}, {self.high}]")

    def check(self, key: str, value: Any) -> float:
        """`value` as a float, or `InvalidInput` naming `key`, the value, the range and unit."""
        return check_range(key, value, self.low, self.high, unit=self.unit)

    def contains(self, value: float) -> bool:
        return self.low <= value <= self.high


_RANGE = "punctures.physical_range"  # the one metadata key, read only by `physical_range`


def quantity(default: float, low: float, high: float, unit: str, source: Source, why: str) -> Any:
    """A dataclass field with its default and its physical range (see the module docstring)."""
    return field(default=default, metadata={_RANGE: PhysicalRange(low, high, unit, source, why)})


def physical_range(cls: type, name: str) -> PhysicalRange:
    """The physical range of field `name` of parameter dataclass `cls`."""
    for f in fields(cls):
        if f.name == name and _RANGE in f.metadata:
            rng: PhysicalRange = f.metadata[_RANGE]
            return rng
    raise KeyError(f"{cls.__name__}.{name} has no physical range")


P, D, E = Source.PHYSICS, Source.DATASHEET, Source.ESTIMATE


@dataclass(frozen=True)
class GasParams:
    p_atm: float = quantity(
        101_325.0,
        70_000.0,
        108_500.0,
        "Pa",
        P,
        "standard atmosphere; 70 kPa at a 3000 m lab, 108.5 kPa the weather's record high",
    )
    temperature_k: float = quantity(
        293.15, 283.15, 313.15, "K", E, "lab air, 10-40 °C; the model is isothermal"
    )
    r_specific: float = quantity(
        287.05, 287.0, 296.0, "J/(kg K)", P, "dry air to water-saturated air at 40 °C"
    )
    gamma: float = quantity(1.4, 1.38, 1.41, "", P, "ratio of specific heats of dry to humid air")
    # Pressure ratio above which orifice flow is taken as laminar (linear in dp). The
    # isentropic formula has an infinite slope at dp -> 0; Simscape and ISO 6358 use the
    # same regularisation, with ratios of 0.99-0.999.
    laminar_ratio: float = quantity(0.995, 0.99, 0.999, "", P, "ISO 6358 / Simscape use 0.99-0.999")
    # Dynamic viscosity of air (Sutherland's law): the internal channels' friction.
    viscosity_pa_s: float = quantity(
        1.81e-5, 1.76e-5, 1.91e-5, "Pa s", P, "air at 10-40 °C (Sutherland's law)"
    )


@dataclass(frozen=True)
class PneumaticParams:
    # Chamber gas volume at 0 kPa gauge, its line included: ~3 mL cavity (estimate, a
    # finger-sized cast chamber) plus 0.25 m of 3 mm ID tubing (paper III-B: 1.8 mL).
    chamber_volume_ml: float = quantity(
        5.0,
        2.0,
        15.0,
        "mL",
        E,
        "finger-sized cast cavities of 1-10 mL plus 1-5 mL of supply tubing",
    )
    # The part of that volume on the valves' side of the actuator's internal channel: the
    # tubing from the connector and the connector's bores, rigid. 0.25 m of 3 mm ID.
    line_volume_ml: float = quantity(
        1.8,
        0.2,
        2.0,
        "mL",
        E,
        "0.1-0.3 m of 1.5-3 mm bore tubing and the connector's bores",
    )
    # The paper's actuator feeds each chamber through an internal air channel cast into
    # it (section III-A): from the air inlet at the base, past the chambers below, to the
    # chamber, so the channel of a chamber further from the base is longer.
    channel_diameter_mm: float = quantity(
        1.0,
        0.5,
        3.0,
        "mm",
        E,
        "channels cast around 0.5-3 mm pins or printed cores in finger-sized actuators",
    )
    channel_lead_mm: float = quantity(
        10.0,
        0.0,
        40.0,
        "mm",
        E,
        "from the actuator's air inlet to its first chamber: a base cap of 0-40 mm",
    )
    # Volume added per kPa: silicone chambers balloon; 0.15 mL/kPa grows the chamber by
    # 60 % at 20 kPa (estimate for a thin-walled elastomer chamber).
    chamber_compliance_ml_per_kpa: float = quantity(
        0.15,
        0.01,
        0.5,
        "mL/kPa",
        E,
        "a thick wall that barely grows to a thin one that doubles its volume at 20 kPa",
    )
    # Small 4.5 V 2-way NC solenoid valves (paper III-B) have 0.5-1.0 mm orifices
    # (vendor sheets of such valves); 0.8 mm with Cd 0.65 (sharp-edged orifice, 0.6-0.8).
    valve_orifice_mm: float = quantity(
        0.8, 0.3, 1.5, "mm", D, "miniature 3-12 V solenoid valves: 0.3-1.5 mm orifices"
    )
    valve_cd: float = quantity(
        0.65, 0.55, 0.85, "", P, "sharp-edged (0.6) to rounded short (0.85) orifices"
    )
    # A needle hole in silicone is a short sharp orifice; the elastomer may partly close it.
    puncture_cd: float = quantity(
        0.65, 0.3, 0.85, "", E, "a sharp orifice, down to half of it when the wall closes in"
    )
    valve_open_delay_ms: float = quantity(
        6.0, 2.0, 20.0, "ms", D, "coil current rise and plunger travel (vendor sheets: 5-10 ms)"
    )
    valve_close_delay_ms: float = quantity(
        4.0, 1.0, 15.0, "ms", E, "spring return is faster than opening"
    )
    valve_time_constant_ms: float = quantity(1.5, 0.3, 5.0, "ms", E, "plunger travel once it moves")
    # 370 diaphragm pump (paper III-B): 3 L/min free flow; stall pressure ~55 kPa
    # (vendor sheets quote >= 400 mmHg, 53 kPa). Linear pressure-flow curve between.
    pump_flow_lpm: float = quantity(
        3.0, 0.5, 6.0, "L/min", D, "370-class diaphragm pumps at 3-6 V: 0.5-6 L/min free flow"
    )
    pump_stall_kpa: float = quantity(
        55.0, 30.0, 90.0, "kPa", D, "370-class pumps: 250-650 mmHg maximum pressure"
    )
    # Stroke frequency: a 370 motor at ~4,200 rpm under load, one stroke per turn, so
    # 0.7 mL per stroke at 3 L/min (estimate).
    pump_stroke_hz: float = quantity(
        70.0, 30.0, 150.0, "Hz", E, "a 370 motor at 2,000-9,000 rpm under load, one stroke a turn"
    )
    manifold_volume_ml: float = quantity(
        20.0, 5.0, 100.0, "mL", E, "pump outlet, connector block and supply tubing"
    )
    nominal_pressure_kpa: float = quantity(
        20.0,
        5.0,
        40.0,
        "kPa",
        E,
        "pre-inflation of finger-sized silicone actuators (the paper gives none)",
    )

    def check_line(self, where: str = "pneumatics") -> None:
        """`InvalidInput` unless the line is smaller than the chamber's volume, which
        includes it: a line as large as the whole volume would leave no chamber."""
        if not self.line_volume_ml < self.chamber_volume_ml:
            raise InvalidInput(
                f"{where}.line_volume_ml",
                f"{self.line_volume_ml:g} mL is not below the chamber's volume "
                f"(chamber_volume_ml {self.chamber_volume_ml:g} mL, its line included): "
                "give a smaller line or a larger chamber",
            )


@dataclass(frozen=True)
class MechanicalParams:
    # Chambers, one segment each, numbered from the base (paper Fig. 2: seven). Another
    # count is the same chamber cast more or fewer times: every per-chamber value below
    # (length, mass, stiffness, moment) and in the pneumatics stays that of one chamber,
    # so a 5-chamber actuator is 75 mm long and a 9-chamber one 135 mm (docs/simulator.md).
    chambers: int = quantity(
        7,
        3,
        12,
        "chambers",
        D,
        "paper Fig. 2: seven; cast bending actuators have 3-12 chambers, a valve pair each",
    )
    # Seven segments, one per chamber (paper Fig. 2), each ~15 mm: a 105 mm actuator.
    segment_length_mm: float = quantity(
        15.0, 8.0, 30.0, "mm", E, "seven chambers over a 55-210 mm actuator"
    )
    segment_width_mm: float = quantity(
        20.0, 10.0, 35.0, "mm", E, "finger- to hand-sized cast sections"
    )
    segment_mass_g: float = quantity(
        4.0, 1.5, 12.0, "g", E, "silicone (1.07-1.2 g/mL) of such a segment less its cavity"
    )
    tip_mass_g: float = quantity(
        3.0, 1.0, 8.0, "g", D, "MPU-6050 breakouts weigh 1-3 g, plus wires and glue"
    )
    # Segment bending stiffness EI/L with E ~ 1 MPa (Smooth-Sil / Dragon Skin 30 class),
    # a 20 x 15 mm section: EI = E b h^3 / 12 = 5.6e-3 N m^2, over 15 mm: 0.375 N m/rad;
    # rounded down to 0.35 for the cavities, which take some of the section away.
    bending_stiffness_nm_per_rad: float = quantity(
        0.35,
        0.03,
        1.5,
        "N m/rad",
        P,
        "EI/L for casting silicones of E 0.1-3 MPa (Ecoflex to Sylgard) and these sections",
    )
    # Inflated elastomer stiffens: +1.5 % per kPa (+30 % at 20 kPa; estimate).
    pressure_stiffening_per_kpa: float = quantity(
        0.015, 0.0, 0.05, "1/kPa", E, "none to doubling the stiffness at 20 kPa"
    )
    # Bending moment per kPa: chamber section ~1 cm^2 acting 5 mm off the neutral axis.
    moment_nm_per_kpa: float = quantity(
        5.0e-4,
        1.0e-4,
        2.0e-3,
        "N m/kPa",
        E,
        "chamber sections of 0.4-2 cm² acting 2.5-10 mm off the neutral axis",
    )
    # Stiffness-proportional (Rayleigh) damping coefficient: gives the first bending mode
    # a damping ratio of about 10 %, the higher modes much more (silicone loss factor).
    damping_s: float = quantity(
        0.0055, 0.001, 0.03, "s", E, "first-mode damping ratios of 2-50 % (silicone loss)"
    )
    # Temperature coefficients of the silicone at the lab's temperature (gas.temperature_k).
    # Modulus: rubber elasticity is entropic, E = 3 n k T, so dE/E = dT/T: +0.34 %/K at
    # 293 K for an ideal network (physics). Loss: far above the glass transition (PDMS
    # Tg ~ 150 K) the WLF shift of PDMS (C1 = 6.1, C2 = 69 K at Tg) is d ln aT/dT =
    # -2.2 %/K at 293 K; a loss factor rising as (omega aT)^0.2 in the rubbery plateau
    # falls by ~0.4 %/K (estimate on that physics).
    modulus_per_k: float = quantity(
        1.0 / 293.15,
        -0.01,
        0.005,
        "1/K",
        P,
        "entropic elasticity E ~ T (+1/T); down to filled silicones softening when warm",
    )
    damping_per_k: float = quantity(
        -0.004,
        -0.02,
        0.0,
        "1/K",
        P,
        "WLF shift of PDMS (-2.2 %/K at 293 K) times a loss exponent of 0-1",
    )
    gravity: float = quantity(9.80665, 9.78, 9.84, "m/s²", P, "equator to poles")
    # Tip contact (Dataset 3, recovery): a fixed object on the bending side, touched by
    # the soft silicone tip. Contact stiffness is the tip's local compliance (~1 mm per
    # 0.3 N, estimate); damping is the silicone's, about 0.3 of critical for the tip mass.
    contact_stiffness_n_per_m: float = quantity(
        300.0, 50.0, 3000.0, "N/m", E, "a soft silicone tip on a rigid to a padded object"
    )
    contact_damping_ns_per_m: float = quantity(
        1.0, 0.1, 10.0, "N s/m", E, "0.03-3 of critical damping for the tip mass"
    )
    contact_preload_mm: float = quantity(
        3.0, 0.5, 10.0, "mm", E, "the object placed inside the free tip position"
    )

    def __post_init__(self) -> None:
        # A count, not a quantity: 9.0 from a file is 9 chambers, 8.5 is refused.
        object.__setattr__(self, "chambers", check_int("chambers", self.chambers, 1, MAX_CHAMBERS))


@dataclass(frozen=True)
class ImuNoiseParams:
    # MPU-6050 datasheet (PS-MPU-6000A rev 3.4): accelerometer noise 400 ug/sqrt(Hz),
    # gyroscope rate noise 0.005 deg/s/sqrt(Hz), cross-axis sensitivity +-2 %,
    # initial sensitivity tolerance +-3 %, zero-g offset +-50/80 mg, ZRO +-20 deg/s.
    accel_noise_ug_per_rthz: float = quantity(
        400.0, 200.0, 1000.0, "ug/√Hz", D, "400 typical; board and supply noise add to it"
    )
    gyro_noise_dps_per_rthz: float = quantity(
        0.005, 0.003, 0.02, "deg/s/√Hz", D, "0.005 typical; board and supply noise add to it"
    )
    accel_bias_mg_std: float = quantity(
        30.0, 0.0, 80.0, "mg", D, "zero-g offset tolerance ±50 mg (x, y), ±80 mg (z)"
    )
    gyro_bias_dps_std: float = quantity(
        2.0, 0.0, 20.0, "deg/s", D, "zero-rate offset tolerance ±20 deg/s"
    )
    scale_error_std: float = quantity(0.01, 0.0, 0.03, "", D, "sensitivity tolerance ±3 %")
    cross_axis_std: float = quantity(0.007, 0.0, 0.02, "", D, "cross-axis sensitivity ±2 %")
    misalignment_deg_std: float = quantity(
        1.0, 0.0, 5.0, "deg", E, "a breakout board mounted by hand"
    )
    # Slow bias drift over a campaign (temperature): a sinusoid of the campaign clock.
    accel_drift_mg: float = quantity(
        3.0, 0.0, 35.0, "mg", D, "zero-g change over temperature ±35 mg (x, y)"
    )
    gyro_drift_dps: float = quantity(
        0.1, 0.0, 20.0, "deg/s", D, "zero-rate change over temperature ±20 deg/s"
    )
    drift_period_s: float = quantity(
        1800.0, 300.0, 14_400.0, "s", E, "lab temperature cycles: air conditioning to warm-up"
    )


@dataclass(frozen=True)
class PressureSensorParams:
    # NXP MPX5050GP (0-50 kPa gauge): Vout = Vs (0.018 P + 0.04), read by the Mega's
    # 10-bit ADC referenced to Vs, so counts = 1023 (0.018 P + 0.04).
    rate_hz: float = quantity(
        500.0, 50.0, 1000.0, "Hz", D, "the Mega samples seven ADC channels at up to 1 kHz"
    )
    counts_per_kpa: float = quantity(
        1023 * 0.018, 17.5, 19.3, "counts/kPa", D, "MPX5050GP sensitivity 90 mV/kPa ±5 %"
    )
    offset_counts: float = quantity(
        1023 * 0.04, 18.0, 64.0, "counts", D, "MPX5050GP offset 0.088-0.313 V at 5 V"
    )
    noise_kpa: float = quantity(
        0.08, 0.02, 0.5, "kPa", E, "output ripple and ADC noise, 0.4-9 counts"
    )


@dataclass(frozen=True)
class ForceSensorParams:
    # 1 kg bar load cell (1 mV/V at 5 V) into an HX711 at gain 128 and 80 samples/s:
    # 5 mV per 9.81 N over a 19.5 mV / 2^23 count gives ~2.2e5 counts per newton.
    rate_hz: float = quantity(80.0, 10.0, 80.0, "Hz", D, "HX711 output rates: 10 or 80 SPS")
    newton_per_count: float = quantity(
        4.56e-6, 2.0e-6, 6.0e-6, "N/count", D, "1 kg bar cells rated 0.8-2 mV/V"
    )
    offset_counts: float = quantity(
        8_000.0, -420_000.0, 420_000.0, "counts", D, "cell zero balance ±0.2 mV/V at gain 128"
    )
    noise_n: float = quantity(
        0.002, 0.0005, 0.02, "N", E, "HX711 (~90 nV rms at 80 SPS) and cell noise"
    )


@dataclass(frozen=True)
class VariationParams:
    """How a real rig varies: between chambers (fixed per rig) and between episodes."""

    chamber_volume_cv: float = quantity(
        0.08, 0.0, 0.25, "", E, "casting variation between hand-cast chambers"
    )
    compliance_cv: float = quantity(0.10, 0.0, 0.3, "", E, "wall thickness of cast chambers")
    moment_cv: float = quantity(0.08, 0.0, 0.25, "", E, "chamber section and lever arm")
    stiffness_cv: float = quantity(0.06, 0.0, 0.25, "", E, "silicone mixing and section")
    orifice_cv: float = quantity(0.05, 0.0, 0.15, "", E, "valve-to-valve spread")
    valve_delay_std_ms: float = quantity(
        0.8, 0.0, 3.0, "ms", E, "valve-to-valve spread of response delay"
    )
    # Episode-to-episode response jitter of one solenoid, separately for opening (the
    # pull-in time follows the coil current's rise, so the supply voltage's sag and the
    # plunger's friction) and closing (the spring return, after the flux decays through
    # the flyback diode). Estimates for small 4.5 V direct-acting valves.
    valve_open_jitter_ms: float = quantity(
        0.3, 0.0, 3.0, "ms", E, "coil pull-in with supply sag and plunger friction; a worn valve"
    )
    valve_close_jitter_ms: float = quantity(
        0.2, 0.0, 3.0, "ms", E, "drop-out through the flyback diode and the spring return"
    )
    pressure_episode_std_kpa: float = quantity(
        0.6, 0.0, 3.0, "kPa", E, "pre-inflation reached by timed filling"
    )
    pressure_chamber_std_kpa: float = quantity(
        0.3, 0.0, 2.0, "kPa", E, "chamber-to-chamber spread of that filling"
    )
    supply_std_kpa: float = quantity(2.0, 0.0, 8.0, "kPa", E, "pump state and battery")
    # The diaphragm pump delivers in strokes: its flow pulsates at the stroke frequency
    # (`pneumatics.pump_stroke_hz`; relative amplitude of the fundamental, 0 smooth, 1
    # delivery stopping once per stroke), with a random phase per episode (estimate).
    pump_pulsation: float = quantity(
        0.5, 0.0, 1.0, "", E, "a smooth delivery to one stopping once per stroke"
    )
    # The silicone's temperature: episode scatter around a slow campaign cycle of the
    # lab (HVAC), a sinusoid of the rig clock with a phase fixed per rig (estimates).
    temperature_episode_std_k: float = quantity(
        0.2, 0.0, 2.0, "K", E, "room air over minutes, up to a draught or the pump's warm air"
    )
    temperature_drift_k: float = quantity(
        1.0, 0.0, 5.0, "K", E, "a lab's HVAC cycle (0.5-2 K), up to a morning's warming"
    )
    temperature_period_s: float = quantity(
        1800.0, 600.0, 86_400.0, "s", E, "an HVAC cycle of 10-60 min, up to a day"
    )
    # Residual first-mode oscillation from the refill between episodes: standard
    # deviation of the tip's amplitude in each quadrature (random amplitude and phase).
    residual_tip_mm: float = quantity(
        0.01, 0.0, 0.2, "mm", E, "the refill's ringing decayed over the gap, up to a late refill"
    )
    # A needle hole's effective area differs between episodes as the silicone around it
    # relaxes and partly closes it (coefficient of variation of Cd A, estimate).
    puncture_area_cv: float = quantity(
        0.1, 0.0, 0.5, "", E, "a needle hole relaxing and partly closing between inflations"
    )
    contact_preload_std_mm: float = quantity(
        0.15, 0.0, 1.0, "mm", E, "object placement repeatability"
    )


@dataclass(frozen=True)
class SimParams:
    """The whole model; `dt_ms` is the integration step (the IMU runs at 1 kHz inside)."""

    gas: GasParams = field(default_factory=GasParams)
    pneumatics: PneumaticParams = field(default_factory=PneumaticParams)
    mechanics: MechanicalParams = field(default_factory=MechanicalParams)
    imu_noise: ImuNoiseParams = field(default_factory=ImuNoiseParams)
    pressure_sensor: PressureSensorParams = field(default_factory=PressureSensorParams)
    force_sensor: ForceSensorParams = field(default_factory=ForceSensorParams)
    variation: VariationParams = field(default_factory=VariationParams)
    dt_ms: float = quantity(1.0, 0.05, 1.0, "ms", P, "must divide 1 ms; converged against 0.25 ms")
    inter_episode_s: float = quantity(
        1.0, 0.0, 3600.0, "s", E, "pre-inflation and settling between episodes"
    )

    def __post_init__(self) -> None:
        check_range("dt_ms", self.dt_ms, 0.0, 1.0, low_inclusive=False, unit="ms")
        if abs(1.0 / self.dt_ms - round(1.0 / self.dt_ms)) > 1e-9:
            raise InvalidInput(
                "dt_ms", f"{self.dt_ms!r} must divide 1 ms (the IMU's internal period)"
            )
        check_range("inter_episode_s", self.inter_episode_s, 0.0, 3600.0, unit="s")

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any], where: str = "sim") -> SimParams:
        """Rebuild from `to_dict()` output (for example from a recording's metadata);
        every key may be left out (its default), an unknown one is refused."""
        if not isinstance(data, dict):
            raise InvalidInput(where, f"expected a mapping of fields, got {type(data).__name__}")
        kwargs: dict[str, Any] = {}
        for f in fields(cls):
            if f.name in data:
                value = data[f.name]
                default = f.default_factory() if callable(f.default_factory) else None
                if is_dataclass(default):
                    value = from_mapping(type(default), value, f"{where}.{f.name}")
                kwargs[f.name] = value
        return from_mapping(cls, {**data, **kwargs}, where)


def param_ranges() -> dict[str, PhysicalRange]:
    """Every `SimParams` parameter's physical range, by dotted key (`mechanics.damping_s`)."""
    out: dict[str, PhysicalRange] = {}
    for f in fields(SimParams):
        if f.default_factory is not dataclasses.MISSING:
            group = f.default_factory()
            for g in fields(group):
                out[f"{f.name}.{g.name}"] = physical_range(type(group), g.name)
        else:
            out[f.name] = physical_range(SimParams, f.name)
    return out


def check_physical(params: SimParams, where: str = "sim") -> SimParams:
    """`params` when every value lies in its physical range, else `InvalidInput` naming the
    key (`where.mechanics.damping_s`), the value, the range and its unit."""
    flat = _flatten(params.to_dict())
    for key, rng in param_ranges().items():
        rng.check(f"{where}.{key}", flat[key])
    params.pneumatics.check_line(f"{where}.pneumatics")
    return params


def _flatten(d: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out.update(_flatten(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out
