"""`SerialRig`: the rig interface on an Arduino Mega 2560 running `recorder/src/firmware`.

One reader thread turns the byte stream into frames (bad ones are counted, never used)
and files them: replies to the command that asked, samples and valve events into
buffers stamped with 64-bit device time. One heartbeat thread keeps the firmware's
watchdog fed and the clock map fresh. `run` plans the episode on the device clock
(pulses and the episode window, `start_margin_ms` ahead), lets the firmware time it,
and cuts the buffers at the window the firmware reports as executed.

An episode is flagged (`EpisodeStream.quality`, written into its END boundary) when
anything went wrong on the link during its window: a damaged frame, a frame missing from
the device's frame sequence, a sample missing from a sensor's sequence, a lost episode
mark, samples that did not arrive. Link incidents are placed on the device clock by the
frames around them, so trouble between episodes flags no episode. Damaged frames are
discarded whole, so no sample or valve event can be attributed to the wrong time or
episode; what is missing stays missing.

Samples keep the device's own sequence numbers. The device streams between episodes too
and only each window is recorded, so the numbers jump from one episode to the next; a
jump inside a window (or at its edges, placed by time) is a drop.
"""

from __future__ import annotations

import contextlib
import itertools
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import serial

from punctures.errors import EXIT_DAMAGED, InvalidInput, PuncturesError
from punctures.recorder.conditions import Condition
from punctures.recorder.kinds import N_CHAMBERS, Valve
from punctures.recorder.protocols import Protocol
from punctures.recorder.rig import Rig, RigDescription
from punctures.recorder.serial import codec
from punctures.recorder.serial.clock import ClockMap, unwrap_us
from punctures.recorder.serial.settings import (
    HX711_RATE_HZ,
    PRESSURE_COUNTS_PER_KPA,
    PRESSURE_OFFSET_COUNTS,
    SerialSettings,
)
from punctures.recorder.streams import (
    EpisodeStream,
    ForceSamples,
    ImuSamples,
    PressureSamples,
    ValveEvents,
)

HEARTBEAT_PERIOD_S = 0.1
REPLY_TIMEOUT_S = 1.0
COMMAND_RETRIES = 2  # a command whose reply is lost is sent again, under the same seq
SAMPLES_TIMEOUT_S = 10.0  # after the window's end; the device is checked alive meanwhile
INCIDENT_PAD_US = 20_000  # a link incident this close to a window touches it
G0 = 9.80665


class RigLost(PuncturesError):
    """The device stopped answering or the port went away in the middle of work."""

    exit_code = EXIT_DAMAGED


class _TooLate(Exception):
    """The device refused a pulse or window as already past (the host was slow)."""


ERR_IN_PAST = 7
SCHEDULE_ATTEMPTS = 3  # the margin doubles on each


@dataclass
class EpisodeQuality:
    """What went wrong while one episode was in flight (all zero: a clean episode)."""

    bad_frames: int = 0  # frames that failed COBS or CRC
    lost_frames: int = 0  # gaps in the device's frame sequence
    imu_dropped: int = 0  # gaps in the IMU sample sequence
    pressure_dropped: int = 0
    force_dropped: int = 0
    late: bool = False  # samples up to the window's end did not all arrive
    marks_missing: bool = False  # the firmware's END mark of the window was lost

    @property
    def flagged(self) -> bool:
        return bool(
            self.bad_frames
            or self.lost_frames
            or self.imu_dropped
            or self.pressure_dropped
            or self.force_dropped
            or self.late
            or self.marks_missing
        )

    def to_dict(self) -> dict[str, Any]:
        return {**self.__dict__, "flagged": self.flagged}


@dataclass
class _Link:
    """Counters and buffers the reader thread fills (guarded by `lock`)."""

    lock: threading.Lock = field(default_factory=threading.Lock)
    parser: codec.FrameParser = field(default_factory=codec.FrameParser)
    replies: dict[int, codec.Frame] = field(default_factory=dict)
    imu: deque[tuple[int, int, tuple[int, ...]]] = field(default_factory=deque)
    pressure: deque[tuple[int, int, tuple[int, ...]]] = field(default_factory=deque)
    force: deque[tuple[int, int, int]] = field(default_factory=deque)
    valves: deque[tuple[int, int, int, int, int]] = field(default_factory=deque)
    episodes: deque[tuple[int, int, int]] = field(default_factory=deque)
    faults: deque[tuple[int, int, int, int]] = field(default_factory=deque)
    preinflated: deque[tuple[int, int]] = field(default_factory=deque)
    # (from_us, to_us, bad_frames, lost_frames): link trouble placed on the device clock
    incidents: deque[tuple[int, int, int, int]] = field(
        default_factory=lambda: deque(maxlen=100_000)
    )
    last_frame_seq: int | None = None
    heartbeats: dict[int, int] = field(default_factory=dict)  # command seq -> host ns sent
    rx_ns: int = 0  # host time of the read being filed
    lost_frames: int = 0
    retried_commands: int = 0  # commands sent again after their reply was lost
    device_us: int = 0  # latest 64-bit device time seen
    last_rx: float = 0.0
    status: tuple[int, ...] | None = None
    failure: str = ""


class SerialRig(Rig):
    """The Arduino rig over USB serial (pyserial)."""

    def __init__(self, settings: SerialSettings, *, seed: int = 0) -> None:
        self.settings = settings
        self.seed = seed  # unused by hardware; kept for the recording's metadata
        self._link = _Link()
        self._seq = 0
        self._send_lock = threading.RLock()  # the heartbeat thread reserves a seq, then sends
        self._stop = threading.Event()
        self._clock = ClockMap()
        self._closed = False
        self._condition = Condition()
        self._quality: dict[int, EpisodeQuality] = {}
        try:
            self._port = serial.Serial(settings.port, codec.BAUD, timeout=0.02, write_timeout=1.0)
        except (serial.SerialException, OSError, ValueError) as err:
            raise InvalidInput(
                "--rig",
                f"cannot open serial port {settings.port}: {_reason(err)}; check the USB cable "
                "and the port name (ls /dev/ttyACM* /dev/ttyUSB*), or run `punctures rig "
                "emulate` to try the serial path without hardware",
            ) from None
        self._reader = threading.Thread(
            target=self._read_loop, name="serial-rig-reader", daemon=True
        )
        self._heart = threading.Thread(
            target=self._heartbeat_loop, name="serial-rig-heartbeat", daemon=True
        )
        try:
            self._port.reset_input_buffer()
            self._link.last_rx = time.monotonic()
            self._reader.start()
            self.hello = self._handshake()
            self._configure()
            self._heart.start()
            self._wait_for_sync()
            self._command(codec.CMD_STREAM, b"\x01")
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
        self._condition = condition
        self._command(*codec.condition(dict(condition.punctures), condition.contact))

    def pre_inflate(self) -> None:
        """Pump on, then each chamber's inlet for `fill_ms` or until nominal pressure."""
        s = self.settings
        with self._link.lock:
            self._link.preinflated.clear()
        self._command(codec.CMD_PUMP, b"\x01")
        target = s.nominal_counts if self._pressure_on else 0
        self._command(
            codec.CMD_PREINFLATE, s.fill_ms.to_bytes(2, "little") + target.to_bytes(2, "little")
        )
        deadline = time.monotonic() + N_CHAMBERS * s.fill_ms / 1000.0 + 2.0
        while True:
            with self._link.lock:
                if self._link.preinflated:
                    return
            self._check_alive()
            if time.monotonic() > deadline:
                raise RigLost(
                    f"{self._where}: pre-inflation did not finish; check the pump and valves"
                )
            time.sleep(0.01)

    def run(self, protocol: Protocol, chamber: int) -> EpisodeStream:
        chamber = self.check_chamber(chamber)
        s = self.settings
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
        duration_us = round(protocol.duration_ms * 1000)
        link = self._link
        start_us = self._schedule(protocol, chamber, duration_us)
        started, ended, marks_missing = self._await_episode(start_us, duration_us)
        with_pressure = self._pressure_on and protocol.record_pressure
        with_force = self._force_on and self._condition.contact
        late = not self._await_samples(ended, with_pressure, with_force)
        quality = EpisodeQuality(late=late, marks_missing=marks_missing)
        with link.lock:
            imu, quality.imu_dropped = _window(link.imu, started, ended)
            pressure, quality.pressure_dropped = _window(link.pressure, started, ended)
            force, quality.force_dropped = _window(link.force, started, ended)
            valves = [v for v in link.valves if started <= v[0] <= ended]
            for t_from, t_to, bad, lost in link.incidents:
                if t_to >= started - INCIDENT_PAD_US and t_from <= ended + INCIDENT_PAD_US:
                    quality.bad_frames += bad
                    quality.lost_frames += lost
        if not with_pressure:
            quality.pressure_dropped = 0
        if not with_force:
            quality.force_dropped = 0
        stream = self._stream(
            protocol,
            chamber,
            started,
            ended,
            imu,
            pressure if with_pressure else None,
            force if with_force else None,
            valves,
            quality,
        )
        self._quality[id(stream)] = quality
        return stream

    def _schedule(self, protocol: Protocol, chamber: int, duration_us: int) -> int:
        """Queue the protocol's pulses and the episode window on the device clock,
        `start_margin_ms` ahead; return the window's start. When the host was too slow
        and the device found a time already past, its schedule is emptied (ALL_OFF, pump
        back on) and the episode planned again with twice the margin."""
        link = self._link
        margin_ms = self.settings.start_margin_ms
        for _ in range(SCHEDULE_ATTEMPTS):
            start_us = self._clock.to_device_us(time.monotonic_ns()) + margin_ms * 1000
            with link.lock:
                # Everything before this episode is history: the buffers hold one episode.
                link.imu.clear()
                link.pressure.clear()
                link.force.clear()
                link.valves.clear()
                link.episodes.clear()
            try:
                for c in protocol.commands:
                    valve = int(c.valve)  # the wire code (protocol.h) is the Valve value
                    self._command(
                        *codec.pulse(
                            chamber,
                            valve,
                            start_us + round(c.start_ms * 1000),
                            round(c.duration_ms * 1000),
                        ),
                        late_ok=True,
                    )
                self._command(*codec.episode(chamber, start_us, duration_us), late_ok=True)
                return start_us
            except _TooLate:
                self._all_off()
                self._command(codec.CMD_PUMP, b"\x01")
                margin_ms *= 2
            except BaseException:
                self._all_off_quietly()
                raise
        raise RigLost(
            f"{self._where}: could not queue the episode ahead of the device clock "
            f"(margin up to {margin_ms // 2} ms); the host is too busy or the link too slow"
        )

    def quality(self, stream: EpisodeStream) -> EpisodeQuality:
        """Transport problems while `stream` was recorded (flagged when any)."""
        return self._quality.get(id(stream), EpisodeQuality())

    def close(self) -> None:
        """All valves closed and pump off (best effort), threads stopped, port released."""
        if self._closed:
            return
        self._closed = True
        if not self._link.failure and getattr(self, "_port", None) is not None:
            try:
                self._all_off()
                self._command(codec.CMD_STREAM, b"\x00", timeout=0.2)
            except PuncturesError:
                pass
        self._stop.set()
        for t in (getattr(self, "_heart", None), getattr(self, "_reader", None)):
            if t is not None and t.is_alive():
                t.join(timeout=1.0)
        port = getattr(self, "_port", None)
        if port is not None:
            with contextlib.suppress(serial.SerialException, OSError):
                port.close()

    # -- link ----------------------------------------------------------------------------

    @property
    def _where(self) -> str:
        return f"serial:{self.settings.port}"

    @property
    def _pressure_on(self) -> bool:
        return self.settings.pressure and bool(self.hello.capabilities & codec.CAP_PRESSURE)

    @property
    def _force_on(self) -> bool:
        return self.settings.force and bool(self.hello.capabilities & codec.CAP_FORCE)

    @property
    def counters(self) -> dict[str, int]:
        """Transport counters since the port opened."""
        with self._link.lock:
            return {
                "frames": self._link.parser.frames,
                "bad_frames": self._link.parser.bad_frames,
                "lost_frames": self._link.lost_frames,
                "retried_commands": self._link.retried_commands,
            }

    @property
    def faults(self) -> list[tuple[int, int, int, int]]:
        with self._link.lock:
            return list(self._link.faults)

    @property
    def last_status(self) -> tuple[int, ...] | None:
        with self._link.lock:
            return self._link.status

    def _send(self, msg_type: int, body: bytes, seq: int | None = None) -> int:
        """Send a command under the next seq, or again under `seq` (a retry: the firmware
        answers a repeated seq with its kept reply and does not run the command twice)."""
        with self._send_lock:
            if seq is None:
                self._seq = (self._seq + 1) & 0xFFFF
                seq = self._seq
            try:
                self._port.write(codec.encode_frame(msg_type, seq, body))
            except (serial.SerialException, OSError) as err:
                self._link.failure = f"the port went away ({_reason(err)})"
                self._check_alive()
        return seq

    def _command(
        self,
        msg_type: int,
        body: bytes = b"",
        timeout: float = REPLY_TIMEOUT_S,
        *,
        late_ok: bool = False,
    ) -> codec.Frame:
        """Send and wait for the ACK/NACK (or HELLO/HEARTBEAT reply) carrying our seq.

        `late_ok`: a refusal as "in the past" raises `_TooLate` for the caller to retry.
        """
        seq = self._send(msg_type, body)
        deadline = time.monotonic() + timeout
        retries = 0
        while True:
            with self._link.lock:
                reply = self._link.replies.pop(seq, None)
            if reply is not None:
                break
            self._check_alive()
            now = time.monotonic()
            if now > deadline and not (now < deadline + 4 * timeout and self._unread()):
                quiet = time.monotonic() - self._link.last_rx
                if quiet <= timeout and retries < COMMAND_RETRIES:
                    # the device talks but our reply is missing: a damaged frame ate it
                    retries += 1
                    with self._link.lock:
                        self._link.retried_commands += 1
                    self._send(msg_type, body, seq)
                    deadline = time.monotonic() + timeout
                    continue
                state = (
                    f"the device has been silent for {quiet:.1f} s"
                    if quiet > timeout
                    else "no reply"
                )
                raise RigLost(
                    f"{self._where}: command 0x{msg_type:02x} got no answer within {timeout:g} s "
                    f"({state}); check the USB cable and the board's power"
                )
            time.sleep(0.001)
        if reply.type == codec.TLM_NACK:
            _, _, code, detail = codec.decode_nack(reply.body)
            if late_ok and code == ERR_IN_PAST:
                raise _TooLate
            self._refused(msg_type, code, detail)
        return reply

    def _unread(self) -> bool:
        """Bytes wait in the port: the device talks, our reader thread is behind."""
        try:
            return self._port.in_waiting > 0
        except (serial.SerialException, OSError, TypeError, ValueError):
            return False

    def _refused(self, msg_type: int, code: int, detail: int) -> None:
        reason = codec.ERRORS.get(code, f"error {code}")
        if (
            msg_type == codec.CMD_CONFIGURE
            and code == 8
            and 1 <= detail <= len(codec.CONFIG_FIELDS)
        ):
            raise InvalidInput(
                f"--rig {codec.CONFIG_FIELDS[detail - 1]}", f"the device refused it: {reason}"
            )
        raise InvalidInput(
            "--rig", f"{self._where} refused command 0x{msg_type:02x}: {reason} ({detail})"
        )

    def _check_alive(self) -> None:
        link = self._link
        if link.failure:
            raise RigLost(
                f"{self._where}: {link.failure}; check the USB cable and the board's power "
                "(the episode in flight is not recorded; resume with --resume)"
            )
        if time.monotonic() - link.last_rx > self.settings.silence_s and not self._unread():
            raise RigLost(
                f"{self._where}: the device has been silent for {self.settings.silence_s:g} s; "
                "check the USB cable and the board's power (the episode in flight is not recorded)"
            )

    def _read_loop(self) -> None:
        link, port = self._link, self._port
        while not self._stop.is_set():
            try:
                data = port.read(max(1, min(port.in_waiting, 65536)))
            except (serial.SerialException, OSError, TypeError) as err:
                link.failure = f"the port went away ({_reason(err)})"
                return
            if not data:
                continue
            now = time.monotonic()
            with link.lock:
                link.last_rx = now
                link.rx_ns = time.monotonic_ns()
                bad0, t0 = link.parser.bad_frames, link.device_us
                for frame in link.parser.feed(data):
                    self._file(frame)
                if link.parser.bad_frames > bad0:
                    # damaged bytes in this read: somewhere between the frames around it
                    link.incidents.append((t0, link.device_us, link.parser.bad_frames - bad0, 0))

    def _file(self, f: codec.Frame) -> None:
        """Put one frame where it belongs (called with the lock held)."""
        link = self._link
        gap = 0
        if link.last_frame_seq is not None:
            gap = (f.seq - link.last_frame_seq - 1) & 0xFFFF
            if gap and gap < 0x8000:
                link.lost_frames += gap
            else:
                gap = 0
        link.last_frame_seq = f.seq
        before_us = link.device_us
        self._file_body(f)
        if gap:
            # frames lost between the last one filed and this one, on the device clock
            link.incidents.append((before_us, max(before_us, link.device_us), 0, gap))

    def _file_body(self, f: codec.Frame) -> None:
        link = self._link
        t = f.type
        try:
            if t == codec.TLM_IMU:
                seq, t32, v = codec.decode_imu(f.body)
                link.device_us = unwrap_us(t32, link.device_us)
                link.imu.append((seq, link.device_us, v))
            elif t == codec.TLM_PRESSURE:
                seq, t32, _, c = codec.decode_pressure(f.body)
                link.pressure.append((seq, unwrap_us(t32, link.device_us), c))
            elif t == codec.TLM_FORCE:
                seq, t32, counts = codec.decode_force(f.body)
                link.force.append((seq, unwrap_us(t32, link.device_us), counts))
            elif t == codec.TLM_VALVE:
                t32, chamber, valve, is_open, cause = codec.decode_valve(f.body)
                link.valves.append((unwrap_us(t32, link.device_us), chamber, valve, is_open, cause))
            elif t == codec.TLM_EPISODE:
                t64, chamber, phase = codec.decode_episode(f.body)
                link.device_us = max(link.device_us, t64)
                link.episodes.append((t64, chamber, phase))
            elif t == codec.TLM_STATUS:
                link.status = codec.decode_status(f.body)
                link.device_us = max(link.device_us, link.status[0])
            elif t == codec.TLM_FAULT:
                t32, code, chamber, detail = codec.decode_fault(f.body)
                link.faults.append((unwrap_us(t32, link.device_us), code, chamber, detail))
            elif t == codec.TLM_PREINFLATED:
                link.preinflated.append(codec.decode_preinflated(f.body))
            elif t in (codec.TLM_ACK, codec.TLM_NACK):
                link.replies[codec.decode_ack(f.body[:3])[1]] = f
            elif t == codec.TLM_HEARTBEAT:
                cmd_seq, t64 = codec.decode_heartbeat(f.body)
                link.device_us = max(link.device_us, t64)
                sent = link.heartbeats.pop(cmd_seq, None)
                if sent is None:
                    link.replies[cmd_seq] = f
                else:  # a clock sync point: sent, device time, read back
                    self._clock.add(sent, link.rx_ns, t64)
            elif t == codec.TLM_HELLO:
                link.replies[int.from_bytes(f.body[:2], "little")] = f
        except Exception:  # a CRC-valid frame of the wrong length: count it as damaged
            link.parser.bad_frames += 1

    def _handshake(self) -> codec.Hello:
        deadline = time.monotonic() + self.settings.handshake_s
        while time.monotonic() < deadline:
            seq = self._send(*codec.hello())
            until = min(deadline, time.monotonic() + 0.25)
            while time.monotonic() < until:
                with self._link.lock:
                    reply = self._link.replies.pop(seq, None)
                if reply is not None and reply.type == codec.TLM_HELLO:
                    return self._check_version(codec.decode_hello(reply.body))
                if self._link.failure:
                    self._check_alive()
                time.sleep(0.005)
        raise InvalidInput(
            "--rig",
            f"no answer from {self._where} within {self.settings.handshake_s:g} s at "
            f"{codec.BAUD} baud: is it an Arduino running the softbot firmware? Flash it "
            "with `make firmware` and `make -C recorder/src/firmware flash PORT=...`",
        )

    def _check_version(self, hello: codec.Hello) -> codec.Hello:
        if hello.version != codec.PROTO_VERSION:
            raise InvalidInput(
                "--rig",
                f"{self._where} speaks protocol version {hello.version}, this toolkit speaks "
                f"version {codec.PROTO_VERSION}; flash the firmware from this checkout "
                "(make firmware, then make -C recorder/src/firmware flash PORT=...)",
            )
        return hello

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
        self._command(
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

    def _heartbeat_loop(self) -> None:
        """Feed the firmware's watchdog every 100 ms, never waiting for a reply (a slow
        reply must not delay the next heartbeat); the reader turns replies into clock
        sync points."""
        link = self._link
        while not self._stop.wait(HEARTBEAT_PERIOD_S):
            if link.failure:
                return
            sent = time.monotonic_ns()
            with self._send_lock:
                seq = (self._seq + 1) & 0xFFFF
                with link.lock:
                    link.heartbeats[seq] = sent
                    for old in [k for k, v in link.heartbeats.items() if sent - v > 2e9]:
                        del link.heartbeats[old]
                try:
                    self._send(codec.CMD_HEARTBEAT, b"")
                except PuncturesError:
                    return

    def _wait_for_sync(self) -> None:
        deadline = time.monotonic() + 2.0
        while len(self._clock._points) < 3 and time.monotonic() < deadline:
            self._check_alive()
            time.sleep(0.02)
        if not self._clock.synced:
            raise RigLost(f"{self._where}: no heartbeat reply; the device does not keep time")

    def _all_off(self) -> None:
        self._command(codec.CMD_ALL_OFF, timeout=0.3)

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
        while True:
            with self._link.lock:
                phases = [phase for _, _, phase in self._link.episodes]
                passed = self._link.device_us >= end_us + INCIDENT_PAD_US
            if codec.EPISODE_ABORTED in phases:
                raise RigLost(
                    f"{self._where}: the firmware aborted the episode (safety watchdog: "
                    f"{self._fault_text()}); every valve is closed"
                )
            if codec.EPISODE_END in phases:
                marks_missing = False
                break
            if passed:  # the mark's frame was damaged: the clock says the window is over
                marks_missing = True
                break
            self._check_alive()
            if time.monotonic() > deadline:
                self._all_off_quietly()
                raise RigLost(f"{self._where}: the episode did not end on time; valves closed")
            time.sleep(0.005)
        # The marks confirm the window; its bounds are the plan's, on the device clock
        # that stamps every sample and timed every pulse (a mark is emitted when the
        # firmware's loop passes the time, up to a loop pass later).
        return start_us, end_us, marks_missing

    def _await_samples(self, end_us: int, pressure: bool, force: bool) -> bool:
        """Wait until every recorded stream has passed the window's end (samples lag the
        marks); False when one did not in time."""
        deadline = time.monotonic() + SAMPLES_TIMEOUT_S
        link = self._link
        while True:
            with link.lock:
                streams = [link.imu]
                streams += [link.pressure] if pressure else []
                streams += [link.force] if force else []
                if all(q and q[-1][1] >= end_us for q in streams):
                    return True
            if time.monotonic() > deadline:
                return False
            self._check_alive()
            time.sleep(0.005)

    def _fault_text(self) -> str:
        with self._link.lock:
            codes = [codec.FAULTS.get(f[1], str(f[1])) for f in self._link.faults]
        return "; ".join(codes) or "no fault reported"

    # -- streams -------------------------------------------------------------------------

    def _stream(
        self,
        protocol: Protocol,
        chamber: int,
        start_us: int,
        end_us: int,
        imu: list[tuple[int, int, tuple[int, ...]]],
        pressure: list[tuple[int, int, tuple[int, ...]]] | None,
        force: list[tuple[int, int, int]] | None,
        valves: list[tuple[int, int, int, int, int]],
        quality: EpisodeQuality,
    ) -> EpisodeStream:
        cfg = self.settings.imu
        seq = np.array([x[0] for x in imu], dtype=np.uint32)
        values = np.array([x[2] for x in imu], dtype=np.int16).reshape(-1, 6)
        imu_samples = ImuSamples(
            t_ns=np.array([x[1] for x in imu], dtype=np.int64) * 1000,
            seq=seq,
            accel_counts=values[:, :3].copy(),
            gyro_counts=values[:, 3:].copy(),
            accel_scale=G0 / cfg.accel_lsb_per_g,
            gyro_scale=np.pi / 180.0 / cfg.gyro_lsb_per_dps,
        )
        p_samples = None
        if pressure is not None:
            p_samples = PressureSamples(
                t_ns=np.array([x[1] for x in pressure], dtype=np.int64) * 1000,
                seq=np.array([x[0] for x in pressure], dtype=np.uint32),
                counts=np.array([x[2] for x in pressure], dtype=np.uint16).reshape(-1, N_CHAMBERS),
                scale_kpa=1.0 / PRESSURE_COUNTS_PER_KPA,
                offset_counts=PRESSURE_OFFSET_COUNTS,
            )
        f_samples = None
        if force is not None:
            f_samples = ForceSamples(
                t_ns=np.array([x[1] for x in force], dtype=np.int64) * 1000,
                seq=np.array([x[0] for x in force], dtype=np.uint32),
                counts=np.array([x[2] for x in force], dtype=np.int32),
                scale_n=self.settings.force_n_per_count,
                offset_counts=self.settings.force_offset_counts,
            )
        return EpisodeStream(
            protocol=protocol,
            chamber=chamber,
            condition=self._condition,
            start_ns=start_us * 1000,
            end_ns=end_us * 1000,
            valves=ValveEvents(
                t_ns=np.array([v[0] for v in valves], dtype=np.int64) * 1000,
                chamber=np.array([v[1] for v in valves], dtype=np.uint8),
                valve=np.array([v[2] for v in valves], dtype=np.uint8),
                is_open=np.array([bool(v[3]) for v in valves], dtype=bool),
            ),
            imu=imu_samples,
            pressure=p_samples,
            force=f_samples,
            quality=quality.to_dict(),
        )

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
                "clock": self._clock.to_dict(),
                "time_base": "device microseconds since boot (times in recordings are device time)",
            },
        )


def _window(buffer: deque, start_us: int, end_us: int) -> tuple[list, int]:
    """The samples `(seq, t_us, ...)` of `buffer` in [start, end) and how many are missing
    there by sequence number: inside the window, and at its edges those of the missing
    ones whose time (between the neighbours, on the sensor's regular grid) falls inside."""
    items = list(buffer)
    inside = [x for x in items if start_us <= x[1] < end_us]
    before = next((x for x in reversed(items) if x[1] < start_us), None)
    after = next((x for x in items if x[1] >= end_us), None)
    missing = 0
    for a, b in itertools.pairwise(inside):
        missing += max(0, b[0] - a[0] - 1)
    if not inside:
        if before is not None and after is not None:
            missing += _missing_between(before, after, start_us, end_us)
        return inside, missing
    if before is not None:
        missing += _missing_between(before, inside[0], start_us, end_us)
    if after is not None:
        missing += _missing_between(inside[-1], after, start_us, end_us)
    return inside, missing


def _missing_between(a: tuple, b: tuple, start_us: int, end_us: int) -> int:
    """Samples missing between neighbours a and b whose interpolated time is in the window."""
    k = b[0] - a[0] - 1
    if k <= 0:
        return 0
    j = np.arange(1, k + 1)
    t = a[1] + (b[1] - a[1]) * j / (k + 1)
    return int(np.sum((t >= start_us) & (t < end_us)))


def _reason(err: BaseException) -> str:
    text = str(err).strip() or type(err).__name__
    return text.splitlines()[0]
