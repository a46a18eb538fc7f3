"""The model a fit adjusts: a rig's fitted quantities as one vector, and the simulator
run on many candidate vectors in one batch.

What is fitted, and why only that (docs/simulator.md, section 10, has the table):

- per chamber: the bending moment per kPa (the step a kPa bends the chain by); the
  exhaust valve's effective area and both valves' opening delays (the size and timing of
  the responses);
- with pressure recorded, also per chamber: the inlet valve's effective area and both
  closing delays (the pressure step and its ramp are measured, so the moment and the
  opening delays no longer absorb them), and the compliance (the cavity fills through
  its internal channel, whose conductance does not scale with the chamber, so the
  pressure's shape sees the capacity apart from the areas; the compliance carries it,
  the line and its volume being the rig's tubing);
- for the chain: one bending stiffness for every segment (the bending mode's frequency,
  given the segment masses) and the Rayleigh damping coefficient (the mode's decay);
- the IMU part: the offsets of both sensors and how the bending signal leaks into the
  other axes (mounting misalignment and cross-axis coupling, as the plane of bending
  sees them).

Left at their defaults, with the reason: segment and tip masses (scaling masses,
stiffnesses and moments together leaves every trace unchanged); how the stiffness is
shared between segments (the tip's motion hardly changes with it); the chamber's
volume (the fitted compliance carries the capacity) and, without pressure, its
compliance too (the IMU sees only area over capacity: the areas absorb it); the internal
channels and lines (the rig's build); pump, manifold and valve plunger lag (seen only
through the same flows);
sensitivity errors (they scale a trace like the moment does); without pressure, the
inlet area and the closing delays (they set the air mass of a pulse, which only the
moment's product with it shows, and the IMU sees a short pulse's middle, not its edges).

The simulator is run on a batch of candidates at once: each candidate is one episode per
recorded chamber, with no episode-to-episode variation and no sensor noise, the
deterministic response the mean over repetitions estimates. A finite-difference
Jacobian is one batch: the quantities that act only on their own chamber's episode
(valves) are moved in every chamber at once, the others (moment, stiffness, damping) one
at a time, and the IMU part's are applied to the simulated output without a run.
"""

from __future__ import annotations

import dataclasses
import enum
import math
from dataclasses import dataclass, fields
from typing import Any

import numpy as np

from punctures.recorder.conditions import Condition
from punctures.recorder.protocols import Protocol
from punctures.recorder.rig import IMU_INTERNAL_RATE_HZ, ImuConfig
from punctures.recorder.sim.engine import Integrator
from punctures.recorder.sim.params import (
    ImuNoiseParams,
    PhysicalRange,
    SimParams,
    VariationParams,
    param_ranges,
    physical_range,
)
from punctures.recorder.sim.physics import BatchPhysics, RigUnit, sample_batch
from punctures.recorder.sim.pneumatics import circle_area_m2
from punctures.recorder.sim.unit_spec import (
    IMU_RANGES,
    ChamberSpec,
    ImuPartSpec,
    RigUnitSpec,
    chamber_range,
)
from punctures.recorder.units import G0


class Reach(enum.Enum):
    """Which episodes a fitted quantity acts on (how its Jacobian column is simulated)."""

    OWN = "own chamber"  # only the episodes testing its chamber: moved in every chamber at once
    ALL = "all episodes"  # every episode (the chain's elasticity): moved one at a time
    SENSOR = "sensor"  # applied to the simulated output: no simulator run


class Part(enum.Enum):
    """Where a fitted quantity lives: a chamber of the unit, its IMU part, the parameters."""

    CHAMBER = "chamber"
    IMU = "imu"
    PARAMS = "params"


@dataclass(frozen=True)
class Quantity:
    """One kind of fitted quantity: where it lives, its range, its place in the vector."""

    name: str  # a `ChamberSpec` or `ImuPartSpec` field, or `mechanics.damping_s`
    part: Part
    reach: Reach
    index: tuple[int, ...] = ()  # the entry of an IMU vector or matrix
    log: bool = False  # fitted as ln(value / start), else as (value - start) / typical
    typical: float = 1.0  # how far it may plausibly move, in its unit (linear quantities)
    needs_pressure: bool = False
    shared: bool = False  # a chamber quantity fitted as one value for every chamber

    @property
    def label(self) -> str:
        return self.name + "".join(f"[{i}]" for i in self.index)

    @property
    def per_chamber(self) -> bool:
        return self.part is Part.CHAMBER

    @property
    def range(self) -> PhysicalRange:
        if self.part is Part.CHAMBER:
            return chamber_range(self.name)
        if self.part is Part.IMU:
            return IMU_RANGES[self.name]
        return param_ranges()[self.name]

    @property
    def step(self) -> float:
        """Finite-difference step in vector units."""
        return 1e-3 if self.log else 1e-2


_C, _I, _P = Part.CHAMBER, Part.IMU, Part.PARAMS
QUANTITIES: tuple[Quantity, ...] = (
    Quantity("moment_nm_per_kpa", _C, Reach.ALL, log=True),
    Quantity("inlet_cda_mm2", _C, Reach.OWN, log=True, needs_pressure=True),
    # The chamber's internal channel, whose conductance does not scale with it, tells
    # its capacity from its valves' areas once the pressure is recorded (docstring).
    Quantity("compliance_ml_per_kpa", _C, Reach.OWN, log=True, needs_pressure=True),
    Quantity("exhaust_cda_mm2", _C, Reach.OWN, log=True),
    Quantity("inlet_open_delay_ms", _C, Reach.OWN),
    Quantity("inlet_close_delay_ms", _C, Reach.OWN, needs_pressure=True),
    Quantity("exhaust_open_delay_ms", _C, Reach.OWN),
    Quantity("exhaust_close_delay_ms", _C, Reach.OWN, needs_pressure=True),
    # One stiffness for every segment (see the module docstring).
    Quantity("stiffness_nm_per_rad", _C, Reach.ALL, log=True, shared=True),
    Quantity("mechanics.damping_s", _P, Reach.ALL, log=True),
    # The board's mounting as the plane of bending sees it: about z it turns the bending
    # rate (y) into the gyro's x and the bending specific force (x) into the
    # accelerometer's y, about x the rate into z, about y the specific force into z; one
    # cross-axis coupling (the accelerometer's x into y and the gyro's y into x alike)
    # takes what the one rotation about z cannot explain of both.
    Quantity("mounting_deg", _I, Reach.SENSOR, (0,)),
    Quantity("mounting_deg", _I, Reach.SENSOR, (1,)),
    Quantity("mounting_deg", _I, Reach.SENSOR, (2,)),
    Quantity("accel_cross_axis", _I, Reach.SENSOR, (1, 0), typical=0.01),
    *(Quantity("accel_offset_mg", _I, Reach.SENSOR, (i,), typical=10.0) for i in range(3)),
    *(Quantity("gyro_offset_dps", _I, Reach.SENSOR, (i,)) for i in range(3)),
)


def fitted_quantities(has_pressure: bool) -> tuple[Quantity, ...]:
    """The quantities the recordings identify (module docstring)."""
    return tuple(q for q in QUANTITIES if has_pressure or not q.needs_pressure)


@dataclass(frozen=True)
class Rig:
    """What a fit adjusts: a rig unit as a profile states it, and the damping coefficient."""

    spec: RigUnitSpec
    damping_s: float

    @property
    def unit(self) -> RigUnit:
        return self.spec.rig_unit()


def nominal_spec(params: SimParams, n_chambers: int) -> RigUnitSpec:
    """The design values in every chamber and an ideal IMU part: where a fit starts."""
    pn, me = params.pneumatics, params.mechanics
    cda = pn.valve_cd * float(circle_area_m2(pn.valve_orifice_mm)) * 1e6
    chamber = ChamberSpec(
        volume_ml=pn.chamber_volume_ml,
        compliance_ml_per_kpa=pn.chamber_compliance_ml_per_kpa,
        moment_nm_per_kpa=me.moment_nm_per_kpa,
        stiffness_nm_per_rad=me.bending_stiffness_nm_per_rad,
        inlet_cda_mm2=cda,
        exhaust_cda_mm2=cda,
        inlet_open_delay_ms=pn.valve_open_delay_ms,
        inlet_close_delay_ms=pn.valve_close_delay_ms,
        exhaust_open_delay_ms=pn.valve_open_delay_ms,
        exhaust_close_delay_ms=pn.valve_close_delay_ms,
    )
    identity = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))
    imu = ImuPartSpec((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), identity, identity)
    return RigUnitSpec((chamber,) * n_chambers, imu)


def _no_variation() -> VariationParams:
    """Every episode-to-episode variation off: each magnitude at zero (a period or other
    setting that cannot be zero keeps its default)."""
    return VariationParams(
        **{
            f.name: 0.0
            for f in fields(VariationParams)
            if physical_range(VariationParams, f.name).low <= 0.0
        }
    )


def read_quantity(rig: Rig, q: Quantity) -> np.ndarray:
    """The values of `q` in `rig`: (K,) for a chamber quantity, else (1,)."""
    if q.part is Part.CHAMBER:
        return np.array([getattr(c, q.name) for c in rig.spec.chambers], dtype=float)
    if q.part is Part.PARAMS:
        return np.array([rig.damping_s])
    name = "accel_sensitivity" if q.name == "accel_cross_axis" else q.name
    value: Any = getattr(rig.spec.imu, name)
    for i in q.index:
        value = value[i]
    return np.array([float(value)])


def write_quantity(rig: Rig, q: Quantity, values: np.ndarray) -> Rig:
    """`rig` with `q` set to `values` (as `read_quantity` returns them)."""
    v = [float(x) for x in np.atleast_1d(values)]
    if q.part is Part.CHAMBER:
        if len(v) == 1:  # a shared quantity
            v = v * len(rig.spec.chambers)
        chambers = tuple(
            dataclasses.replace(c, **{q.name: x}) for c, x in zip(rig.spec.chambers, v, strict=True)
        )
        return Rig(dataclasses.replace(rig.spec, chambers=chambers), rig.damping_s)
    if q.part is Part.PARAMS:
        return Rig(rig.spec, v[0])
    imu = rig.spec.imu
    if q.name == "accel_cross_axis":
        # the one coupling of the accelerometer's x into y and the gyro's y into x
        accel = _set(imu.accel_sensitivity, (1, 0), v[0])
        gyro = _set(imu.gyro_sensitivity, (0, 1), v[0])
        imu = dataclasses.replace(imu, accel_sensitivity=accel, gyro_sensitivity=gyro)
    else:
        imu = dataclasses.replace(imu, **{q.name: _set(getattr(imu, q.name), q.index, v[0])})
    return Rig(dataclasses.replace(rig.spec, imu=imu), rig.damping_s)


def _set(nested: Any, index: tuple[int, ...], value: float) -> Any:
    """A copy of nested tuples with one entry replaced."""
    if not index:
        return value
    out = list(nested)
    out[index[0]] = _set(out[index[0]], index[1:], value)
    return tuple(out)


@dataclass(frozen=True)
class Layout:
    """Where each quantity sits in the fit's vector, around the start `start`."""

    quantities: tuple[Quantity, ...]
    chambers: tuple[int, ...]  # the recorded chambers (1-based): only theirs are fitted
    start: Rig

    def slices(self) -> list[tuple[Quantity, slice]]:
        out, i = [], 0
        for q in self.quantities:
            n = len(self.chambers) if q.per_chamber and not q.shared else 1
            out.append((q, slice(i, i + n)))
            i += n
        return out

    @property
    def size(self) -> int:
        return self.slices()[-1][1].stop

    def start_values(self, q: Quantity) -> np.ndarray:
        values = read_quantity(self.start, q)
        if q.shared:
            return np.array([float(np.mean(values))])
        return values[np.array(self.chambers) - 1] if q.per_chamber else values

    def typical(self) -> np.ndarray:
        """How far each entry of the vector may plausibly move (least squares' x_scale)."""
        out = np.empty(self.size)
        for q, s in self.slices():
            out[s] = 0.2 if q.log else 1.0
        return out

    def values(self, x: np.ndarray, q: Quantity, s: slice) -> np.ndarray:
        base = self.start_values(q)
        return base * np.exp(x[s]) if q.log else base + x[s] * q.typical

    def to_rig(self, x: np.ndarray) -> Rig:
        rig = self.start
        for q, s in self.slices():
            value = self.values(x, q, s)
            if q.per_chamber and not q.shared:
                full = read_quantity(self.start, q)
                full[np.array(self.chambers) - 1] = value
                value = full
            rig = write_quantity(rig, q, value)
        return rig

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        lo, hi = np.empty(self.size), np.empty(self.size)
        for q, s in self.slices():
            base, rng = self.start_values(q), q.range
            if q.log:
                lo[s], hi[s] = np.log(rng.low / base), np.log(rng.high / base)
            else:
                lo[s], hi[s] = (rng.low - base) / q.typical, (rng.high - base) / q.typical
        return lo, hi


@dataclass(frozen=True)
class Traces:
    """The model's traces of a batch of candidates, one episode per chamber each."""

    imu: np.ndarray  # (N, K, T, 6) sensor output in SI, ideal part (identity, no offset)
    pressure_kpa: np.ndarray | None  # (N, K, P) the tested chamber's gauge pressure


class Simulator:
    """Runs candidate rigs on the recorded protocol: one batch, no variation, no noise."""

    def __init__(
        self,
        params: SimParams,
        protocol: Protocol,
        imu: ImuConfig,
        nominal_pressure_kpa: float,
        n_chambers: int,
        chambers: tuple[int, ...],
        pressure_rate_hz: float | None,
    ) -> None:
        self.params = dataclasses.replace(params, variation=_no_variation())
        self.protocol = protocol
        self.imu = imu
        self.nominal = nominal_pressure_kpa
        self.k = n_chambers
        self.chambers = list(chambers)
        self.pressure_rate_hz = pressure_rate_hz
        self.integrator = Integrator(self.params, n_chambers)
        self.episodes_simulated = 0

    def physics(self, rigs: list[Rig], chambers: list[int] | None = None) -> BatchPhysics:
        """The batch: for each rig, one episode per chamber in `chambers` (default: the
        recorded ones)."""
        chambers = chambers or self.chambers
        parts = []
        for rig in rigs:
            phys = sample_batch(
                self.params,
                rig.unit,
                chambers,
                [Condition()] * len(chambers),
                self.nominal,
                [np.random.default_rng(0) for _ in chambers],
                [0.0] * len(chambers),
            )
            parts.append(dataclasses.replace(phys, damping_s=np.full(len(chambers), rig.damping_s)))
        return concat_physics(parts)

    def run(self, phys: BatchPhysics) -> tuple[np.ndarray, np.ndarray | None]:
        """(B, T, 6) ideal IMU output in SI and (B, P, K) gauge pressures in kPa."""
        raw = self.integrator.run(phys, self.protocol, self.nominal)
        self.episodes_simulated += phys.size
        imu = self.sensor_output(raw.imu_force, raw.imu_rate)
        pressure = None
        if self.pressure_rate_hz is not None:
            steps = pressure_steps(self.protocol, self.pressure_rate_hz, self.params.dt_ms)
            pressure = raw.pressure_pa[:, steps] * 1e-3
        return imu, pressure

    def varied(
        self, rig: Rig, variation: VariationParams, chambers: list[int], seeds: list[list[int]]
    ) -> BatchPhysics:
        """Episodes of `rig` with the episode-to-episode variation `variation`, episode i
        testing `chambers[i]` and drawing from the generator seeded `seeds[i]`."""
        params = dataclasses.replace(self.params, variation=variation)
        phys = sample_batch(
            params,
            rig.unit,
            chambers,
            [Condition()] * len(chambers),
            self.nominal,
            [np.random.default_rng(s) for s in seeds],
            [0.0] * len(chambers),
        )
        damping = phys.damping_s * rig.damping_s / self.params.mechanics.damping_s
        return dataclasses.replace(phys, damping_s=damping)

    def sensor_output(self, force: np.ndarray, rate: np.ndarray) -> np.ndarray:
        """The ideal part's output (low-pass, decimation): the fit applies offsets and
        leakage itself (`apply_sensor`)."""
        return part_output(np.concatenate([force, rate], axis=-1), self.imu)

    def traces(self, rigs: list[Rig]) -> Traces:
        imu, pressure = self.run(self.physics(rigs))
        n, k = len(rigs), len(self.chambers)
        tested = None
        if pressure is not None:
            tested = pressure[np.arange(len(pressure)), :, np.tile(np.array(self.chambers) - 1, n)]
            tested = tested.reshape(n, k, -1)
        return Traces(imu.reshape(n, k, *imu.shape[1:]), tested)


def part_output(signal: np.ndarray, config: ImuConfig) -> np.ndarray:
    """(B, T, C) at the part's 1 kHz internal rate through its low-pass (the 2nd-order
    Butterworth at the DLPF bandwidth, started at rest on the first sample, as
    `sim.imu`) and decimation, in floating point: the part's counts are rounded, and a
    model that rounds has no derivative."""
    from scipy import signal as sp

    b, a = sp.butter(2, config.dlpf_hz, fs=IMU_INTERNAL_RATE_HZ)
    zi = sp.lfilter_zi(b, a)[None, :, None] * signal[:, :1, :]
    filtered, _ = sp.lfilter(b, a, signal, axis=1, zi=zi)
    return np.asarray(filtered[:, :: config.decimation])


def white_noise_sigma(noise: ImuNoiseParams) -> np.ndarray:
    """(6,) standard deviation per 1 kHz sample of the part's white noise (accelerometer
    m/s^2, gyro rad/s): one-sided density n has variance n^2 fs / 2 per sample."""
    root = math.sqrt(IMU_INTERNAL_RATE_HZ / 2)
    accel = noise.accel_noise_ug_per_rthz * 1e-6 * G0 * root
    gyro = math.radians(noise.gyro_noise_dps_per_rthz) * root
    return np.array([accel] * 3 + [gyro] * 3)


def output_noise_sigma(noise: ImuNoiseParams, config: ImuConfig) -> np.ndarray:
    """(6,) standard deviation of the part's white noise in its output samples (after
    the low-pass, whose noise gain is the sum of its squared impulse response)."""
    impulse = np.zeros((1, 2000, 1))
    impulse[0, 1000, 0] = 1.0  # away from the start, where the filter is started at rest
    response = part_output(impulse, ImuConfig(dlpf_hz=config.dlpf_hz))[0, :, 0]
    return white_noise_sigma(noise) * math.sqrt(float(np.sum(response**2)))


def apply_sensor(imu: np.ndarray, unit: RigUnit) -> np.ndarray:
    """Offsets and axis leakage of the fitted part on ideal output (..., T, 6)."""
    parts = unit.imu
    accel = imu[..., :3] @ parts.accel_matrix.T + parts.accel_bias
    gyro = imu[..., 3:] @ parts.gyro_matrix.T + parts.gyro_bias
    return np.concatenate([accel, gyro], axis=-1)


def pressure_steps(protocol: Protocol, rate_hz: float, dt_ms: float) -> np.ndarray:
    """The integration step of each pressure sample (the simulated rig's own sampling:
    a sensor at `rate_hz` from the episode's start)."""
    n = int(protocol.duration_ms * 1e-3 * rate_hz)
    t_ns = np.rint(np.arange(n) * (1e9 / rate_hz))
    return np.floor(t_ns * 1e-6 / dt_ms + 1e-9).astype(np.int64)


def concat_physics(parts: list[BatchPhysics]) -> BatchPhysics:
    """Stack the episodes of several batches into one."""
    return BatchPhysics(
        **{
            f.name: np.concatenate([getattr(p, f.name) for p in parts])
            for f in fields(BatchPhysics)
        }
    )
