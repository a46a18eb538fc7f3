"""`SerialRig`: the rig interface on an Arduino Mega 2560 running `recorder/src/firmware`.

The transport (`link.SerialLink`: the port, the reader and heartbeat threads, commands
retried under their seq, the device clock map) is below; this module holds what a rig
does with it. `run` plans the episode on the device clock (pulses and the episode
window, `start_margin_ms` ahead), lets the firmware time it, and cuts what arrived at
the window the firmware reports as executed (`episode.cut`); the episode is flagged
when the link had trouble inside its window (`episode.EpisodeQuality`).
"""

from __future__ import annotations

import contextlib
import time
from pathlib import Path

from punctures.errors import InvalidInput, PuncturesError
from punctures.recorder.conditions import Condition
from punctures.recorder.kinds import N_CHAMBERS, Valve
from punctures.recorder.protocols import Protocol
from punctures.recorder.rig import Rig, RigDescription
from punctures.recorder.serial import codec
from punctures.recorder.serial.board import board_id
from punctures.recorder.serial.episode import INCIDENT_PAD_US, EpisodeQuality, cut, to_stream
from punctures.recorder.serial.inbox import FaultRecord
from punctures.recorder.serial.link import RigLost, SerialLink, TooLate
from punctures.recorder.serial.settings import HX711_RATE_HZ, SerialSettings
from punctures.recorder.streams import EpisodeStream

CLOCK_STALL_S = 2.0  # the device clock frozen this long while a window is open: not ending
SAMPLES_TIMEOUT_S = 10.0  # after the window's end; the device is checked alive meanwhile
SCHEDULE_ATTEMPTS = 3  # the margin doubles on each


class SerialRig(Rig):
    """The Arduino rig over USB serial (pyserial)."""

    def __init__(self, settings: SerialSettings, *, seed: int = 0) -> None:
        self.settings = settings
        self.seed = seed  # unused by hardware; kept for the recording's metadata
        self._closed = False
        self._condition = Condition()
        self._quality: dict[int, EpisodeQuality] = {}
        self._link = SerialLink(settings.port, silence_s=settings.silence_s)
        try:
            self._link.start()
            self.hello = self._link.handshake(settings.handshake_s)
            self._configure()
            self._link.start_heartbeats()
            self._link.command(codec.CMD_STREAM, b"\x01")
        except BaseException:
            self.close()
            raise
        self.needs_operator = not bool(self.hello.capabilities & codec.CAP_EMULATOR)
        self._description = self._describe()

    # -- Rig interface -------------------------------------------------------------------

    def describe(self) -> RigDescription:
        return self._description

    def apply_condition(self, condition: Condition) -> None:
        """Tell the device what the operator set up (the emulator applies it to physics)."""
        self._condition = self.check_condition(condition)
        self._link.command(*codec.condition(dict(condition.punctures), condition.contact))

    def pre_inflate(self) -> None:
        """Pump on, then each chamber's inlet for `fill_ms` or until nominal pressure."""
        s = self.settings
        self._link.inbox.clear_preinflated()
        self._link.command(codec.CMD_PUMP, b"\x01")
        target = s.nominal_counts if self._pressure_on else 0
        self._link.command(
            codec.CMD_PREINFLATE, s.fill_ms.to_bytes(2, "little") + target.to_bytes(2, "little")
        )
        deadline = time.monotonic() + N_CHAMBERS * s.fill_ms / 1000.0 + 2.0
        while True:
            if self._link.inbox.preinflated_done():
                return
            self._link.check_alive()
            if time.monotonic() > deadline:
                raise RigLost(
                    f"{self._link.where}: pre-inflation did not finish; check the pump and valves"
                )
            time.sleep(0.01)

    def run(self, protocol: Protocol, chamber: int) -> EpisodeStream:
        chamber = self.check_chamber(chamber)
        self._check_pulses(protocol)
        duration_us = round(protocol.duration_ms * 1000)
        start_us = self._schedule(protocol, chamber, duration_us)
        started, ended, marks_missing = self._await_episode(start_us, duration_us)
        with_pressure = self._pressure_on and protocol.record_pressure
        with_force = self._force_on and self._condition.contact
        late = not self._await_samples(ended, with_pressure, with_force)
        window, quality = cut(
            self._link.inbox.snapshot(),
            started,
            ended,
            pressure=with_pressure,
            force=with_force,
            late=late,
            marks_missing=marks_missing,
        )
        stream = to_stream(window, quality, protocol, chamber, self._condition, self.settings)
        self._quality[id(stream)] = quality
        return stream

    def _check_pulses(self, protocol: Protocol) -> None:
        """Refuse pulses the firmware would refuse, before anything is sent."""
        s = self.settings
        if protocol.groups:
            # The firmware would time several valves at once (PULSE per valve), but the
            # host here queues one chamber's pulses per episode window and the emulator's
            # physics perturbs that chamber alone: nothing would check a group's schedule.
            raise InvalidInput(
                "protocol.groups",
                "simultaneous groups run on the simulated rig only (the serial rig schedules "
                "one chamber per episode); remove `groups` or use --rig sim",
            )
        for k, c in enumerate(protocol.commands):
            name = "inflate_ms" if c.valve is Valve.INLET else "deflate_ms"
            if c.duration_ms > s.max_pulse_ms:
                raise InvalidInput(
                    f"protocol.{name}",
                    f"pulse {k + 1} lasts {c.duration_ms:g} ms, over the serial rig's "
                    f"max_pulse_ms ({s.max_pulse_ms} ms); shorten it or open the rig with "
                    f"serial:PORT?max_pulse_ms=N (the firmware allows up to {codec.FW_MAX_PULSE_MS})",
                )
            if c.duration_ms < 0.001:
                raise InvalidInput(f"protocol.{name}", "a pulse must last at least 1 us")

    def _schedule(self, protocol: Protocol, chamber: int, duration_us: int) -> int:
        """Queue the protocol's pulses and the episode window on the device clock,
        `start_margin_ms` ahead; return the window's start. When the host was too slow
        and the device found a time already past, its schedule is emptied (ALL_OFF, pump
        back on) and the episode planned again with twice the margin."""
        link = self._link
        margin_ms = self.settings.start_margin_ms
        for _ in range(SCHEDULE_ATTEMPTS):
            start_us = link.clock.to_device_us(time.monotonic_ns()) + margin_ms * 1000
            # Everything before this episode is history: the buffers hold one episode.
            link.inbox.clear_episode()
            try:
                for c in protocol.commands:
                    valve = int(c.valve)  # the wire code (protocol.h) is the Valve value
                    link.command(
                        *codec.pulse(
                            chamber,
                            valve,
                            start_us + round(c.start_ms * 1000),
                            round(c.duration_ms * 1000),
                        ),
                        late_ok=True,
                    )
                link.command(*codec.episode(chamber, start_us, duration_us), late_ok=True)
                return start_us
            except TooLate:
                self._all_off()
                link.command(codec.CMD_PUMP, b"\x01")
                margin_ms *= 2
            except BaseException:
                self._all_off_quietly()
                raise
        raise RigLost(
            f"{link.where}: could not queue the episode ahead of the device clock "
            f"(margin up to {margin_ms // 2} ms); the host is too busy or the link too slow"
        )

    def now_ns(self) -> int:
        """The firmware clock now (its microseconds, in ns), from the host clock fit."""
        return self._link.clock.to_device_us(time.monotonic_ns()) * 1000

    def quality(self, stream: EpisodeStream) -> EpisodeQuality:
        """Transport problems while `stream` was recorded (flagged when any)."""
        return self._quality.get(id(stream), EpisodeQuality())

    def close(self) -> None:
        """All valves closed and pump off (best effort), threads stopped, port released."""
        if self._closed:
            return
        self._closed = True
        if not self._link.failure:
            try:
                self._all_off()
                self._link.command(codec.CMD_STREAM, b"\x00", timeout=0.2)
            except PuncturesError:
                pass
        self._link.close()

    # -- state ---------------------------------------------------------------------------

    @property
    def _pressure_on(self) -> bool:
        return self.settings.pressure and bool(self.hello.capabilities & codec.CAP_PRESSURE)

    @property
    def _force_on(self) -> bool:
        return self.settings.force and bool(self.hello.capabilities & codec.CAP_FORCE)

    @property
    def counters(self) -> dict[str, int]:
        """Transport counters since the port opened."""
        return self._link.counters

    @property
    def faults(self) -> list[FaultRecord]:
        return self._link.inbox.fault_list()

    @property
    def last_status(self) -> tuple[int, ...] | None:
        return self._link.inbox.last_status()

    # -- device --------------------------------------------------------------------------

    def _configure(self) -> None:
        s, caps = self.settings, self.hello.capabilities
        if s.max_pulse_ms > self.hello.max_pulse_ms or s.max_inflate_ms > self.hello.max_inflate_ms:
            raise InvalidInput(
                "--rig max_pulse_ms",
                f"the firmware allows pulses up to {self.hello.max_pulse_ms} ms and inflation "
                f"up to {self.hello.max_inflate_ms} ms",
            )
        pressure = s.pressure and bool(caps & codec.CAP_PRESSURE)
        force = s.force and bool(caps & codec.CAP_FORCE)
        self._link.command(
            *codec.configure(
                s.imu.decimation - 1,
                s.dlpf_cfg,
                s.accel_fs_sel,
                s.gyro_fs_sel,
                0x7F if pressure else 0,
                s.pressure_period_ms,
                force,
                s.heartbeat_timeout_ms,
                s.max_pulse_ms,
                s.max_inflate_ms,
                s.pressure_limit_counts if pressure else 0,
            )
        )

    def _all_off(self) -> None:
        self._link.command(codec.CMD_ALL_OFF, timeout=0.3)

    def _all_off_quietly(self) -> None:
        """Close everything if the device still listens; its watchdog does it otherwise."""
        with contextlib.suppress(PuncturesError):
            self._all_off()

    def _await_episode(self, start_us: int, duration_us: int) -> tuple[int, int, bool]:
        """Wait for the firmware's end mark of the window; return its bounds and whether
        the mark was lost (the device clock then passed the end without one)."""
        end_us = start_us + duration_us
        deadline = (
            time.monotonic() + (self.settings.start_margin_ms * 1000 + duration_us) / 1e6 + 2.0
        )
        last_device_us = -1
        while True:
            phases, device_us = self._link.inbox.episode_phases()
            if device_us > last_device_us:
                # A device whose clock still advances gets more time: a simulated chip on
                # a loaded PC runs slower than real time (a board's clock never does).
                last_device_us = device_us
                deadline = max(deadline, time.monotonic() + CLOCK_STALL_S)
            passed = device_us >= end_us + INCIDENT_PAD_US
            if codec.EPISODE_ABORTED in phases:
                raise RigLost(
                    f"{self._link.where}: the firmware aborted the episode (safety watchdog: "
                    f"{self._fault_text()}); every valve is closed{self._watchdog_hint()}"
                )
            if codec.EPISODE_END in phases:
                marks_missing = False
                break
            if passed:  # the mark's frame was damaged: the clock says the window is over
                marks_missing = True
                break
            self._link.check_alive()
            if time.monotonic() > deadline:
                self._all_off_quietly()
                raise RigLost(f"{self._link.where}: the episode did not end on time; valves closed")
            time.sleep(0.005)
        # The marks confirm the window; its bounds are the plan's, on the device clock
        # that stamps every sample and timed every pulse (a mark is emitted when the
        # firmware's loop passes the time, up to a loop pass later).
        return start_us, end_us, marks_missing

    def _await_samples(self, end_us: int, pressure: bool, force: bool) -> bool:
        """Wait until every recorded stream has passed the window's end (samples lag the
        marks); False when one did not in time."""
        deadline = time.monotonic() + SAMPLES_TIMEOUT_S
        while True:
            if self._link.inbox.streams_past(end_us, pressure=pressure, force=force):
                return True
            if time.monotonic() > deadline:
                return False
            self._link.check_alive()
            time.sleep(0.005)

    def _watchdog_hint(self) -> str:
        """What to do when the host, not the link, starved the watchdog."""
        if not any(f[1] == codec.FAULT_HEARTBEAT_LOST for f in self.faults):
            return ""
        return (
            f"; if this computer was busy, give the watchdog longer "
            f"(`--rig serial:PORT?heartbeat_timeout_ms=N`, now {self.settings.heartbeat_timeout_ms}, "
            f"up to {codec.FW_MAX_HEARTBEAT_MS}) and resume with --resume"
        )

    def _fault_text(self) -> str:
        codes = [codec.FAULTS.get(f[1], str(f[1])) for f in self.faults]
        return "; ".join(codes) or "no fault reported"

    # -- description ---------------------------------------------------------------------

    def _describe(self) -> RigDescription:
        s, h = self.settings, self.hello
        return RigDescription(
            rig_id=s.rig_id or f"serial-{Path(s.port).name}",
            kind="serial",
            version=h.firmware,
            n_chambers=h.n_chambers,
            imu=s.imu,
            pressure_rate_hz=1000.0 / s.pressure_period_ms if self._pressure_on else None,
            force_rate_hz=HX711_RATE_HZ if self._force_on else None,
            nominal_pressure_kpa=s.nominal_pressure_kpa,
            parameters={
                "port": s.port,
                "board_id": board_id(s.port, s.rig_id, bool(h.capabilities & codec.CAP_EMULATOR)),
                "baud": codec.BAUD,
                "protocol_version": h.version,
                "emulator": bool(h.capabilities & codec.CAP_EMULATOR),
                "heartbeat_timeout_ms": s.heartbeat_timeout_ms,
                "max_pulse_ms": s.max_pulse_ms,
                "max_inflate_ms": s.max_inflate_ms,
                "pressure_limit_kpa": s.pressure_limit_kpa,
                "fill_ms": s.fill_ms,
                "force_n_per_count": s.force_n_per_count,
                "force_offset_counts": s.force_offset_counts,
                "clock": self._link.clock.to_dict(),
                "time_base": "device microseconds since boot (times in recordings are device time)",
            },
        )
