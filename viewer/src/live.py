"""A campaign streamed to a rerun viewer while it records (`record --view`, `diagnose --view`).

The recorder hands each episode over once it is on disk (`runner.WrittenEpisode`); this
module shows it with the same entity paths, columns and layout as `punctures view` of the
finished recording (`columns.log_episode`, `blueprint.build_blueprint`), the layout sent
again whenever a new episode changes it (a new chamber, the first punctured episode).

Recording never waits on the viewer: `LiveView.offer` puts the episode on a bounded queue
and returns at once; one thread drains it into rerun. When the viewer falls behind and
the queue is full, the episode is left out of the live view (counted in `dropped`), never
out of the file: `punctures view` of the folder shows everything afterwards.
"""

from __future__ import annotations

import contextlib
import os
import queue
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import rerun as rr

from punctures.errors import InvalidInput
from punctures.recorder.kinds import Valve
from punctures.viewer.blueprint import OVERLAY_PER_CLASS, build_blueprint, first_look
from punctures.viewer.columns import log_episode
from punctures.viewer.model import Episode, ViewData

if TYPE_CHECKING:
    from punctures.recorder.runner import WrittenEpisode

# Episodes waiting for the viewer (about 0.1 MB each); beyond it the live view drops them.
# A real rig returns an episode every few seconds, which the viewer keeps up with; the
# simulated rig records faster than rerun takes episodes in, so the queue is deep.
LIVE_QUEUE = 256
LAYOUT_EVERY_S = 1.0  # while episodes queue up, the layout is sent again at most this often
CLOSE_WAIT_S = 30.0  # at the end, how long the queued episodes may take to reach the viewer


def episode_of(written: WrittenEpisode) -> Episode:
    """The viewer's episode of one just written, as `read_mcap` reads it back from the
    file: the same key (`campaign/session stem/episode id`), SI values and labels."""
    s, lab = written.stream, written.labels
    ep = Episode(
        key=f"{lab['campaign']}/{written.session.stem}/{lab['episode_id']}",
        chamber=int(lab["chamber"]),
        label=str(lab["state"]),
        diameter_mm=float(lab["puncture_diameter_mm"]),
        contact=bool(lab["contact"]),
        protocol=str(lab["protocol"]),
        start_ns=int(s.start_ns),
        imu_t_ns=np.asarray(s.imu.t_ns, np.int64),
        accel=np.ascontiguousarray(s.imu.accel_si),
        gyro=np.ascontiguousarray(s.imu.gyro_si),
        valve_t_ns=np.asarray(s.valves.t_ns, np.int64),
        valve_chamber=s.valves.chamber.astype(int),
        valve_kind=np.array([Valve(int(v)).label for v in s.valves.valve], dtype=object),
        valve_open=s.valves.is_open.astype(bool),
        labels={**lab, "session": written.session.name},
    )
    if s.pressure is not None and len(s.pressure):
        ep.pressure_t_ns, ep.pressure_kpa = np.asarray(s.pressure.t_ns, np.int64), s.pressure.kpa
    if s.force is not None and len(s.force):
        ep.force_t_ns, ep.force_n = np.asarray(s.force.t_ns, np.int64), s.force.newton
    return ep


@dataclass
class LiveStats:
    """What reached the viewer: `offered` = `shown` + `dropped` once closed."""

    offered: int = 0
    shown: int = 0
    dropped: int = 0

    def to_dict(self) -> dict[str, int]:
        return {"offered": self.offered, "shown": self.shown, "dropped": self.dropped}


_STOP = object()


class LiveView:
    """Episodes into `rec` from a thread, offered without waiting (module docstring).

    `log` is what shows one episode (default `columns.log_episode`); the layout follows
    the episodes shown. Use as the recorder's observer: `record_campaign(...,
    observer=live.offer)`, then `close()`."""

    def __init__(
        self,
        rec: rr.RecordingStream,
        title: str,
        per_class: int = OVERLAY_PER_CLASS,
        capacity: int = LIVE_QUEUE,
        log: Callable[[rr.RecordingStream, Episode], None] = log_episode,
    ) -> None:
        if capacity < 1:
            raise InvalidInput("live view", f"queue capacity {capacity} is not positive")
        self.rec, self.title, self.per_class, self._log = rec, title, per_class, log
        self.stats = LiveStats()
        self._count = threading.Lock()  # both threads count into `stats`
        self._queue: queue.Queue[object] = queue.Queue(maxsize=capacity)
        self._shown: list[Episode] = []
        self._layout: tuple[object, ...] = ()
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._drain, name="live-view", daemon=True)
        self._thread.start()

    def offer(self, written: WrittenEpisode) -> bool:
        """Queue the episode for the viewer; False (and counted) when the queue is full
        or the viewer failed: recording goes on either way."""
        with self._count:
            self.stats.offered += 1
        if self._error is None:
            try:
                self._queue.put_nowait(written)
                return True
            except queue.Full:
                pass
        self._dropped()
        return False

    def _dropped(self, n: int = 1) -> None:
        with self._count:
            self.stats.dropped += n

    def close(self, wait_s: float = CLOSE_WAIT_S) -> LiveStats:
        """Let the queued episodes reach the viewer (at most `wait_s`), then flush; what
        did not make it in time counts as dropped."""
        with contextlib.suppress(queue.Full):
            self._queue.put(_STOP, timeout=wait_s)
        self._thread.join(wait_s)
        with self._count:
            if self._thread.is_alive():  # still stuck on the viewer: give up on the rest
                self.stats.dropped = self.stats.offered - self.stats.shown
            else:
                self.stats.dropped += self._left_in_queue()
        self.rec.flush()
        return self.stats

    @property
    def error(self) -> BaseException | None:
        """What stopped the live view (the viewer went away), if anything did."""
        return self._error

    def _left_in_queue(self) -> int:
        left = 0
        while True:
            try:
                item = self._queue.get_nowait()
            except queue.Empty:
                return left
            left += item is not _STOP

    def _drain(self) -> None:
        last_layout = 0.0
        while True:
            item = self._queue.get()
            if item is _STOP:
                if self._error is None and self._shown:
                    self._update_layout()
                return
            if self._error is not None:
                self._dropped()
                continue
            try:
                ep = episode_of(item)  # type: ignore[arg-type]
                self._log(self.rec, ep)
                self._shown.append(ep)
                if self._queue.empty() or time.monotonic() - last_layout > LAYOUT_EVERY_S:
                    self._update_layout()
                    last_layout = time.monotonic()
                with self._count:
                    self.stats.shown += 1
            except Exception as err:  # a viewer that went away ends the live view only
                self._error = err
                self._dropped()

    def _update_layout(self) -> None:
        """Send the layout again when the episodes shown change it."""
        view = ViewData("recording", self.title, self._shown)
        layout = _layout_key(view, self.per_class)
        if layout != self._layout:
            self._layout = layout
            self.rec.send_blueprint(build_blueprint(view, self.per_class))


def _layout_key(view: ViewData, per_class: int) -> tuple[object, ...]:
    """What `build_blueprint` depends on: the first-look episodes and, per chamber, the
    episodes of each class it overlays."""
    picks = tuple(e.key for e in first_look(view.episodes, None))
    per_chamber: dict[int, list[list[str]]] = {}
    for e in view.episodes:
        classes = per_chamber.setdefault(e.chamber, [[], []])
        chosen = classes[int(e.is_punctured)]
        if len(chosen) < per_class:
            chosen.append(e.key)
    return picks, tuple(sorted((c, tuple(map(tuple, v))) for c, v in per_chamber.items()))


@dataclass(frozen=True)
class LiveTarget:
    """Where a live view goes: a native viewer spawned here, an `.rrd` file written as
    the campaign records (open it later, or `rerun FILE.rrd` follows it), or a viewer
    already running at a `rerun+http://HOST:PORT/proxy` address."""

    spawn: bool = False
    path: Path | None = None
    url: str | None = None

    @staticmethod
    def from_options(
        view: bool, view_to: str | None, option: str = "--view-to"
    ) -> LiveTarget | None:
        if view and view_to:
            raise InvalidInput("--view", f"give --view or {option}, not both")
        if view:
            return LiveTarget(spawn=True)
        if not view_to:
            return None
        if view_to.startswith(("rerun://", "rerun+http://", "rerun+https://")):
            return LiveTarget(url=view_to)
        path = Path(view_to)
        if path.suffix != ".rrd":
            raise InvalidInput(
                option, f"{view_to} is neither FILE.rrd nor a rerun+http://HOST:PORT/proxy address"
            )
        if not path.parent.is_dir():
            raise InvalidInput(option, f"folder {path.parent} does not exist")
        return LiveTarget(path=path)


def open_live(target: LiveTarget, title: str, per_class: int = OVERLAY_PER_CLASS) -> LiveView:
    """A live view of the campaign `title` at `target`, its recording stream connected."""
    from punctures.viewer.view import APPLICATION_ID, spawn_viewer

    os.environ.setdefault("TELEMETRY_ENABLED", "false")
    rec = rr.RecordingStream(APPLICATION_ID, send_properties=True)
    rec.send_recording_name(f"punctures record {title} (live)")
    # no layout yet: it needs an episode, and follows them as they come (`LiveView`)
    if target.path is not None:
        rec.save(target.path)
    elif target.url is not None:
        try:
            rec.connect_grpc(target.url)
        except Exception as err:
            raise InvalidInput(
                "--view-to", f"cannot reach the viewer at {target.url} ({err})"
            ) from None
    else:
        spawn_viewer(rec, None, "--view")
    return LiveView(rec, title, per_class)
