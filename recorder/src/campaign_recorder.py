"""Writing episodes into a campaign folder: the recorder's one way to do it.

`punctures record` (`runner.record_campaign`) runs a plan on a rig through a
`CampaignRecorder`, and so does anything that runs episodes itself and wants them kept
as a campaign (the online diagnosis sweep, through `record_episodes`). A recording
written in one go from data already at hand (a recovery run, imported CSV files) goes
through `write_session`. The session facts and the manifest come from one place
(`SessionFacts`), the folder and its resume rules from `campaign_dir`, so every session
file carries the same metadata and `recordings check`, the datasets stage and the
viewer read them all alike.

The steps, in the order a recording uses them: open the folder (`with
CampaignRecorder(...)`: new, or resumed at its first missing episode; the folder's writer
lock is held until the `with` ends), open the session file for the rig (`open_session`),
`write` each episode as the rig returns it, `close` (or `close_after_error`, which still
ends the file with its summary when it can). `disk_error` turns a write error into the
one-line error a user sees.
"""

from __future__ import annotations

import contextlib
import errno
from collections.abc import Iterable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from punctures import __version__
from punctures.recorder.campaign_dir import (
    MANIFEST,
    PLAN_FILE,
    CampaignState,
    Identity,
    RecordingError,
    prepare,
    remove_if_empty,
    session_path,
)
from punctures.recorder.plans import Plan, PlannedEpisode
from punctures.recorder.rig import RigDescription
from punctures.recorder.session import Pacer, SessionInfo, SessionWriter, episode_labels
from punctures.recorder.streams import EpisodeStream
from punctures.yamlio import dump_yaml


@dataclass(frozen=True)
class SessionFacts:
    """What a session file is a recording of: the campaign's identity (`campaign.yaml`),
    the plan text (`plan.yaml`), the campaign name the episodes carry and the campaign id.

    Every writer of session files builds its `SessionInfo` and manifest from these, so a
    recorded campaign, a diagnosis sweep, a recovery run and imported CSV data carry the
    same session facts. The id is the identity's (plan sha, seed, rig) unless the data
    say otherwise: imported files are identified by their content (`csv_import`).
    """

    identity: Identity
    plan_yaml: str
    name: str = ""  # the episodes' `campaign` label; default: the identity's plan name
    content_id: str = ""  # a campaign id given by the data; default: the identity's

    @property
    def campaign_id(self) -> str:
        return self.content_id or self.identity.campaign_id

    def info(
        self,
        session: int = 1,
        first_episode: int = 0,
        realtime: bool = False,
        created_utc: str = "",
    ) -> SessionInfo:
        """The `punctures.session` metadata of session number `session` (`created_utc`:
        "" for now, see `SessionInfo`)."""
        ident = self.identity
        return SessionInfo(
            campaign=self.name or ident.plan,
            campaign_id=self.campaign_id,
            plan_sha256=ident.plan_sha256,
            plan_yaml=self.plan_yaml,
            session=session,
            first_episode=first_episode,
            planned_episodes=ident.episodes,
            seed=ident.seed,
            rig=ident.rig,
            realtime=realtime,
            software_version=__version__,
            rig_profile=ident.profile,
            rig_profile_sha256=ident.profile_sha256,
            created_utc=created_utc,
        )

    def manifest(self) -> dict[str, Any]:
        """The `campaign.yaml` content: `Identity.to_dict`, with this campaign id."""
        return self.identity.to_dict() | {"campaign_id": self.campaign_id}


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
        created_utc: str = "",
    ) -> None:
        """Create the folder (plan and manifest) or reopen it with `resume`; refuses a
        folder that holds something else (`campaign_dir.prepare`). `created_utc` is the
        session's creation time ("": now, or SOURCE_DATE_EPOCH)."""
        self.folder, self.plan = folder, plan
        self.seed, self.rig_spec, self.realtime = seed, rig_spec, realtime
        self.created_utc = created_utc
        self._lock = contextlib.ExitStack()
        self._remove_folder = False
        new_folder = not folder.exists()
        try:
            self.state: CampaignState = prepare(folder, plan, seed, rig_spec, resume, self._lock)
        except BaseException:
            self._lock.close()
            if new_folder:
                remove_if_empty(folder)
            raise
        self.episodes: list[PlannedEpisode] = plan.episodes()
        self.writer: SessionWriter | None = None

    def __enter__(self) -> CampaignRecorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.release()

    def release(self) -> None:
        """Let go of the folder's writer lock (a session still open is closed after an
        error first); a new folder a failed start undid goes with it."""
        if self.writer is not None and not self.writer.writer.closed:
            self.close_after_error()
        self._lock.close()
        if self._remove_folder:
            remove_if_empty(self.folder)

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
        """Undo a new folder when its rig could not be opened (`CampaignState`); the
        folder itself goes when the lock is released."""
        self._remove_folder = self.state.discard_if_new()

    # -- writing --------------------------------------------------------------------------

    def open_session(self, rig: RigDescription, episodes: Iterable[PlannedEpisode]) -> None:
        """Open the session file; pressure and force channels when `episodes` need them."""
        episodes = list(episodes)
        self.writer = SessionWriter(
            self.path,
            SessionFacts(self.state.identity, (self.folder / PLAN_FILE).read_text("utf-8")).info(
                self.state.next_session, self.state.done, self.realtime, self.created_utc
            ),
            rig,
            with_pressure=any(e.protocol.record_pressure for e in episodes),
            with_force=any(e.condition.contact for e in episodes),
        )

    def labels_of(self, stream: EpisodeStream, episode: PlannedEpisode) -> dict[str, Any]:
        """The labels `write` gives the episode in the file (its boundary's fields, the
        rig clock span and the rig kind), for a live view of what was written."""
        w = self._session()
        labels = episode_labels(episode, w.rig.rig_id, w.info.campaign)
        labels.update(start_ns=stream.start_ns, end_ns=stream.end_ns, rig_kind=w.rig.kind)
        return labels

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

    def close_after_error(self) -> None:
        """End the file after an error (the rig failed, a write failed, the user pressed
        Ctrl-C twice): the episode in flight is already cut from it (`write`), so the
        summary and footer go on the whole episodes, and every MCAP reader opens the file
        as one that was closed; when even that cannot be written (the disk is full), the
        file stays a valid prefix without them."""
        if self.writer is None:
            return
        try:
            self.writer.close()
        except OSError:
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
    from punctures.recorder.rigs import campaign_rig

    spec = campaign_rig(rig_spec, rig)
    with CampaignRecorder(folder, plan, seed=seed, rig_spec=spec) as recorder:
        recorder.open_session(rig, recorder.episodes)
        try:
            for episode, stream in zip(recorder.episodes, streams, strict=True):
                recorder.write(stream, episode)
        except BaseException:
            recorder.close_after_error()
            raise
        recorder.close()
        return recorder.path


@contextmanager
def write_session(
    path: Path,
    facts: SessionFacts,
    rig: RigDescription,
    *,
    with_pressure: bool,
    with_force: bool,
    with_holds: bool = False,
    metadata: Mapping[str, Mapping[str, str]] | None = None,
    manifest: bool = False,
) -> Iterator[SessionWriter]:
    """One whole session file of `facts`, written in one go by the caller through the
    `SessionWriter` this yields (episodes; holds and events with `with_holds`).

    For recordings made outside `punctures record`: a recovery run (`recovery.mcap`,
    `manifest=False`: its folder holds the sweeps' campaigns) and imported CSV data (a
    campaign folder: `manifest` writes `plan.yaml` and `campaign.yaml` beside the file
    once it is closed). After an error the file still gets its summary on what was
    written, or, when even that cannot be written, stays a valid prefix.
    """
    writer = SessionWriter(
        path,
        facts.info(),
        rig,
        with_pressure=with_pressure,
        with_force=with_force,
        with_holds=with_holds,
        metadata=metadata,
    )
    try:
        yield writer
    except BaseException:
        with contextlib.suppress(OSError):
            writer.close()  # summary and footer on what is whole (`close_after_error`)
        writer.abandon()
        raise
    writer.close()
    if manifest:
        (path.parent / PLAN_FILE).write_text(facts.plan_yaml, encoding="utf-8")
        (path.parent / MANIFEST).write_text(dump_yaml(facts.manifest()), encoding="utf-8")
