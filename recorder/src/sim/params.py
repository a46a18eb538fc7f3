"""Every parameter of the simulated rig, with its value and where the value comes from.

`docs/simulator.md` explains the equations these feed; the comment beside each field
says whether the value is from a datasheet, from physics, or an estimate for a cast
silicone actuator of the paper's size. All are plain frozen dataclasses, so a whole
`SimParams` is written into every recording's metadata and can be reloaded from it.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, fields, is_dataclass
from typing import Any

from punctures.validate import check_range, from_mapping


@dataclass(frozen=True)
class GasParams:
    p_atm: float = 101_325.0  # Pa, standard atmosphere
    temperature_k: float = 293.15  # K, lab air; the model is isothermal
    r_specific: float = 287.05  # J/(kg K), dry air
    gamma: float = 1.4  # ratio of specific heats, dry air
    # Pressure ratio above which orifice flow is taken as laminar (linear in dp). The
    # isentropic formula has an infinite slope at dp -> 0; Simscape and ISO 6358 use the
    # same regularisation, with ratios of 0.99-0.999.
    laminar_ratio: float = 0.995


@dataclass(frozen=True)
class PneumaticParams:
    # Chamber gas volume at 0 kPa gauge: ~3 mL cavity (estimate, a finger-sized cast
    # chamber) plus 0.25 m of 3 mm ID tubing (paper III-B: 1.8 mL).
    chamber_volume_ml: float = 5.0
    # Volume added per kPa: silicone chambers balloon; 0.15 mL/kPa grows the chamber by
    # 60 % at 20 kPa (estimate for a thin-walled elastomer chamber).
    chamber_compliance_ml_per_kpa: float = 0.15
    # Small 4.5 V 2-way NC solenoid valves (paper III-B) have 0.5-1.0 mm orifices
    # (vendor sheets of such valves); 0.8 mm with Cd 0.65 (sharp-edged orifice, 0.6-0.8).
    valve_orifice_mm: float = 0.8
    valve_cd: float = 0.65
    puncture_cd: float = 0.65  # a needle hole in silicone is a short sharp orifice
    valve_open_delay_ms: float = (
        6.0  # coil current rise and plunger travel (vendor sheets: 5-10 ms)
    )
    valve_close_delay_ms: float = 4.0  # spring return is faster than opening
    valve_time_constant_ms: float = 1.5  # plunger travel once it moves (estimate)
    # 370 diaphragm pump (paper III-B): 3 L/min free flow; stall pressure ~55 kPa
    # (vendor sheets quote >= 400 mmHg, 53 kPa). Linear pressure-flow curve between.
    pump_flow_lpm: float = 3.0
    pump_stall_kpa: float = 55.0
    manifold_volume_ml: float = 20.0  # pump outlet, connector block and supply tubing (estimate)
    nominal_pressure_kpa: float = 20.0  # pre-inflation pressure (estimate; the paper gives none)


@dataclass(frozen=True)
class MechanicalParams:
    # Seven segments, one per chamber (paper Fig. 2), each ~15 mm: a 105 mm actuator.
    segment_length_mm: float = 15.0
    segment_width_mm: float = 20.0
    segment_mass_g: float = 4.0  # ~4.5 mL of silicone (1.07 g/mL) less the cavity
    tip_mass_g: float = 3.0  # MPU-6050 breakout (~2 g) and its wires at the tip
    # Segment bending stiffness EI/L with E ~ 1 MPa (Smooth-Sil / Dragon Skin 30 class),
    # a 20 x 15 mm section: EI = E b h^3 / 12 = 5.6e-3 N m^2, over 15 mm: 0.375 N m/rad;
    # rounded down to 0.35 for the cavities, which take some of the section away.
    bending_stiffness_nm_per_rad: float = 0.35
    # Inflated elastomer stiffens: +1.5 % per kPa (+30 % at 20 kPa; estimate).
    pressure_stiffening_per_kpa: float = 0.015
    # Bending moment per kPa: chamber section ~1 cm^2 acting 5 mm off the neutral axis.
    moment_nm_per_kpa: float = 5.0e-4
    # Stiffness-proportional (Rayleigh) damping coefficient: gives the first bending mode
    # a damping ratio of about 10 %, the higher modes much more (silicone loss factor).
    damping_s: float = 0.0055
    gravity: float = 9.80665  # m/s^2
    # Tip contact (Dataset 3, recovery): a fixed object on the bending side, touched by
    # the soft silicone tip. Contact stiffness is the tip's local compliance (~1 mm per
    # 0.3 N, estimate); damping is the silicone's, about 0.3 of critical for the tip mass.
    contact_stiffness_n_per_m: float = 300.0
    contact_damping_ns_per_m: float = 1.0
    contact_preload_mm: float = 3.0  # the object is placed 3 mm inside the free tip position


@dataclass(frozen=True)
class ImuNoiseParams:
    # MPU-6050 datasheet (PS-MPU-6000A rev 3.4): accelerometer noise 400 ug/sqrt(Hz),
    # gyroscope rate noise 0.005 deg/s/sqrt(Hz), cross-axis sensitivity +-2 %,
    # initial sensitivity tolerance +-3 %, zero-g offset +-50/80 mg, ZRO +-20 deg/s.
    accel_noise_ug_per_rthz: float = 400.0
    gyro_noise_dps_per_rthz: float = 0.005
    accel_bias_mg_std: float = 30.0  # one-sigma part of the +-50 mg offset band
    gyro_bias_dps_std: float = 2.0  # typical parts sit well inside the +-20 deg/s limit
    scale_error_std: float = 0.01  # one-sigma of the +-3 % sensitivity tolerance
    cross_axis_std: float = 0.007  # one-sigma of the +-2 % cross-axis band
    misalignment_deg_std: float = 1.0  # hand-mounted breakout board (estimate)
    # Slow bias drift over a campaign (temperature): a sinusoid of the campaign clock.
    accel_drift_mg: float = 3.0
    gyro_drift_dps: float = 0.1
    drift_period_s: float = 1800.0


@dataclass(frozen=True)
class PressureSensorParams:
    # NXP MPX5050GP (0-50 kPa gauge): Vout = Vs (0.018 P + 0.04), read by the Mega's
    # 10-bit ADC referenced to Vs, so counts = 1023 (0.018 P + 0.04).
    rate_hz: float = 500.0
    counts_per_kpa: float = 1023 * 0.018
    offset_counts: float = 1023 * 0.04
    noise_kpa: float = 0.08  # output ripple and ADC noise (estimate, ~1.5 counts)


@dataclass(frozen=True)
class ForceSensorParams:
    # 1 kg bar load cell (1 mV/V at 5 V) into an HX711 at gain 128 and 80 samples/s:
    # 5 mV per 9.81 N over a 19.5 mV / 2^23 count gives ~2.2e5 counts per newton.
    rate_hz: float = 80.0
    newton_per_count: float = 4.56e-6
    offset_counts: float = 8_000.0  # tare offset of an unloaded cell (arbitrary, kept)
    noise_n: float = 0.002  # HX711 and cell noise at 80 SPS (datasheet ~90 nV rms)


@dataclass(frozen=True)
class VariationParams:
    """How a real rig varies: between chambers (fixed per rig) and between episodes."""

    chamber_volume_cv: float = 0.08  # casting variation between chambers
    compliance_cv: float = 0.10
    moment_cv: float = 0.08
    stiffness_cv: float = 0.06
    orifice_cv: float = 0.05  # valve-to-valve spread
    valve_delay_std_ms: float = 0.8  # valve-to-valve spread of response delay
    valve_jitter_ms: float = 0.3  # episode-to-episode response jitter
    pressure_episode_std_kpa: float = 0.6  # pre-inflation reached by timed filling
    pressure_chamber_std_kpa: float = 0.3
    supply_std_kpa: float = 2.0  # pump state and battery
    stiffness_episode_cv: float = 0.02  # temperature of the silicone
    damping_episode_cv: float = 0.05
    initial_velocity_std_rad_s: float = 0.002  # residual motion from the previous episode
    contact_preload_std_mm: float = 0.15  # object placement repeatability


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
    dt_ms: float = 1.0
    inter_episode_s: float = 1.0  # pre-inflation and settling between episodes

    def __post_init__(self) -> None:
        check_range("dt_ms", self.dt_ms, 0.0, 1.0, low_inclusive=False, unit="ms")
        if abs(1.0 / self.dt_ms - round(1.0 / self.dt_ms)) > 1e-9:
            from punctures.errors import InvalidInput

            raise InvalidInput(
                "dt_ms", f"{self.dt_ms!r} must divide 1 ms (the IMU's internal period)"
            )
        check_range("inter_episode_s", self.inter_episode_s, 0.0, 3600.0, unit="s")

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> SimParams:
        """Rebuild from `to_dict()` output (for example from a recording's metadata)."""
        kwargs: dict[str, Any] = {}
        for f in fields(cls):
            if f.name in data:
                value = data[f.name]
                default = f.default_factory() if callable(f.default_factory) else None
                if is_dataclass(default):
                    value = from_mapping(type(default), value, f"sim.{f.name}")
                kwargs[f.name] = value
        return from_mapping(cls, kwargs, "sim")
