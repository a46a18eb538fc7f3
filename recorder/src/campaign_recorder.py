"""Writing episodes into a campaign folder: the recorder's one way to do it.

`punctures record` (`runner.record_campaign`) runs a plan on a rig through a
`CampaignRecorder`, and so does anything that runs episodes itself and wants them kept
as a campaign (the online diagnosis sweep, through `record_episodes`). The folder, its
plan and manifest (`campaign_dir`), the next session file, its metadata
(`session_info`) and the rules for a full disk are therefore the same for every campaign,
and `recordings check`, the datasets stage and the viewer read them all alike.

The steps, in the order a recording uses them: open the folder (`CampaignRecorder(...)`:
new, or resumed at its first missing episode), open the session file for the rig
(`open_session`), `write` each episode as the rig returns it, `close` (or `abandon` after
an error). `disk_error` turns a write error into the one-line error a user sees.
"""

from __future__ import annotations

import errno
from collections.abc import Iterable, Sequence
from pathlib import Path

from punctures import __version__
from punctures.recorder.campaign_dir import (
    PLAN_FILE,
    CampaignState,
    RecordingError,
    prepare,
    session_path,
)
from punctures.recorder.plans import Plan, PlannedEpisode
from punctures.recorder.rig import RigDescription
from punctures.recorder.session import Pacer, SessionInfo, SessionWriter
from punctures.recorder.streams import EpisodeStream


def session_info(
    plan: Plan,
    state: CampaignState,
    folder: Path,
    seed: int,
    rig_spec: str,
    realtime: bool,
    planned: int,
) -> SessionInfo:
    """The session-level facts of the next session file of a prepared campaign folder."""
    return SessionInfo(
        campaign=plan.name,
        campaign_id=state.identity.campaign_id,
        plan_sha256=state.identity.plan_sha256,
        plan_yaml=(folder / PLAN_FILE).read_text("utf-8"),
        session=state.next_session,
        first_episode=state.done,
        planned_episodes=planned,
        seed=seed,
        rig=rig_spec,
        realtime=realtime,
        software_version=__version__,
    )


class CampaignRecorder:
    """A campaign folder opened for recording one more session (module docstring)."""

    def __init__(
        self,
        folder: Path,
        plan: Plan,
        *,
        seed: int = 0,
        rig_spec: str = "sim",
        resume: bool = False,
        realtime: bool = False,
    ) -> None:
        """Create the folder (plan and manifest) or reopen it with `resume`; refuses a
        folder that holds something else (`campaign_dir.prepare`)."""
        self.folder, self.plan = folder, plan
        self.seed, self.rig_spec, self.realtime = seed, rig_spec, realtime
        self.state: CampaignState = prepare(folder, plan, seed, rig_spec, resume)
        self.episodes: list[PlannedEpisode] = plan.episodes()
        self.writer: SessionWriter | None = None

    # -- where the campaign stands --------------------------------------------------------

    @property
    def total(self) -> int:
        """Episodes the plan has."""
        return len(self.episodes)

    @property
    def done(self) -> int:
        """Episodes complete before this session (0..done-1)."""
        return self.state.done

    @property
    def complete(self) -> bool:
        return self.state.done == self.total

    @property
    def last_end_ns(self) -> int | None:
        """Rig clock at the end of the last complete episode (None: nothing recorded)."""
        return self.state.last_end_ns

    @property
    def path(self) -> Path:
        """The session file this recorder writes."""
        return session_path(self.folder, self.state.next_session)

    @property
    def episodes_written(self) -> int:
        return self.writer.episodes_written if self.writer else 0

    @property
    def imu_messages(self) -> int:
        return self.writer.imu_messages if self.writer else 0

    def todo(self, limit: int | None = None) -> list[PlannedEpisode]:
        """The episodes still to record, in plan order (at most `limit`)."""
        todo = self.episodes[self.state.done :]
        return todo if limit is None else todo[:limit]

    def discard_if_new(self) -> None:
        """Undo a new folder when its rig could not be opened (`CampaignState`)."""
        self.state.discard_if_new()

    # -- writing --------------------------------------------------------------------------

    def open_session(self, rig: RigDescription, episodes: Iterable[PlannedEpisode]) -> None:
        """Open the session file; pressure and force channels when `episodes` need them."""
        episodes = list(episodes)
        self.writer = SessionWriter(
            self.path,
            session_info(
                self.plan,
                self.state,
                self.folder,
                self.seed,
                self.rig_spec,
                self.realtime,
                self.total,
            ),
            rig,
            with_pressure=any(e.protocol.record_pressure for e in episodes),
            with_force=any(e.condition.contact for e in episodes),
        )

    def _session(self) -> SessionWriter:
        if self.writer is None:
            raise RuntimeError("CampaignRecorder: open_session first")
        return self.writer

    def write(
        self, stream: EpisodeStream, episode: PlannedEpisode, pacer: Pacer | None = None
    ) -> None:
        """Write one episode (whole, or not at all: `SessionWriter.write_episode`)."""
        self._session().write_episode(stream, episode, pacer)

    def close(self) -> None:
        self._session().close()

    def abandon(self) -> None:
        """Close without a summary after an error: the file stays a valid prefix."""
        if self.writer is not None:
            self.writer.abandon()

    def disk_error(self, err: OSError) -> RecordingError:
        """The user's one line for a write error: what happened, what is kept, what to do."""
        what = "the disk is full" if err.errno == errno.ENOSPC else f"cannot write ({err.strerror})"
        return RecordingError(
            f"{self.path}: {what}; the {self.state.done + self.episodes_written} complete "
            "episodes are kept, free space or fix the folder and run the same command with "
            "--resume"
        )


def record_episodes(
    folder: Path,
    plan: Plan,
    streams: Sequence[EpisodeStream],
    rig: RigDescription,
    *,
    seed: int = 0,
    rig_spec: str = "sim",
) -> Path:
    """Write episodes a rig has already run, the plan's episodes in order, as a new
    one-session campaign in `folder`; returns the session file.

    For applications that drive the rig themselves (the diagnosis sweep): the result is
    the folder `punctures record` would have written for the same plan and streams.
    """
    recorder = CampaignRecorder(folder, plan, seed=seed, rig_spec=rig_spec)
    recorder.open_session(rig, recorder.episodes)
    try:
        for episode, stream in zip(recorder.episodes, streams, strict=True):
            recorder.write(stream, episode)
    except BaseException:
        recorder.abandon()
        raise
    recorder.close()
    return recorder.path
