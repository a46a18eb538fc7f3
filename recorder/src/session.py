"""Writing one recording session: labelled episodes from a rig into one MCAP file.

An episode goes to the file as: a `BEGIN` boundary on `/episodes` (all labels) at its
start time, its samples and valve events in time order, and an `END` boundary (the same
labels plus how many messages of each kind the episode holds, and what the rig noticed
about its link: `flagged`, `quality_json`) at its end time. The END is the closing
boundary: an episode counts only when it is on disk.

Flushing: in fast mode an episode is one chunk, written when the episode is complete. In
real-time mode messages are released at their rig time (10 ms ticks, as a serial link
delivers them) and a chunk is written at least every `flush_interval_s` and at the END, so
a crash loses less than that of the episode in flight, never a closed episode.

Closed-loop runs (failure recovery) use the same writer: `write_holds` adds pressure
holds (`hold.HoldStream`: their setpoints on `/setpoints`, samples and valve switchings on
the episode channels) and the host's events (`/events`, each with its `EventKind`), with
the same schemas as every recording.

Times: the samples carry the rig's clock (`EpisodeStream` times, boundaries' `start_ns`
and `end_ns`); the file's MCAP log times are on the wall clock, so that Foxglove, `mcap
info` and rerun show the day it was recorded: log time = rig time + one offset per
session, fixed at the first chunk so that its first message is logged at the session's
`created_utc` (the host clock, or `SOURCE_DATE_EPOCH`, or the sweep's: same-seed runs stay
byte-identical), and written as the `punctures.clock` metadata record just before it. The
rig clock, monotonic, advances the log times from there.
"""

from __future__ import annotations

import contextlib
import json
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from punctures.recorder import mcap_format as fmt
from punctures.recorder import messages as msg
from punctures.recorder.hold import HoldStream, RunEvent
from punctures.recorder.mcap_writer import (
    McapWriter,
    MessageBatch,
    encode_message,
    encode_messages,
)
from punctures.recorder.plans import PlannedEpisode
from punctures.recorder.realtime import NORMAL
from punctures.recorder.rig import RigDescription
from punctures.recorder.streams import (
    EpisodeStream,
    ForceSamples,
    PressureSamples,
    ValveEvents,
)
from punctures.timestamps import created_utc, epoch_ns

FLUSH_INTERVAL_S = 0.5  # "at least once a second", with margin for a late tick
TICK_S = 0.010
# The MPU-6050 FIFO holds 1024 bytes, 85 accel+gyro samples: at 1 kHz a host that reads
# later than 85 ms loses samples on real hardware. Real-time runs report their worst tick.
FIFO_MS_AT_1KHZ = 85.0


@dataclass(frozen=True)
class SessionInfo:
    """Facts about the session stored as the `punctures.session` metadata record."""

    campaign: str
    campaign_id: str
    plan_sha256: str
    plan_yaml: str
    session: int
    first_episode: int
    planned_episodes: int
    seed: int
    rig: str
    realtime: bool
    software_version: str
    rig_profile: str = ""  # the simulated rig's profile and its file's sha256 (else empty)
    rig_profile_sha256: str = ""
    created_utc: str = ""  # "": now (or SOURCE_DATE_EPOCH); a sweep fixes its own


@dataclass
class PaceStats:
    """How well real-time pacing kept up (the worst lateness of a 10 ms tick)."""

    ticks: int = 0
    max_late_ms: float = 0.0
    late_ticks: int = 0  # later than the IMU FIFO would hold on hardware
    scheduling: str = NORMAL  # the paced thread's (`realtime.Scheduling.policy`)


@dataclass
class Pacer:
    """Maps the rig clock onto the wall clock, fixed at the first message released."""

    stop_requested: Callable[[], bool] = lambda: False
    stats: PaceStats = field(default_factory=PaceStats)
    _wall0: float | None = None
    _rig0: int = 0

    def due(self, rig_ns: int) -> float:
        if self._wall0 is None:
            self._wall0, self._rig0 = time.monotonic(), rig_ns
        return self._wall0 + (rig_ns - self._rig0) * 1e-9


def episode_labels(ep: PlannedEpisode, rig_id: str, campaign: str) -> dict[str, Any]:
    """The episode labels (docs/recording-format.md), as EpisodeBoundary fields."""
    punctures = ep.condition.punctures
    return {
        "episode_id": ep.episode_id,
        "campaign": campaign,
        "protocol": ep.protocol.name,
        "chamber": ep.chamber,
        "state": ep.state,
        "puncture_diameter_mm": ep.diameter_mm,
        "failed_chambers": list(punctures),
        "failed_diameters_mm": list(punctures.values()),
        "contact": ep.condition.contact,
        "rig_id": rig_id,
        "repetition": ep.repetition,
        "block": ep.block,
        "block_name": ep.block_name,
        "protocol_json": json.dumps(ep.protocol.to_dict(), sort_keys=True),
        "condition_json": json.dumps(ep.condition.to_dict(), sort_keys=True),
    }


class SessionWriter:
    """One session's MCAP file: metadata first, then whole episodes (module docstring)."""

    def __init__(
        self,
        path: Path,
        info: SessionInfo,
        rig: RigDescription,
        *,
        with_pressure: bool,
        with_force: bool,
        with_holds: bool = False,
        metadata: Mapping[str, Mapping[str, str]] | None = None,
    ) -> None:
        """`with_holds` adds the closed-loop channels (`write_holds`); `metadata` adds
        Metadata records of the caller's own (name -> values) after the session's."""
        self.path = path
        self.info = info
        self.rig = rig
        self.episodes_written = 0
        self.imu_messages = 0
        self.holds_written = 0
        self.events_written = 0
        self.clock_offset_ns: int | None = None  # log time - rig time, set at the first chunk
        self.writer = McapWriter(path, library=f"{fmt.LIBRARY_PREFIX} {info.software_version}")
        w = self.writer
        schema = msg.schema_data(rig.n_chambers)
        self._layout_pressure = msg.pressure_layout(rig.n_chambers)

        def channel(topic: str, name: str, meta: dict[str, str]) -> int:
            sid = w.add_schema(name, "protobuf", schema)
            return w.add_channel(topic, sid, "protobuf", meta)

        imu = rig.imu
        self.ch_episodes = channel(
            fmt.TOPIC_EPISODES, f"{msg.PACKAGE}.EpisodeBoundary", {"role": "episode boundaries"}
        )
        self.ch_imu = channel(
            fmt.TOPIC_IMU,
            msg.IMU.full_name,
            {
                "sensor": "MPU-6050",
                "rate_hz": f"{imu.rate_hz:g}",
                "accel_full_scale_g": str(imu.accel_full_scale_g),
                "gyro_full_scale_dps": str(imu.gyro_full_scale_dps),
                "dlpf_hz": str(imu.dlpf_hz),
                "frame": "sensor",
                "units": "counts; accel_scale m/s^2 per count, gyro_scale rad/s per count",
            },
        )
        self.ch_valves = channel(fmt.TOPIC_VALVES, msg.VALVE.full_name, {"units": "events"})
        self.ch_pressure = (
            channel(
                fmt.TOPIC_PRESSURE,
                self._layout_pressure.full_name,
                {
                    "rate_hz": f"{rig.pressure_rate_hz:g}",
                    "chambers": str(rig.n_chambers),
                    "units": "counts; kPa gauge = (counts - offset_counts) * scale_kpa",
                },
            )
            if with_pressure and rig.has_pressure
            else None
        )
        self.ch_force = (
            channel(
                fmt.TOPIC_FORCE,
                msg.FORCE.full_name,
                {
                    "rate_hz": f"{rig.force_rate_hz:g}",
                    "units": "counts; N = (counts - offset_counts) * scale_n",
                },
            )
            if with_force and rig.has_force
            else None
        )
        self.ch_setpoints = (
            channel(
                fmt.TOPIC_SETPOINTS,
                f"{msg.PACKAGE}.PressureSetpoints",
                {"role": "closed-loop pressure targets, one per hold", "units": "kPa gauge"},
            )
            if with_holds
            else None
        )
        self.ch_events = (
            channel(fmt.TOPIC_EVENTS, f"{msg.PACKAGE}.RunEvent", {"role": "host events"})
            if with_holds
            else None
        )
        rig_json = json.dumps(rig.to_dict(), sort_keys=True)
        created = info.created_utc or created_utc()
        w.add_metadata(
            fmt.METADATA_SESSION,
            {
                "format_version": fmt.FORMAT_VERSION,
                "campaign": info.campaign,
                "campaign_id": info.campaign_id,
                "plan_sha256": info.plan_sha256,
                "session": str(info.session),
                "first_episode": str(info.first_episode),
                "planned_episodes": str(info.planned_episodes),
                "seed": str(info.seed),
                "rig": info.rig,
                "rig_profile": info.rig_profile,
                "rig_profile_sha256": info.rig_profile_sha256,
                "rig_id": rig.rig_id,
                "rig_kind": rig.kind,
                "rig_version": rig.version,
                "imu_rate_hz": f"{imu.rate_hz:g}",
                "imu_accel_full_scale_g": str(imu.accel_full_scale_g),
                "imu_gyro_full_scale_dps": str(imu.gyro_full_scale_dps),
                "imu_dlpf_hz": str(imu.dlpf_hz),
                "realtime": str(info.realtime).lower(),
                "software_version": info.software_version,
                "created_utc": created,
            },
        )
        w.add_metadata(fmt.METADATA_RIG, {"description_json": rig_json})
        for name, values in (metadata or {}).items():
            w.add_metadata(name, dict(values))
        # the attachments' creation time is the session's, so that it is fixed with it
        at = epoch_ns(created)
        self._created_ns = at
        w.add_attachment(
            fmt.ATTACHMENT_PLAN, "application/yaml", info.plan_yaml.encode(), create_time=at
        )
        w.add_attachment(fmt.ATTACHMENT_RIG, "application/json", rig_json.encode(), create_time=at)
        w.flush()

    # -- encoding -----------------------------------------------------------------------

    def _start_clock(self, first_rig_ns: int) -> int:
        """The log-time offset; the first call fixes it and writes `punctures.clock`."""
        if self.clock_offset_ns is None:
            offset = self._created_ns - int(first_rig_ns)
            self.writer.add_metadata(
                fmt.METADATA_CLOCK,
                {
                    fmt.CLOCK_OFFSET_KEY: str(offset),
                    "log_time": "UTC ns since 1970 (host clock at the session's start, "
                    "advanced by the rig clock)",
                    "rig_clock": "ns; rig time = log_time - log_time_offset_ns",
                },
            )
            self.clock_offset_ns = offset
        return self.clock_offset_ns

    def _wall(self, t_ns: np.ndarray) -> np.ndarray:
        """Rig times as log times (`_start_clock` first)."""
        return np.asarray(t_ns, dtype=np.int64) + (self.clock_offset_ns or 0)

    def _encode(
        self, stream: EpisodeStream, ep: PlannedEpisode
    ) -> tuple[bytes, np.ndarray, np.ndarray, np.ndarray, dict[str, int]]:
        labels = episode_labels(ep, self.rig.rig_id, self.info.campaign)
        labels.update(start_ns=stream.start_ns, end_ns=stream.end_ns)
        batch = MessageBatch()
        ce = self.ch_episodes
        start, end = (int(t) for t in self._wall(np.array([stream.start_ns, stream.end_ns])))
        batch.add(
            ce,
            np.array([start]),
            encode_message(
                ce,
                start,
                2 * ep.episode_id,
                msg.encode_boundary(boundary=msg.BEGIN, **labels),
            ),
        )
        imu = stream.imu
        n = len(imu)
        p = msg.IMU.empty(n)
        p["seq"] = imu.seq
        for i, axis in enumerate("xyz"):
            p[f"accel_{axis}"] = imu.accel_counts[:, i]
            p[f"gyro_{axis}"] = imu.gyro_counts[:, i]
        p["accel_scale"] = imu.accel_scale
        p["gyro_scale"] = imu.gyro_scale
        t = self._wall(imu.t_ns)
        batch.add(self.ch_imu, t, encode_messages(self.ch_imu, t, imu.seq, _bytes(p)))
        counts = {
            "imu_samples": n,
            "valve_events": self._add_valves(batch, stream.valves),
            "pressure_samples": self._add_pressure(batch, stream.pressure),
            "force_samples": self._add_force(batch, stream.force),
        }
        batch.add(
            ce,
            np.array([end]),
            encode_message(
                ce,
                end,
                2 * ep.episode_id + 1,
                msg.encode_boundary(boundary=msg.END, **labels, **counts, **_quality(stream)),
            ),
        )
        return (*batch.build(), counts)

    def _add_valves(self, batch: MessageBatch, v: ValveEvents) -> int:
        """Valve events, numbered from 0 within their episode or hold."""
        pv = msg.VALVE.empty(len(v))
        pv["chamber"] = v.chamber
        pv["valve"] = msg.valve_to_proto(v.valve)
        pv["open"] = v.is_open
        vseq = np.arange(len(v), dtype=np.uint32)
        t = self._wall(v.t_ns)
        batch.add(self.ch_valves, t, encode_messages(self.ch_valves, t, vseq, _bytes(pv)))
        return len(v)

    def _add_pressure(self, batch: MessageBatch, ps: PressureSamples | None) -> int:
        if ps is None or self.ch_pressure is None:
            return 0
        pp = self._layout_pressure.empty(len(ps))
        pp["seq"] = ps.seq
        pp["counts"] = ps.counts
        pp["scale_kpa"] = ps.scale_kpa
        pp["offset_counts"] = ps.offset_counts
        t = self._wall(ps.t_ns)
        batch.add(self.ch_pressure, t, encode_messages(self.ch_pressure, t, ps.seq, _bytes(pp)))
        return len(ps)

    def _add_force(self, batch: MessageBatch, fs: ForceSamples | None) -> int:
        if fs is None or self.ch_force is None:
            return 0
        pf = msg.FORCE.empty(len(fs))
        pf["seq"] = fs.seq
        pf["counts"] = fs.counts
        pf["scale_n"] = fs.scale_n
        pf["offset_counts"] = fs.offset_counts
        t = self._wall(fs.t_ns)
        batch.add(self.ch_force, t, encode_messages(self.ch_force, t, fs.seq, _bytes(pf)))
        return len(fs)

    # -- writing ------------------------------------------------------------------------

    def write_episode(
        self, stream: EpisodeStream, ep: PlannedEpisode, pacer: Pacer | None = None
    ) -> None:
        """Write one episode; with a pacer, release its messages at their rig time.

        If anything raises (a write error, a second Ctrl-C) the episode is cut from the
        file again, so the file keeps whole episodes only.
        """
        self._start_clock(stream.start_ns)  # kept if the episode is cut: it holds for the next
        records, times, bounds, channels, counts = self._encode(stream, ep)
        mark = self.writer.mark()
        try:
            if pacer is None:
                self.writer.write_chunk(records, times, channels, bounds[:-1])
            else:
                self._paced(records, times, bounds, channels, pacer)
        except BaseException:
            # if even that fails the file is still a valid prefix without this episode's END
            with contextlib.suppress(OSError):
                self.writer.rollback(mark)
            raise
        self.episodes_written += 1
        self.imu_messages += counts["imu_samples"]

    def write_holds(self, holds: Sequence[HoldStream], events: Sequence[RunEvent] = ()) -> None:
        """Closed-loop holds and the host's events among them, as one chunk in time order.

        Each hold is its `PressureSetpoints` at its start, then its pressure and force
        samples and valve switchings on the episode channels; each event a `RunEvent` at
        its time. Needs `with_holds`. Holds are not episodes: no boundary, no labels.
        """
        if self.ch_setpoints is None or self.ch_events is None:
            raise ValueError("write_holds needs a SessionWriter opened with with_holds=True")
        firsts = [h.start_ns for h in holds] + [e.t_ns for e in events]
        if not firsts:
            return
        self._start_clock(min(firsts))
        batch = MessageBatch()
        for i, h in enumerate(holds):
            seq = self.holds_written + i
            data = msg.encode_setpoints(h.start_ns, h.end_ns, h.targets_kpa)
            t = int(self._wall(np.array([h.start_ns]))[0])
            batch.add(
                self.ch_setpoints,
                np.array([t]),
                encode_message(self.ch_setpoints, t, seq, data),
            )
            self._add_pressure(batch, h.pressure)
            self._add_force(batch, h.force)
            self._add_valves(batch, h.valves)
        for i, e in enumerate(events):
            data = msg.encode_event(e.kind, e.text)
            t = int(self._wall(np.array([e.t_ns]))[0])
            batch.add(
                self.ch_events,
                np.array([t]),
                encode_message(self.ch_events, t, self.events_written + i, data),
            )
        records, times, bounds, channels = batch.build()
        self.writer.write_chunk(records, times, channels, bounds[:-1])
        self.holds_written += len(holds)
        self.events_written += len(events)

    def _paced(
        self,
        records: bytes,
        times: np.ndarray,
        bounds: np.ndarray,
        channels: np.ndarray,
        pacer: Pacer,
    ) -> None:
        n = len(times)
        done = 0  # records written
        released = 0
        last_flush = time.monotonic()
        while done < n:
            now = time.monotonic()
            if pacer.stop_requested():
                released = n  # finish the episode in flight at once (its data exists)
            else:
                # release what is due by now (a real rig delivers it over the serial link)
                while released < n and pacer.due(int(times[released])) <= now:
                    released += 1
            if released > done and (released == n or now - last_flush >= FLUSH_INTERVAL_S):
                self.writer.write_chunk(
                    records[bounds[done] : bounds[released]],
                    times[done:released],
                    channels[done:released],
                    bounds[done:released] - bounds[done],
                )
                done, last_flush = released, now
            if done < n:
                target = pacer.due(int(times[released])) if released < n else now
                wake = min(target, now + TICK_S)
                if wake > now:
                    time.sleep(wake - now)
                late_ms = (time.monotonic() - wake) * 1e3
                pacer.stats.ticks += 1
                pacer.stats.max_late_ms = max(pacer.stats.max_late_ms, late_ms)
                pacer.stats.late_ticks += late_ms > FIFO_MS_AT_1KHZ

    def close(self) -> None:
        self.writer.close()

    def abandon(self) -> None:
        self.writer.abandon()


def _quality(stream: EpisodeStream) -> dict[str, Any]:
    """The END boundary's `flagged` and `quality_json` (nothing when the rig noticed
    nothing, as on the simulated rig)."""
    q = stream.quality
    if not q:
        return {}
    return {
        "flagged": bool(q.get("flagged", False)),
        "quality_json": json.dumps(q, sort_keys=True),
    }


def _bytes(structured: np.ndarray) -> np.ndarray:
    # the row width is explicit: an empty channel (no sample in the window) is (0, size)
    return structured.view(np.uint8).reshape(len(structured), structured.dtype.itemsize)
