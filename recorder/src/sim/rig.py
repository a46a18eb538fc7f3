"""`SimulatedRig`: the rig interface on top of the physics model.

Randomness has two levels, both from the one seed: the rig unit (chamber and valve
spread, the IMU part) is drawn once from `[seed, 0]`, unless the rig profile states the
unit explicitly (`RigProfile.unit`); episode n draws its own variation
and sensor noise from `[seed, 1, n]`. An episode therefore does not depend on how many
others are simulated with it, and a campaign resumed at episode n (with the rig clock
where episode n started: `first_episode=n, clock_ns=...`) continues bit for bit.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence
from itertools import groupby
from typing import TYPE_CHECKING

import numpy as np

from punctures.errors import InvalidInput
from punctures.recorder.conditions import Condition
from punctures.recorder.hold import HoldStream
from punctures.recorder.kinds import Valve
from punctures.recorder.protocols import Protocol
from punctures.recorder.rig import EpisodeRequest, ImuConfig, Rig, RigDescription
from punctures.recorder.sim import imu as mpu
from punctures.recorder.sim.closed_loop import ClosedLoopActuator, HoldTraces, RegulatorParams
from punctures.recorder.sim.engine import Integrator, RawTraces
from punctures.recorder.sim.params import SimParams
from punctures.recorder.sim.physics import BatchPhysics, RigUnit, sample_batch
from punctures.recorder.streams import (
    EpisodeStream,
    ForceSamples,
    ImuSamples,
    PressureSamples,
    ValveEvents,
)
from punctures.validate import check_int, check_range

if TYPE_CHECKING:
    from punctures.recorder.sim.profiles import RigProfile

SIMULATOR_VERSION = (
    "1.2.0"  # 1.1: the variation sources of section 5; 1.2: the conditions of section 12
)
MAX_SEED = 2**63 - 1
DEFAULT_BATCH = 1024  # episodes integrated together: large enough to amortise numpy's overhead


class SimulatedRig(Rig):
    """The actuator (seven chambers unless `mechanics.chambers` says otherwise), its valves,
    pump and sensors, simulated."""

    needs_operator = False

    def __init__(
        self,
        seed: int = 0,
        *,
        imu: ImuConfig | None = None,
        params: SimParams | None = None,
        nominal_pressure_kpa: float | None = None,
        pressure_sensors: bool = True,
        force_sensor: bool = True,
        first_episode: int = 0,
        clock_ns: int = 0,
        rig_id: str | None = None,
        batch_size: int = DEFAULT_BATCH,
        regulator: RegulatorParams | None = None,
        profile: RigProfile | None = None,
    ) -> None:
        """`profile` (a rig profile, `profiles.load_profile`) gives the parameters and,
        when it states one, the rig unit; `params` gives parameters without a profile."""
        self.seed = check_int("seed", seed, 0, MAX_SEED)
        self.imu = imu or ImuConfig()
        if profile is not None and params is not None:
            raise InvalidInput("params", "give a rig profile or parameters, not both")
        self.profile = profile
        self.params = profile.params if profile is not None else (params or SimParams())
        self.nominal_pressure_kpa = check_range(
            "nominal_pressure_kpa",
            self.params.pneumatics.nominal_pressure_kpa
            if nominal_pressure_kpa is None
            else nominal_pressure_kpa,
            0.0,
            0.8 * self.params.pneumatics.pump_stall_kpa,
            low_inclusive=False,
            unit="kPa (above 80 % of the pump's stall pressure the valves cannot fill in time)",
        )
        self.pressure_sensors = pressure_sensors
        self.force_sensor = force_sensor
        self.rig_id = rig_id or f"sim-{self.seed}"
        self.batch_size = check_int("batch_size", batch_size, 1, 100_000)
        self.next_episode = check_int("first_episode", first_episode, 0, MAX_SEED)
        self.clock_ns = check_int("clock_ns", clock_ns, 0, MAX_SEED)
        self._condition = Condition()
        self.n_chambers = self.params.mechanics.chambers
        self._unit = (
            profile.unit.rig_unit()
            if profile is not None and profile.unit is not None
            else RigUnit.sample(self.params, self.n_chambers, np.random.default_rng([self.seed, 0]))
        )
        self._integrator = Integrator(self.params, self.n_chambers)
        self._imu_seq = 0
        self._pressure_seq = 0
        self._force_seq = 0
        self._description = self._describe()
        # Closed-loop hold (failure recovery): the firmware's regulator and the state of
        # the hold in progress, dropped by any episode, pre-inflation or close.
        self.regulator = regulator or RegulatorParams()
        self._hold: ClosedLoopActuator | None = None
        self._holds = 0
        self._valve_seq = 0

    # -- Rig interface -------------------------------------------------------------------

    def describe(self) -> RigDescription:
        return self._description

    @property
    def unit(self) -> RigUnit:
        """The built actuator this rig simulates: the profile's, or drawn from the seed."""
        return self._unit

    def _describe(self) -> RigDescription:
        return RigDescription(
            rig_id=self.rig_id,
            kind="sim",
            version=SIMULATOR_VERSION,
            n_chambers=self.n_chambers,
            imu=self.imu,
            pressure_rate_hz=self.params.pressure_sensor.rate_hz if self.pressure_sensors else None,
            force_rate_hz=self.params.force_sensor.rate_hz if self.force_sensor else None,
            nominal_pressure_kpa=self.nominal_pressure_kpa,
            parameters=self._parameters(),
        )

    def _parameters(self) -> dict[str, object]:
        """What a recording keeps of the model: the seed, every parameter, the profile
        (name and sha256) and, when the profile states it, the rig unit."""
        out: dict[str, object] = {"seed": self.seed, "sim": self.params.to_dict()}
        if self.profile is not None:
            out["profile"] = self.profile.ref()
            out["unit"] = "seed" if self.profile.unit is None else self.profile.unit.to_dict()
        return out

    def apply_condition(self, condition: Condition) -> None:
        self._condition = self.check_condition(condition)
        if self._hold is not None:  # during a hold, a new hole opens from the next step
            self._hold.set_punctures(_diameters(condition, self.n_chambers))

    def pre_inflate(self) -> None:
        """Every simulated episode starts pre-inflated; the time it takes is on the clock."""
        self._hold = None

    def close(self) -> None:
        """All valves closed: a hold in progress ends (its state is dropped)."""
        self._hold = None

    @property
    def valves_open(self) -> bool:
        """Whether a hold in progress has any valve commanded or still open."""
        return self._hold is not None and self._hold.valves_open

    def hold(self, targets_kpa: Sequence[float | None], duration_s: float) -> HoldStream:
        """Closed-loop pressure hold (`Rig.hold`; docs/simulator.md section 8)."""
        targets, vent, duration_s = self._check_hold(targets_kpa, duration_s)
        act = self._hold_actuator()
        start_step = act.step
        n_steps = max(1, round(duration_s * 1e3 / self.params.dt_ms))
        before = (act.cmd_in.copy(), act.cmd_ex.copy())
        traces = act.advance(targets, vent, n_steps)
        start_ns = self.clock_ns
        dt_ns = round(self.params.dt_ms * 1e6)
        step_t = start_ns + dt_ns * np.arange(n_steps, dtype=np.int64)
        pressure = self._hold_pressure(traces, start_step, step_t)
        force = self._hold_force(traces, act.rng, duration_s, step_t) if self.force_sensor else None
        valves = _switchings(traces.inlet_cmd, traces.exhaust_cmd, before, step_t)
        self.clock_ns = start_ns + n_steps * dt_ns
        return HoldStream(
            start_ns=start_ns,
            end_ns=self.clock_ns,
            targets_kpa=tuple(None if v else float(t) for t, v in zip(targets, vent, strict=True)),
            pressure=pressure,
            force=force,
            valves=valves,
            info={"regulator": self.regulator.to_dict()},
        )

    def _check_hold(
        self, targets_kpa: Sequence[float | None], duration_s: float
    ) -> tuple[np.ndarray, np.ndarray, float]:
        """The hold's targets (kPa, 0 where vented), which chambers vent, and its duration."""
        stall = self.params.pneumatics.pump_stall_kpa
        if len(targets_kpa) != self.n_chambers:
            raise InvalidInput(
                "targets_kpa", f"expected {self.n_chambers} targets, got {len(targets_kpa)}"
            )
        targets = np.array(
            [
                0.0
                if t is None
                else check_range(f"targets_kpa[{i + 1}]", t, 0.0, stall, unit="kPa (pump stall)")
                for i, t in enumerate(targets_kpa)
            ]
        )
        vent = np.array([t is None for t in targets_kpa])
        duration_s = check_range(
            "duration_s", duration_s, 0.0, 600.0, low_inclusive=False, unit="s"
        )
        return targets, vent, duration_s

    def _hold_actuator(self) -> ClosedLoopActuator:
        """The hold in progress, or a new one from the pre-inflated actuator (each hold
        draws its noise from its own generator, `[seed, 2, n]`)."""
        if self._condition.simulator_only:
            raise InvalidInput(
                "condition",
                f"a closed-loop hold simulates punctures and contact only, not "
                f"{', '.join(self._condition.simulator_only)}; hold under a plain condition",
            )
        if self._hold is None:
            self._hold = ClosedLoopActuator(
                self._integrator,
                self._unit,
                self.nominal_pressure_kpa,
                _diameters(self._condition, self.n_chambers),
                self._condition.contact,
                self.regulator,
                np.random.default_rng([self.seed, 2, self._holds]),
            )
            self._holds += 1
        return self._hold

    def _hold_pressure(
        self, traces: HoldTraces, start_step: int, step_t: np.ndarray
    ) -> PressureSamples:
        """The regulator's own pressure readings at the sensor's rate, as counts."""
        ps = self.params.pressure_sensor
        n_steps = len(step_t)
        every = max(1, round(1e3 / (ps.rate_hz * self.params.dt_ms)))
        pick = np.flatnonzero((start_step + np.arange(n_steps)) % every == 0)
        counts = np.rint(traces.measured_kpa[pick] * ps.counts_per_kpa + ps.offset_counts)
        pressure = PressureSamples(
            t_ns=step_t[pick],
            seq=(self._pressure_seq + np.arange(len(pick))).astype(np.uint32),
            counts=np.clip(counts, 0, 1023).astype(np.uint16),
            scale_kpa=1.0 / ps.counts_per_kpa,
            offset_counts=ps.offset_counts,
        )
        self._pressure_seq += len(pick)
        return pressure

    def _hold_force(
        self,
        traces: HoldTraces,
        rng: np.random.Generator,
        duration_s: float,
        step_t: np.ndarray,
    ) -> ForceSamples:
        """The tip-force sensor over the hold, with its noise from the hold's generator."""
        fs = self.params.force_sensor
        n_steps = len(step_t)
        t_rel = np.arange(0.0, duration_s, 1.0 / fs.rate_hz)
        idx = np.minimum((t_rel * 1e3 / self.params.dt_ms).astype(np.int64), n_steps - 1)
        newton = traces.force_n[idx] + fs.noise_n * rng.standard_normal(len(idx))
        force = ForceSamples(
            t_ns=step_t[idx],
            seq=(self._force_seq + np.arange(len(idx))).astype(np.uint32),
            counts=np.rint(newton / fs.newton_per_count + fs.offset_counts).astype(np.int32),
            scale_n=fs.newton_per_count,
            offset_counts=fs.offset_counts,
        )
        self._force_seq += len(idx)
        return force

    def run(self, protocol: Protocol, chamber: int) -> EpisodeStream:
        return next(iter(self.run_many([EpisodeRequest(protocol, chamber, self._condition)])))

    def now_ns(self) -> int:
        return self.clock_ns

    def run_many(self, requests: Sequence[EpisodeRequest]) -> Iterator[EpisodeStream]:
        """Integrate consecutive episodes of one protocol together, in batches."""
        self._hold = None  # episodes start pre-inflated, as after the paper's pre-inflation
        for request in requests:
            for chamber in request.protocol.group_of(request.chamber):
                self.check_chamber(chamber)
            self.check_condition(request.condition)
        for protocol, group in groupby(requests, key=lambda r: r.protocol):
            items = list(group)
            for start in range(0, len(items), self.batch_size):
                yield from self._run_batch(protocol, items[start : start + self.batch_size])

    # -- internals -----------------------------------------------------------------------

    def _step_index(self, t_rel_ns: np.ndarray) -> np.ndarray:
        """The integration step at (or just before) each sample time."""
        return np.floor(t_rel_ns * 1e-6 / self.params.dt_ms + 1e-9).astype(np.int64)

    def true_traces(
        self,
        protocol: Protocol,
        requests: Sequence[EpisodeRequest],
        edit: Callable[[BatchPhysics], BatchPhysics] | None = None,
    ) -> tuple[RawTraces, BatchPhysics]:
        """The noise-free physics of the next episodes, without running them.

        For physics tests and studies: the rig's clock and episode counter do not move.
        `edit` may change the sampled physical quantities before integration.
        """
        _, phys, raw = self._physics(protocol, list(requests), self.clock_ns, edit)
        return raw, phys

    def _physics(
        self,
        protocol: Protocol,
        requests: list[EpisodeRequest],
        clock_ns: int,
        edit: Callable[[BatchPhysics], BatchPhysics] | None = None,
    ) -> tuple[list[np.random.Generator], BatchPhysics, RawTraces]:
        keys = range(self.next_episode, self.next_episode + len(requests))
        rngs = [np.random.default_rng([self.seed, 1, key]) for key in keys]
        phys = sample_batch(
            self.params,
            self._unit,
            [r.chamber for r in requests],
            [r.condition for r in requests],
            self.nominal_pressure_kpa,
            rngs,
            [s * 1e-9 for s in self._starts(protocol, len(requests), clock_ns)],
            [protocol.group_of(r.chamber)[1:] for r in requests],
        )
        if edit is not None:
            phys = edit(phys)
        return rngs, phys, self._integrator.run(phys, protocol, self.nominal_pressure_kpa)

    def _period_ns(self, protocol: Protocol) -> int:
        return round((protocol.duration_ms * 1e-3 + self.params.inter_episode_s) * 1e9)

    def _starts(self, protocol: Protocol, n: int, clock_ns: int) -> list[int]:
        return [clock_ns + i * self._period_ns(protocol) for i in range(n)]

    def _run_batch(self, protocol: Protocol, requests: list[EpisodeRequest]) -> list[EpisodeStream]:
        n = len(requests)
        starts = self._starts(protocol, n, self.clock_ns)
        rngs, phys, raw = self._physics(protocol, requests, self.clock_ns)
        # Sensor noise is drawn after the physics, from each episode's generator in turn.
        unit_noise = np.empty((n, raw.imu_force.shape[1], 6))
        for row, rng in zip(unit_noise, rngs, strict=True):
            rng.standard_normal(out=row)
        accel, gyro = mpu.imu_counts(
            raw.imu_force,
            raw.imu_rate,
            self._unit.imu,
            self.imu,
            self.params.imu_noise,
            phys.campaign_time_s,
            unit_noise,
            phys.imu_rotation,
        )
        streams = [
            self._stream(protocol, req, starts[i], accel[i], gyro[i], raw, i, rngs[i])
            for i, req in enumerate(requests)
        ]
        self.next_episode += n
        self.clock_ns = starts[-1] + self._period_ns(protocol)
        self._condition = requests[-1].condition
        return streams

    def _stream(
        self,
        protocol: Protocol,
        request: EpisodeRequest,
        start_ns: int,
        accel: np.ndarray,
        gyro: np.ndarray,
        raw: RawTraces,
        i: int,
        rng: np.random.Generator,
    ) -> EpisodeStream:
        """Episode `i` of a batch as the rig reports it; its pressure noise, then its
        force noise, come from its generator `rng` in that order."""
        imu = self._imu_samples(start_ns, accel, gyro)
        pressure = None
        if self.pressure_sensors and protocol.record_pressure:
            pressure = self._pressure_samples(protocol, start_ns, raw.pressure_pa[i], rng)
        force = None
        if self.force_sensor and request.condition.contact:
            force = self._force_samples(protocol, start_ns, raw.force_n[i], rng)
        return EpisodeStream(
            protocol=protocol,
            chamber=request.chamber,
            condition=request.condition,
            start_ns=start_ns,
            end_ns=start_ns + round(protocol.duration_ms * 1e6),
            valves=_valve_events(protocol, request.chamber, start_ns),
            imu=imu,
            pressure=pressure,
            force=force,
        )

    def _imu_samples(self, start_ns: int, accel: np.ndarray, gyro: np.ndarray) -> ImuSamples:
        period = round(1e9 / self.imu.rate_hz)
        n_imu = len(accel)
        imu = ImuSamples(
            t_ns=start_ns + period * np.arange(n_imu, dtype=np.int64),
            seq=(self._imu_seq + np.arange(n_imu)).astype(np.uint32),
            accel_counts=accel,
            gyro_counts=gyro,
            accel_scale=mpu.accel_scale(self.imu),
            gyro_scale=mpu.gyro_scale(self.imu),
        )
        self._imu_seq += n_imu
        return imu

    def _pressure_samples(
        self, protocol: Protocol, start_ns: int, pressure_pa: np.ndarray, rng: np.random.Generator
    ) -> PressureSamples:
        """The chamber pressure sensors over one episode (`pressure_pa`: (N, K) per step)."""
        ps = self.params.pressure_sensor
        t_rel = _sensor_times_ns(protocol, ps.rate_hz)
        true_kpa = pressure_pa[self._step_index(t_rel)] * 1e-3
        kpa = true_kpa + ps.noise_kpa * rng.standard_normal(true_kpa.shape)
        counts = np.clip(np.rint(kpa * ps.counts_per_kpa + ps.offset_counts), 0, 1023).astype(
            np.uint16
        )
        n_p = len(counts)
        pressure = PressureSamples(
            t_ns=start_ns + t_rel,
            seq=(self._pressure_seq + np.arange(n_p)).astype(np.uint32),
            counts=counts,
            scale_kpa=1.0 / ps.counts_per_kpa,
            offset_counts=ps.offset_counts,
        )
        self._pressure_seq += n_p
        return pressure

    def _force_samples(
        self, protocol: Protocol, start_ns: int, force_n: np.ndarray, rng: np.random.Generator
    ) -> ForceSamples:
        """The tip-force sensor over one episode (`force_n`: (N,) per step)."""
        fs = self.params.force_sensor
        t_rel = _sensor_times_ns(protocol, fs.rate_hz)
        true_n = force_n[self._step_index(t_rel)]
        newton = true_n + fs.noise_n * rng.standard_normal(true_n.shape)
        n_f = len(newton)
        force = ForceSamples(
            t_ns=start_ns + t_rel,
            seq=(self._force_seq + np.arange(n_f)).astype(np.uint32),
            counts=np.rint(newton / fs.newton_per_count + fs.offset_counts).astype(np.int32),
            scale_n=fs.newton_per_count,
            offset_counts=fs.offset_counts,
        )
        self._force_seq += n_f
        return force


def _diameters(condition: Condition, n_chambers: int) -> np.ndarray:
    return np.array([condition.diameter_mm(c) for c in range(1, n_chambers + 1)])


def _switchings(
    inlet: np.ndarray,
    exhaust: np.ndarray,
    before: tuple[np.ndarray, np.ndarray],
    step_t: np.ndarray,
) -> ValveEvents:
    """Valve events from the regulator's (N, K) commands: one per change of command
    (`before`: the commands in force when the hold started)."""
    times, chambers, kinds, opens = [], [], [], []
    for kind, cmd, prev in ((Valve.INLET, inlet, before[0]), (Valve.EXHAUST, exhaust, before[1])):
        change = np.diff(cmd.astype(np.int8), axis=0, prepend=prev.astype(np.int8)[None])
        n, c = np.nonzero(change)
        times.append(step_t[n])
        chambers.append(c + 1)
        kinds.append(np.full(len(n), kind))
        opens.append(change[n, c] > 0)
    t = np.concatenate(times)
    order = np.argsort(t, kind="stable")
    return ValveEvents(
        t_ns=t[order].astype(np.int64),
        chamber=np.concatenate(chambers)[order].astype(np.uint8),
        valve=np.concatenate(kinds)[order].astype(np.uint8),
        is_open=np.concatenate(opens)[order].astype(bool),
    )


def _sensor_times_ns(protocol: Protocol, rate_hz: float) -> np.ndarray:
    """Sample times of a sensor running at `rate_hz` over one episode, from its start."""
    n = int(protocol.duration_ms * 1e-3 * rate_hz)
    return np.rint(np.arange(n) * (1e9 / rate_hz)).astype(np.int64)


def _valve_events(protocol: Protocol, chamber: int, start_ns: int) -> ValveEvents:
    """The schedule as the rig's clock executes it: exact on the simulator's clock; in
    time order, chamber by chamber (its group's, `Protocol.group_of`) at equal times."""
    times, chambers, valves, opens = [], [], [], []
    for c in protocol.commands:
        kind = c.valve
        for edge, is_open in ((c.start_ms, True), (c.start_ms + c.duration_ms, False)):
            for member in protocol.group_of(chamber):
                times.append(start_ns + round(edge * 1e6))
                chambers.append(member)
                valves.append(kind)
                opens.append(is_open)
    return ValveEvents(
        t_ns=np.array(times, dtype=np.int64),
        chamber=np.array(chambers, dtype=np.uint8),
        valve=np.array(valves, dtype=np.uint8),
        is_open=np.array(opens, dtype=bool),
    )
