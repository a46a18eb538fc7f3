"""The simulator as the firmware host build's physical world.

The host build reports what the firmware schedules and executes (pulses, episode
windows, the IMU configuration, the operator's condition); this module answers with the
sensor samples the simulated actuator produces, time-stamped in device microseconds and
written ahead of time, so the firmware hands each one over when its clock reaches it.

Between episodes the actuator rests pre-inflated: the IMU reads the equilibrium pose
with the part's noise and low-pass. An episode window announced by the firmware is run
through the simulator's physics (`SimulatedRig.true_traces`) with exactly the pulses the
firmware has queued inside it, then through the simulator's MPU-6050 model. Like the
simulated rig, every episode starts pre-inflated (pre-inflation itself is not modelled),
and the pulses are known before the window opens (the host plans them ahead), which is
what lets the batch integrator serve a real-time stream.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from punctures.errors import InvalidInput
from punctures.recorder.conditions import Condition
from punctures.recorder.kinds import N_CHAMBERS, Valve
from punctures.recorder.protocols import ValveCommand
from punctures.recorder.rig import DLPF_BANDWIDTHS_HZ, EpisodeRequest, ImuConfig
from punctures.recorder.sim import SimParams, SimulatedRig
from punctures.recorder.sim import imu as mpu
from punctures.recorder.sim.physics import RigUnit

IMU_RECORD = np.dtype([("tag", "u1"), ("t", "<u8"), ("v", "<i2", (6,))])
PRESSURE_RECORD = np.dtype([("tag", "u1"), ("t", "<u8"), ("v", "<u2", (N_CHAMBERS,))])
FORCE_RECORD = np.dtype([("tag", "u1"), ("t", "<u8"), ("v", "<i4")])
DISCARD_RECORD = np.dtype([("tag", "u1"), ("t", "<u8")])


@dataclass(frozen=True)
class PulseSchedule:
    """The firmware's queued pulses inside one window, in the shape the integrator reads
    from a `Protocol` (`commands`, `duration_ms`)."""

    commands: tuple[ValveCommand, ...]
    duration_ms: float
    name: str = "emulated"

    def group_of(self, chamber: int) -> tuple[int, ...]:
        """The window's physics perturbs its own chamber alone (`Protocol.group_of`)."""
        return (chamber,)


@dataclass(frozen=True)
class WindowSamples:
    """A window's samples: device times (us) and values, per sensor."""

    imu_t: np.ndarray
    imu_v: np.ndarray
    pressure_t: np.ndarray
    pressure_v: np.ndarray
    force_t: np.ndarray
    force_v: np.ndarray


@dataclass
class Window:
    """One episode window and its samples, computed once the firmware announced it."""

    chamber: int
    start_us: int
    end_us: int
    # Set in one assignment once computed: the producing thread reads it without the lock.
    samples: WindowSamples | None = None


@dataclass
class World:
    """Seeded physics behind the host build; thread-safe (notes in, samples out)."""

    seed: int = 0
    params: SimParams = field(default_factory=SimParams)
    imu: ImuConfig = field(default_factory=ImuConfig)
    pressure_period_us: int = 0
    force_on: bool = False
    condition: Condition = field(default_factory=Condition)
    lock: threading.Lock = field(default_factory=threading.Lock)

    def __post_init__(self) -> None:
        if self.params.mechanics.chambers != N_CHAMBERS:
            raise InvalidInput(
                "mechanics.chambers",
                f"the firmware drives {N_CHAMBERS} chambers; its emulated world cannot have "
                f"{self.params.mechanics.chambers}",
            )
        self._sim = SimulatedRig(seed=self.seed, imu=self.imu, params=self.params)
        self._unit = RigUnit.sample(self.params, N_CHAMBERS, np.random.default_rng([self.seed, 0]))
        self._pulses: list[tuple[int, int, int, int]] = []
        self._windows: list[Window] = []
        self._episodes = 0
        self._rest_rng = np.random.default_rng([self.seed, 4])
        self._rest: dict[tuple, tuple[np.ndarray, np.ndarray, np.ndarray, float]] = {}
        self.cursor_imu = 0
        self.cursor_pressure = 0
        self.cursor_force = 0
        self._discard: int | None = None  # samples from this time on were rest: replace them
        # Every sensor's records are written up to here (exclusive): the AVR harness runs
        # the chip no further, so no sample reaches the firmware late.
        self.produced_until = 0

    # -- notes from the firmware ---------------------------------------------------------

    def note(self, line: str) -> None:
        parts = line.split()
        if not parts:
            return
        kind, args = parts[0], parts[1:]
        if kind == "CONFIG":
            div, dlpf, afs, gfs = (int(a) for a in args)
            with self.lock:
                self.imu = ImuConfig(
                    rate_hz=1000.0 / (div + 1),
                    accel_full_scale_g=(2, 4, 8, 16)[afs],
                    gyro_full_scale_dps=(250, 500, 1000, 2000)[gfs],
                    dlpf_hz=DLPF_BANDWIDTHS_HZ[dlpf - 1],
                )
                self._sim = SimulatedRig(seed=self.seed, imu=self.imu, params=self.params)
        elif kind == "PRESSURE":
            mask, period_ms = int(args[0]), int(args[1])
            with self.lock:
                self.pressure_period_us = period_ms * 1000 if mask else 0
        elif kind == "FORCE":
            with self.lock:
                self.force_on = args[0] == "1"
        elif kind == "CONDITION":
            punctures = {int(c): int(d) / 1000.0 for c, d in (a.split(":") for a in args[1:])}
            with self.lock:
                self.condition = Condition(punctures=punctures, contact=args[0] == "1")
        elif kind == "PULSE":
            with self.lock:
                self._pulses.append(tuple(int(a) for a in args))  # type: ignore[arg-type]
        elif kind == "CLEARED":  # ALL_OFF or the watchdog emptied the firmware's schedule
            at_us = int(args[0])
            with self.lock:
                self._pulses = [p for p in self._pulses if p[2] < at_us]
        elif kind == "EPISODE":
            chamber, at_us, dur_us = (int(a) for a in args)
            window = Window(chamber, at_us, at_us + dur_us)
            with self.lock:
                self._windows.append(window)
                # Rest samples already written for the window's time (the note came late)
                # are dropped by the device and written again from the window's physics.
                cursors = (self.cursor_imu, self.cursor_pressure, self.cursor_force)
                if max(cursors) > at_us:
                    self._discard = min(at_us, self._discard or at_us)
                    self.cursor_imu = min(self.cursor_imu, at_us)
                    self.cursor_pressure = min(self.cursor_pressure, at_us)
                    self.cursor_force = min(self.cursor_force, at_us)
            self._compute(window)

    def _compute(self, w: Window) -> None:
        with self.lock:
            pulses = [
                p for p in self._pulses if w.start_us <= p[2] < w.end_us and p[0] == w.chamber
            ]
            self._pulses = [p for p in self._pulses if p[2] >= w.end_us]
            condition, cfg = self.condition, self.imu
            index = self._episodes
            self._episodes += 1
        schedule = PulseSchedule(
            commands=tuple(
                ValveCommand((at - w.start_us) / 1000.0, dur / 1000.0, Valve(v))
                for _, v, at, dur in sorted(pulses, key=lambda p: p[2])
            ),
            duration_ms=(w.end_us - w.start_us) / 1000.0,
        )
        sim = self._sim
        sim.next_episode = index
        sim.clock_ns = w.start_us * 1000
        request = EpisodeRequest(schedule, w.chamber, condition)  # type: ignore[arg-type]
        raw, phys = sim.true_traces(schedule, [request])  # type: ignore[arg-type]
        rng = np.random.default_rng([self.seed, 3, index])
        noise = rng.standard_normal((1, raw.imu_force.shape[1], 6))
        accel, gyro = mpu.imu_counts(
            raw.imu_force,
            raw.imu_rate,
            self._unit.imu,
            cfg,
            self.params.imu_noise,
            phys.campaign_time_s,
            noise,
        )
        period = round(1e6 / cfg.rate_hz)
        n = accel.shape[1]
        pressure_t, pressure_v = self._pressure(raw.pressure_pa[0], w.start_us, w.end_us, rng)
        force_t, force_v = self._force(raw.force_n[0], w.start_us, w.end_us, rng)
        w.samples = WindowSamples(
            imu_t=w.start_us + period * np.arange(n, dtype=np.int64),
            imu_v=np.concatenate([accel[0], gyro[0]], axis=1),
            pressure_t=pressure_t,
            pressure_v=pressure_v,
            force_t=force_t,
            force_v=force_v,
        )

    def _steps(self, t_rel_us: np.ndarray, n_steps: int) -> np.ndarray:
        return np.minimum((t_rel_us / 1000.0 / self.params.dt_ms).astype(np.int64), n_steps - 1)

    def _pressure(
        self, pa: np.ndarray, start: int, end: int, rng: np.random.Generator
    ) -> tuple[np.ndarray, np.ndarray]:
        period = self.pressure_period_us or 2000
        t = np.arange(start, end, period, dtype=np.int64)
        ps = self.params.pressure_sensor
        kpa = pa[self._steps(t - start, len(pa))] * 1e-3 + ps.noise_kpa * rng.standard_normal(
            (len(t), N_CHAMBERS)
        )
        counts = np.clip(np.rint(kpa * ps.counts_per_kpa + ps.offset_counts), 0, 1023).astype(
            np.uint16
        )
        return t, counts

    def _force(
        self, fn: np.ndarray, start: int, end: int, rng: np.random.Generator
    ) -> tuple[np.ndarray, np.ndarray]:
        fs = self.params.force_sensor
        t = np.arange(start, end, round(1e6 / fs.rate_hz), dtype=np.int64)
        newton = fn[self._steps(t - start, len(fn))] + fs.noise_n * rng.standard_normal(len(t))
        return t, np.rint(newton / fs.newton_per_count + fs.offset_counts).astype(np.int32)

    # -- samples to the firmware ---------------------------------------------------------

    def _rest_state(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
        """Ideal IMU force and rate, chamber pressures and tip force at rest."""
        key = (tuple(self.condition.punctures.items()), self.condition.contact)
        if key not in self._rest:
            idle = PulseSchedule(commands=(), duration_ms=50.0)
            probe = SimulatedRig(seed=self.seed, params=self.params)
            raw, _ = probe.true_traces(idle, [EpisodeRequest(idle, 1, self.condition)])  # type: ignore[arg-type]
            self._rest[key] = (
                raw.imu_force[0, -1].copy(),
                raw.imu_rate[0, -1].copy(),
                raw.pressure_pa[0, -1].copy(),
                float(raw.force_n[0, -1]),
            )
        return self._rest[key]

    def produce(self, until_us: int) -> bytes:
        """Records for every sensor up to device time `until_us` (exclusive)."""
        with self.lock:
            out = []
            if self._discard is not None:
                rec = np.zeros(1, DISCARD_RECORD)
                rec["tag"], rec["t"] = ord("D"), self._discard
                out.append(rec.tobytes())
                self._discard = None
            out.append(self._imu_until(until_us))
            if self.pressure_period_us:
                out.append(self._pressure_until(until_us))
            if self.force_on:
                out.append(self._force_until(until_us))
            done = min(
                self.cursor_imu,
                self.cursor_pressure if self.pressure_period_us else until_us,
                self.cursor_force if self.force_on else until_us,
            )
            self._windows = [w for w in self._windows if w.end_us > done]
            self.produced_until = done
        return b"".join(out)

    def _blocking_window(self, cursor: int, until: int) -> tuple[Window | None, int]:
        """The window at or after `cursor` that cuts [cursor, until), and where rest ends."""
        for w in sorted(self._windows, key=lambda w: w.start_us):
            if w.end_us <= cursor:
                continue
            return w, min(until, w.start_us)
        return None, until

    def _imu_until(self, until: int) -> bytes:
        period = round(1e6 / self.imu.rate_hz)
        chunks = []
        while self.cursor_imu < until:
            w, rest_end = self._blocking_window(self.cursor_imu, until)
            if self.cursor_imu < rest_end:
                t = np.arange(self.cursor_imu, rest_end, period, dtype=np.int64)
                chunks.append(self._imu_rest(t))
                self.cursor_imu = int(t[-1]) + period
                if w is not None and self.cursor_imu >= w.start_us:
                    # The window keeps its own grid from its first instant; the rest
                    # grid before it ends with one shorter interval (outside any episode).
                    self.cursor_imu = w.start_us
                continue
            if w is None or (s := w.samples) is None:
                break  # the window's samples are still being computed
            sel = (s.imu_t >= self.cursor_imu) & (s.imu_t < min(until, w.end_us))
            chunks.append(_records(IMU_RECORD, b"I", s.imu_t[sel], s.imu_v[sel]))
            if until >= w.end_us:
                self.cursor_imu = w.end_us
            else:
                self.cursor_imu = int(s.imu_t[sel][-1]) + period if np.any(sel) else until
                break
        return b"".join(chunks)

    def _imu_rest(self, t: np.ndarray) -> bytes:
        force, rate, _, _ = self._rest_state()
        n = len(t)
        noise = self._rest_rng.standard_normal((1, n, 6))
        f = np.broadcast_to(force, (1, n, 3))
        r = np.broadcast_to(rate, (1, n, 3))
        cfg = ImuConfig(
            rate_hz=1000.0,
            accel_full_scale_g=self.imu.accel_full_scale_g,
            gyro_full_scale_dps=self.imu.gyro_full_scale_dps,
            dlpf_hz=self.imu.dlpf_hz,
        )
        accel, gyro = mpu.imu_counts(
            f, r, self._unit.imu, cfg, self.params.imu_noise, np.zeros(1), noise
        )
        return _records(IMU_RECORD, b"I", t, np.concatenate([accel[0], gyro[0]], axis=1))

    def _sensor_until(
        self,
        cursor: int,
        until: int,
        period: int,
        rest: Callable[[np.ndarray], bytes],
        inside: Callable[[WindowSamples, int, int], bytes],
    ) -> tuple[bytes, int]:
        """Records of one sensor from `cursor` to `until`: `rest(t)` between windows,
        `inside(samples, from_us, to_us)` inside one."""
        chunks = []
        while cursor < until:
            w, rest_end = self._blocking_window(cursor, until)
            if cursor < rest_end:
                t = np.arange(cursor, rest_end, period, dtype=np.int64)
                chunks.append(rest(t))
                cursor = int(t[-1]) + period
                if w is not None and cursor >= w.start_us:
                    cursor = w.start_us
                continue
            if w is None or (s := w.samples) is None:
                break
            chunks.append(inside(s, cursor, min(until, w.end_us)))
            if until >= w.end_us:
                cursor = w.end_us
            else:
                cursor = until
                break
        return b"".join(chunks), cursor

    def _pressure_until(self, until: int) -> bytes:
        ps = self.params.pressure_sensor

        def rest(t: np.ndarray) -> bytes:
            _, _, pa, _ = self._rest_state()
            kpa = pa * 1e-3 + ps.noise_kpa * self._rest_rng.standard_normal((len(t), N_CHAMBERS))
            v = np.clip(np.rint(kpa * ps.counts_per_kpa + ps.offset_counts), 0, 1023)
            return _records(PRESSURE_RECORD, b"P", t, v.astype(np.uint16))

        def inside(s: WindowSamples, from_us: int, to_us: int) -> bytes:
            sel = (s.pressure_t >= from_us) & (s.pressure_t < to_us)
            return _records(PRESSURE_RECORD, b"P", s.pressure_t[sel], s.pressure_v[sel])

        data, self.cursor_pressure = self._sensor_until(
            self.cursor_pressure, until, self.pressure_period_us, rest, inside
        )
        return data

    def _force_until(self, until: int) -> bytes:
        fs = self.params.force_sensor

        def rest(t: np.ndarray) -> bytes:
            _, _, _, fn = self._rest_state()
            newton = fn + fs.noise_n * self._rest_rng.standard_normal(len(t))
            v = np.rint(newton / fs.newton_per_count + fs.offset_counts).astype(np.int32)
            return _records(FORCE_RECORD, b"F", t, v)

        def inside(s: WindowSamples, from_us: int, to_us: int) -> bytes:
            sel = (s.force_t >= from_us) & (s.force_t < to_us)
            return _records(FORCE_RECORD, b"F", s.force_t[sel], s.force_v[sel])

        data, self.cursor_force = self._sensor_until(
            self.cursor_force, until, round(1e6 / fs.rate_hz), rest, inside
        )
        return data


def _records(dtype: np.dtype, tag: bytes, t: np.ndarray, v: np.ndarray) -> bytes:
    rec = np.empty(len(t), dtype=dtype)
    rec["tag"] = tag[0]
    rec["t"] = t
    rec["v"] = v
    return rec.tobytes()
