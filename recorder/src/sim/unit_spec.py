"""One built actuator stated explicitly: a rig profile's `unit` section.

`RigUnit` (physics.py) is what the integrator works with, in SI units and arrays, drawn
from the rig's seed. `RigUnitSpec` is the same actuator as a person or a fit writes it:
per chamber its volume, compliance, bending moment, stiffness, the effective areas of its
two valves and their opening and closing delays; and the IMU part's offsets,
sensitivities (scale error on the diagonal, cross-axis coupling off it), mounting and
drift, in the datasheets' units. Each value is checked against its physical range: the
chamber values against the ranges of the `SimParams` fields they vary around, the IMU's
against the MPU-6050's tolerance bands.
"""

from __future__ import annotations

import math
from dataclasses import MISSING, asdict, dataclass, fields
from typing import Any

import numpy as np

from punctures.errors import InvalidInput
from punctures.recorder.kinds import MAX_CHAMBERS, N_CHAMBERS
from punctures.recorder.sim.imu import MpuImperfections
from punctures.recorder.sim.params import (
    MechanicalParams,
    PhysicalRange,
    PneumaticParams,
    Source,
    physical_range,
)
from punctures.recorder.sim.physics import RigUnit
from punctures.recorder.sim.pneumatics import circle_area_m2
from punctures.recorder.units import G0
from punctures.validate import from_mapping


def _effective_area_range() -> PhysicalRange:
    """Cd times the orifice area, over the physical ranges of both."""
    d, cd = (
        physical_range(PneumaticParams, "valve_orifice_mm"),
        physical_range(PneumaticParams, "valve_cd"),
    )
    return PhysicalRange(
        float(cd.low * circle_area_m2(d.low) * 1e6),
        float(cd.high * circle_area_m2(d.high) * 1e6),
        "mm²",
        Source.DATASHEET,
        "valve_cd times the area of valve_orifice_mm, over both ranges",
    )


def _chamber_ranges() -> dict[str, PhysicalRange]:
    pn, me = PneumaticParams, MechanicalParams
    area = _effective_area_range()
    return {
        "volume_ml": physical_range(pn, "chamber_volume_ml"),
        "compliance_ml_per_kpa": physical_range(pn, "chamber_compliance_ml_per_kpa"),
        "moment_nm_per_kpa": physical_range(me, "moment_nm_per_kpa"),
        "stiffness_nm_per_rad": physical_range(me, "bending_stiffness_nm_per_rad"),
        "inlet_cda_mm2": area,
        "exhaust_cda_mm2": area,
        "inlet_open_delay_ms": physical_range(pn, "valve_open_delay_ms"),
        "inlet_close_delay_ms": physical_range(pn, "valve_close_delay_ms"),
        "exhaust_open_delay_ms": physical_range(pn, "valve_open_delay_ms"),
        "exhaust_close_delay_ms": physical_range(pn, "valve_close_delay_ms"),
    }


def chamber_range(name: str) -> PhysicalRange:
    """The physical range of the `ChamberSpec` field `name` (what a fit may explore)."""
    return _chamber_ranges()[name]


D = Source.DATASHEET
IMU_RANGES: dict[str, PhysicalRange] = {
    "mounting_deg": PhysicalRange(-10.0, 10.0, "deg", Source.ESTIMATE, "a board mounted by hand"),
    "accel_sensitivity": PhysicalRange(0.97, 1.03, "", D, "sensitivity tolerance ±3 %"),
    "gyro_sensitivity": PhysicalRange(0.97, 1.03, "", D, "sensitivity tolerance ±3 %"),
    "accel_cross_axis": PhysicalRange(-0.02, 0.02, "", D, "cross-axis sensitivity ±2 %"),
    "gyro_cross_axis": PhysicalRange(-0.02, 0.02, "", D, "cross-axis sensitivity ±2 %"),
    "accel_offset_mg": PhysicalRange(-80.0, 80.0, "mg", D, "zero-g offset ±50 (x, y), ±80 (z)"),
    "gyro_offset_dps": PhysicalRange(-20.0, 20.0, "deg/s", D, "zero-rate offset ±20 deg/s"),
    "accel_drift_mg": PhysicalRange(-35.0, 35.0, "mg", D, "zero-g change over temperature"),
    "gyro_drift_dps": PhysicalRange(-20.0, 20.0, "deg/s", D, "zero-rate change over temperature"),
    "drift_phase_rad": PhysicalRange(0.0, 2 * math.pi, "rad", Source.PHYSICS, "a phase"),
}


@dataclass(frozen=True)
class ChamberSpec:
    """One chamber and its two valves, as built."""

    volume_ml: float
    compliance_ml_per_kpa: float
    moment_nm_per_kpa: float
    stiffness_nm_per_rad: float
    inlet_cda_mm2: float  # discharge coefficient times orifice area
    exhaust_cda_mm2: float
    inlet_open_delay_ms: float
    inlet_close_delay_ms: float
    exhaust_open_delay_ms: float
    exhaust_close_delay_ms: float

    def __post_init__(self) -> None:
        for name, rng in _chamber_ranges().items():
            object.__setattr__(self, name, rng.check(name, getattr(self, name)))


Vector = tuple[float, float, float]
Matrix = tuple[Vector, Vector, Vector]


@dataclass(frozen=True)
class ImuPartSpec:
    """The MPU-6050 part as built and mounted: the datasheet's quantities, per axis x, y, z.

    `*_sensitivity` are the full 3x3 true -> measured matrices before mounting: the
    diagonal is 1 + the scale error, the rest cross-axis coupling. Mounting is a small
    rotation shared by both sensors; only the product of mounting and sensitivity is
    observable from the IMU, so a fit may leave `mounting_deg` at zero.
    """

    accel_offset_mg: Vector
    gyro_offset_dps: Vector
    accel_sensitivity: Matrix
    gyro_sensitivity: Matrix
    mounting_deg: Vector = (0.0, 0.0, 0.0)
    accel_drift_mg: Vector = (0.0, 0.0, 0.0)
    gyro_drift_dps: Vector = (0.0, 0.0, 0.0)
    drift_phase_rad: float = 0.0

    def __post_init__(self) -> None:
        for name in ("accel_offset_mg", "gyro_offset_dps", "mounting_deg"):
            object.__setattr__(self, name, _vector(name, getattr(self, name)))
        for name in ("accel_drift_mg", "gyro_drift_dps"):
            object.__setattr__(self, name, _vector(name, getattr(self, name)))
        for sensor in ("accel", "gyro"):
            object.__setattr__(
                self,
                f"{sensor}_sensitivity",
                _matrix(sensor, getattr(self, f"{sensor}_sensitivity")),
            )
        object.__setattr__(
            self,
            "drift_phase_rad",
            IMU_RANGES["drift_phase_rad"].check("drift_phase_rad", self.drift_phase_rad),
        )


def _vector(name: str, value: Any) -> Vector:
    if not isinstance(value, (list, tuple)) or len(value) != 3:
        raise InvalidInput(name, f"expected three values (x, y, z), got {value!r}")
    rng = IMU_RANGES[name]
    x, y, z = (rng.check(f"{name}[{i}]", v) for i, v in enumerate(value))
    return (x, y, z)


def _matrix(sensor: str, value: Any) -> Matrix:
    name = f"{sensor}_sensitivity"
    if not isinstance(value, (list, tuple)) or len(value) != 3:
        raise InvalidInput(name, f"expected three rows of three values, got {value!r}")
    rows = []
    for i, row in enumerate(value):
        if not isinstance(row, (list, tuple)) or len(row) != 3:
            raise InvalidInput(f"{name}[{i}]", f"expected three values, got {row!r}")
        rows.append(
            tuple(
                IMU_RANGES[name if i == j else f"{sensor}_cross_axis"].check(f"{name}[{i}][{j}]", v)
                for j, v in enumerate(row)
            )
        )
    return (rows[0], rows[1], rows[2])  # type: ignore[return-value]


@dataclass(frozen=True)
class RigUnitSpec:
    """Every chamber (base to tip, as many as the actuator has: the profile's
    `mechanics.chambers`) and the IMU part of one actuator."""

    chambers: tuple[ChamberSpec, ...]
    imu: ImuPartSpec

    def __post_init__(self) -> None:
        if not 1 <= len(self.chambers) <= MAX_CHAMBERS:
            raise InvalidInput(
                "chambers",
                f"expected 1 to {MAX_CHAMBERS} chambers (base to tip), got {len(self.chambers)}",
            )

    # -- the YAML form ----------------------------------------------------------------

    def to_dict(self) -> dict[str, Any]:
        imu = asdict(self.imu)
        return {
            "chambers": [asdict(c) for c in self.chambers],
            "imu": {k: _plain(v) for k, v in imu.items()},
        }

    @classmethod
    def from_dict(cls, data: Any, where: str = "unit", n_chambers: int = N_CHAMBERS) -> RigUnitSpec:
        """The unit of an `n_chambers` actuator (the profile's `mechanics.chambers`)."""
        if not isinstance(data, dict):
            raise InvalidInput(where, f"expected a mapping with chambers and imu, got {data!r}")
        for key in data:
            if key not in ("chambers", "imu"):
                raise InvalidInput(f"{where}.{key}", "unknown field; known fields: chambers, imu")
        for key in ("chambers", "imu"):
            if key not in data:
                raise InvalidInput(
                    f"{where}.{key}", "missing; a unit states every chamber and the IMU"
                )
        chambers = data["chambers"]
        if not isinstance(chambers, list) or len(chambers) != n_chambers:
            raise InvalidInput(
                f"{where}.chambers",
                f"expected a list of {n_chambers} chambers (1 to {n_chambers}, base to tip; "
                "params.mechanics.chambers)",
            )
        specs = tuple(
            _required(ChamberSpec, c, f"{where}.chambers[{i + 1}]") for i, c in enumerate(chambers)
        )
        return cls(specs, _required(ImuPartSpec, data["imu"], f"{where}.imu"))

    # -- the simulator's form -----------------------------------------------------------

    def rig_unit(self) -> RigUnit:
        """The `RigUnit` the integrator uses (SI units, arrays)."""

        def col(name: str, scale: float) -> np.ndarray:
            return scale * np.array([getattr(c, name) for c in self.chambers], dtype=float)

        def delays(kind: str) -> np.ndarray:
            return np.stack(
                [col(f"inlet_{kind}_delay_ms", 1e-3), col(f"exhaust_{kind}_delay_ms", 1e-3)], axis=1
            )

        m = self.imu
        return RigUnit(
            volume_m3=col("volume_ml", 1e-6),
            compliance_m3_per_pa=col("compliance_ml_per_kpa", 1e-9),
            moment_nm_per_pa=col("moment_nm_per_kpa", 1e-3),
            stiffness_nm_per_rad=col("stiffness_nm_per_rad", 1.0),
            inlet_cda_m2=col("inlet_cda_mm2", 1e-6),
            exhaust_cda_m2=col("exhaust_cda_mm2", 1e-6),
            open_delay_s=delays("open"),
            close_delay_s=delays("close"),
            imu=MpuImperfections(
                mounting_rad=np.deg2rad(np.array(m.mounting_deg)),
                accel_sensitivity=np.array(m.accel_sensitivity, dtype=float),
                gyro_sensitivity=np.array(m.gyro_sensitivity, dtype=float),
                accel_bias=np.array(m.accel_offset_mg) * 1e-3 * G0,
                gyro_bias=np.deg2rad(np.array(m.gyro_offset_dps)),
                accel_drift=np.array(m.accel_drift_mg) * 1e-3 * G0,
                gyro_drift=np.deg2rad(np.array(m.gyro_drift_dps)),
                drift_phase=float(m.drift_phase_rad),
            ),
        )

    @classmethod
    def of(cls, unit: RigUnit) -> RigUnitSpec:
        """The spec of a `RigUnit` (for example one drawn from a seed), in the YAML's units.
        Refused (`InvalidInput`) when a drawn value lies outside its physical range."""
        chambers = tuple(
            ChamberSpec(
                volume_ml=float(unit.volume_m3[i] * 1e6),
                compliance_ml_per_kpa=float(unit.compliance_m3_per_pa[i] * 1e9),
                moment_nm_per_kpa=float(unit.moment_nm_per_pa[i] * 1e3),
                stiffness_nm_per_rad=float(unit.stiffness_nm_per_rad[i]),
                inlet_cda_mm2=float(unit.inlet_cda_m2[i] * 1e6),
                exhaust_cda_mm2=float(unit.exhaust_cda_m2[i] * 1e6),
                inlet_open_delay_ms=float(unit.open_delay_s[i, 0] * 1e3),
                inlet_close_delay_ms=float(unit.close_delay_s[i, 0] * 1e3),
                exhaust_open_delay_ms=float(unit.open_delay_s[i, 1] * 1e3),
                exhaust_close_delay_ms=float(unit.close_delay_s[i, 1] * 1e3),
            )
            for i in range(len(unit.volume_m3))
        )
        p = unit.imu
        imu = ImuPartSpec(
            accel_offset_mg=_tuple(p.accel_bias / (1e-3 * G0)),
            gyro_offset_dps=_tuple(np.rad2deg(p.gyro_bias)),
            accel_sensitivity=_plain(p.accel_sensitivity),
            gyro_sensitivity=_plain(p.gyro_sensitivity),
            mounting_deg=_tuple(np.rad2deg(p.mounting_rad)),
            accel_drift_mg=_tuple(p.accel_drift / (1e-3 * G0)),
            gyro_drift_dps=_tuple(np.rad2deg(p.gyro_drift)),
            drift_phase_rad=float(p.drift_phase),
        )
        return cls(chambers, imu)


def _required(cls: type, data: Any, where: str) -> Any:
    """`from_mapping`, with every field of `cls` without a default required."""
    if isinstance(data, dict):
        for f in fields(cls):
            if f.name not in data and f.default is MISSING and f.default_factory is MISSING:
                raise InvalidInput(f"{where}.{f.name}", "missing")
    return from_mapping(cls, data, where)


def _tuple(a: np.ndarray) -> Vector:
    x, y, z = (float(v) for v in a)
    return (x, y, z)


def _plain(value: Any) -> Any:
    """Tuples and numpy arrays as nested lists of floats (YAML writes them plainly)."""
    if isinstance(value, (list, tuple, np.ndarray)):
        return [_plain(v) for v in value]
    return float(value)
