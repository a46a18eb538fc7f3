"""Running a campaign plan on a rig into a campaign folder (`punctures record`).

Block by block: on a rig that needs an operator the block's prompt is shown and the
recorder waits for Enter; on the simulated rig the condition is applied at once. Each
episode is written as soon as the rig returns it, through the recorder's one way of
writing a campaign (`campaign_recorder.CampaignRecorder`).

Ctrl-C: the first finishes the episode in flight (the simulator has its data already)
and closes the file properly; a second discards the episode in flight and closes.
A write error (full disk) keeps every whole episode and ends with one error line. After
any error the session file is closed with its summary when the disk allows, and the
campaign folder's writer lock is held from the start to the end (`campaign_dir`).
"""

from __future__ import annotations

import contextlib
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from punctures.errors import InvalidInput
from punctures.progress import Progress, ProgressLike, Task, as_progress
from punctures.recorder.campaign_recorder import CampaignRecorder
from punctures.recorder.plans import Plan, PlannedEpisode
from punctures.recorder.realtime import realtime_section
from punctures.recorder.rig import EpisodeRequest, Rig
from punctures.recorder.rigs import campaign_rig, is_simulated, open_rig, rig_chambers
from punctures.recorder.session import Pacer, PaceStats

if TYPE_CHECKING:
    from punctures.recorder.streams import EpisodeStream


@dataclass(frozen=True)
class WrittenEpisode:
    """An episode just written: its data, the labels it has in the file, and the file."""

    stream: EpisodeStream
    labels: dict[str, Any]
    session: Path


# Called with each episode once it is on disk (`record --view`); it must return at once.
EpisodeObserver = Callable[[WrittenEpisode], object]


@dataclass
class RecordResult:
    folder: Path
    session_file: Path | None
    planned: int
    done_before: int
    recorded: int
    interrupted: bool
    imu_messages: int
    elapsed_s: float
    pace: PaceStats | None = None
    complete: bool = field(init=False)

    def __post_init__(self) -> None:
        self.complete = self.done_before + self.recorded == self.planned


class StopFlag:
    """SIGINT handling: first press asks to stop after the episode in flight, second
    raises KeyboardInterrupt (the episode in flight is discarded)."""

    def __init__(self) -> None:
        self.requested = False
        self._old: object = None

    def _handler(self, signum: int, frame: object) -> None:
        if self.requested:
            raise KeyboardInterrupt
        self.requested = True
        sys.stderr.write("\nstopping after the episode in flight (Ctrl-C again to discard it)\n")

    def __enter__(self) -> StopFlag:
        if threading.current_thread() is threading.main_thread():
            self._old = signal.signal(signal.SIGINT, self._handler)
        return self

    def __exit__(self, *exc: object) -> None:
        if self._old is not None:
            signal.signal(signal.SIGINT, self._old)  # type: ignore[arg-type]


def record_campaign(
    plan: Plan,
    out: Path,
    *,
    rig_spec: str = "sim",
    seed: int = 0,
    resume: bool = False,
    realtime: bool = False,
    progress: ProgressLike = None,
    confirm: Callable[[str], None] | None = None,
    limit: int | None = None,
    created_utc: str = "",
    priority: bool = True,
    observer: EpisodeObserver | None = None,
) -> RecordResult:
    """Record `plan` into `out` (created, or resumed with `resume`). See module docstring.

    `limit` stops after that many episodes (tests and benchmarks); `confirm` waits for the
    operator on rigs that need one (default: `ask_operator`, Enter on stdin); `created_utc` is the session's
    creation time ("": now, or SOURCE_DATE_EPOCH; a sweep gives its own). In real time
    the paced loop asks for real-time scheduling (`realtime.realtime_section`) unless
    `priority` is False (the benchmark's baseline). `progress` shows episodes done,
    rate and time left (`punctures.progress`), stopped while an operator prompt waits;
    `observer` sees each episode once it is written (it must return at once).
    """
    if not is_simulated(rig_spec) and plan.simulator_only():
        raise InvalidInput(
            "PLAN",
            f"{', '.join(plan.simulator_only())}: only the simulated rig can apply this; "
            "record the plan with --rig sim or remove the option",
        )
    shown = as_progress(progress)
    # A serial rig is opened first: the campaign is known by the board it reports
    # (`rigs.campaign_rig`), not by its port; the simulated rig starts where it stands.
    device = None if is_simulated(rig_spec) else open_rig(rig_spec, seed=seed)
    with contextlib.ExitStack() as stack:
        if device is not None:
            stack.callback(device.close)
        plan.check_actuator(rig_chambers(rig_spec, device), repr(rig_spec))
        campaign = stack.enter_context(
            CampaignRecorder(
                out,
                plan,
                seed=seed,
                rig_spec=campaign_rig(rig_spec, device.describe() if device else None),
                resume=resume,
                realtime=realtime,
                created_utc=created_utc,
            )
        )
        t0 = time.monotonic()
        if campaign.complete:
            return _already_complete(plan, out, campaign.total, shown)
        todo = campaign.todo(limit)
        rig = device or _open_rig(campaign, rig_spec, seed, realtime)
        _open_session(campaign, rig, todo)
        bar = shown.task("recorded", campaign.total, "episodes", done=campaign.done)
        stop = StopFlag()
        pacer = Pacer(stop_requested=lambda: stop.requested) if realtime else None
        with _paced_section(pacer, priority, shown):
            interrupted = _record_blocks(
                _Run(plan, campaign, rig, stop, pacer, bar, shown, confirm, observer), todo
            )
        _close_session(campaign)
        bar.update(campaign.done + campaign.episodes_written)
        bar.close()
        return RecordResult(
            out,
            campaign.path,
            campaign.total,
            campaign.done,
            campaign.episodes_written,
            interrupted,
            campaign.imu_messages,
            time.monotonic() - t0,
            pacer.stats if pacer else None,
        )


@contextlib.contextmanager
def _paced_section(pacer: Pacer | None, priority: bool, progress: Progress) -> Iterator[None]:
    """Real time: the block loop at real-time priority where permitted (one warning
    line where not), with the collector kept off what exists already."""
    if pacer is None:
        yield
        return
    with realtime_section(priority=priority) as scheduling:
        pacer.stats.scheduling = scheduling.policy
        if scheduling.warning():
            progress.say(scheduling.warning())
        yield


def _already_complete(plan: Plan, out: Path, total: int, progress: Progress) -> RecordResult:
    progress.say(f"campaign {plan.name} in {out} is already complete ({total} episodes)")
    return RecordResult(out, None, total, total, 0, False, 0, 0.0)


def _open_rig(campaign: CampaignRecorder, rig_spec: str, seed: int, realtime: bool) -> Rig:
    """The rig, started where the campaign stands; a new folder is undone if it fails."""
    try:
        return open_rig(
            rig_spec,
            seed=seed,
            first_episode=campaign.done,
            last_end_ns=campaign.last_end_ns,
            realtime=realtime,
        )
    except BaseException:
        campaign.discard_if_new()
        raise


def _open_session(campaign: CampaignRecorder, rig: Rig, todo: list[PlannedEpisode]) -> None:
    try:
        campaign.open_session(rig.describe(), todo)
    except OSError as err:
        rig.close()
        raise campaign.disk_error(err) from None


@dataclass
class _Run:
    """What the block loop works with."""

    plan: Plan
    campaign: CampaignRecorder
    rig: Rig
    stop: StopFlag
    pacer: Pacer | None
    bar: Task
    progress: Progress
    confirm: Callable[[str], None] | None
    observer: EpisodeObserver | None = None


def _record_blocks(run: _Run, todo: list[PlannedEpisode]) -> bool:
    """Block by block until done or stopped; True when interrupted (Ctrl-C). A write
    error keeps the whole episodes and becomes the user's one error line."""
    campaign, stop = run.campaign, run.stop
    try:
        with stop, run.rig:
            i = 0
            while i < len(todo) and not stop.requested:
                block = todo[i].block
                group = [e for e in todo[i:] if e.block == block]
                _announce(run.plan, block, run.rig, run.progress, run.confirm)
                _record_group(run, group)
                i += len(group) if not stop.requested else 0
            return stop.requested
    except KeyboardInterrupt:
        return True
    except OSError as err:
        campaign.close_after_error()
        raise campaign.disk_error(err) from None
    except BaseException:
        campaign.close_after_error()  # a rig error: the file still ends with its summary
        raise


def _record_group(run: _Run, group: list[PlannedEpisode]) -> None:
    """One block's episodes: the rig runs them, each is written as soon as it returns."""
    requests = [EpisodeRequest(e.protocol, e.chamber, e.condition) for e in group]
    for ep, stream in zip(group, run.rig.run_many(requests), strict=False):
        run.campaign.write(stream, ep, run.pacer)
        if run.observer is not None:
            labels = run.campaign.labels_of(stream, ep)
            run.observer(WrittenEpisode(stream, labels, run.campaign.path))
        run.bar.update(run.campaign.done + run.campaign.episodes_written)
        if run.stop.requested:
            break


def _close_session(campaign: CampaignRecorder) -> None:
    try:
        campaign.close()
    except OSError as err:
        campaign.abandon()
        raise campaign.disk_error(err) from None


def ask_operator(text: str) -> None:
    """Show `text` on stderr and wait for Enter: stdout is the command's result (`--json`).
    Standard input closed: EOFError."""
    sys.stderr.write(text + " ")
    sys.stderr.flush()
    answered = sys.stdin.readline()
    if not sys.stdin.isatty():  # no echoed Enter ends the prompt's line in a log
        sys.stderr.write("\n")
    if not answered:
        raise EOFError


def _announce(
    plan: Plan, block: int, rig: Rig, progress: Progress, confirm: Callable[[str], None] | None
) -> None:
    """Show the block's operator prompt; wait for the operator only on a real rig, with
    the progress bar stopped while the prompt waits (the two never share a line)."""
    b = plan.blocks[block]
    head = f"block {block + 1}/{len(plan.blocks)} '{b.name}': {b.prompt}"
    if rig.needs_operator:
        try:
            with progress.paused():
                (confirm or ask_operator)(head)
        except EOFError:
            raise InvalidInput(
                "operator",
                f"no answer to {b.name!r}: standard input closed while waiting for the operator; "
                "run the recording in a terminal, then resume it with --resume",
            ) from None
    else:
        progress.say(f"{head} [simulated rig: condition applied, not waiting]")
