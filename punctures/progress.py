"""Progress of long commands: status lines and counted tasks (total, rate, time left).

One way for every command: on a terminal a `rich` bar per task on stderr, with status
lines printed above the bars; off a terminal (CI, pipes, logs) plain lines, a task's
line at most every few seconds and once at its end, so logs stay readable and stdout
(`--json`) is never touched. A prompt that waits for the operator runs inside
`Progress.paused()`: the bars are stopped while it waits, so the two never share a line.

Library functions take `progress` as a `Progress`, a `say(text)` callable, a text
stream or None, and turn it into a `Progress` with `as_progress`; only the command line
opens a terminal one (`open_progress`).
"""

from __future__ import annotations

import contextlib
import enum
import os
import sys
import threading
import time
from collections.abc import Callable, Iterator
from typing import IO, TYPE_CHECKING

from punctures.errors import InvalidInput, excerpt

if TYPE_CHECKING:
    from rich.progress import Progress as RichProgress

PLAIN_INTERVAL_S = 5.0  # at most one line per task this often, off a terminal
ENV = "PUNCTURES_PROGRESS"  # bar, plain or off: overrides the terminal test


class Mode(enum.Enum):
    """How progress is shown."""

    AUTO = "auto"  # a bar on a terminal, plain lines elsewhere
    BAR = "bar"
    PLAIN = "plain"
    OFF = "off"


class Task:
    """One counted piece of work; `advance` or `update` it, `close` it at the end."""

    def __init__(self, owner: Progress, what: str, total: int | None, unit: str, done: int):
        self.owner, self.what, self.total, self.unit = owner, what, total, unit
        self.done = self.start = done
        self.t0 = time.monotonic()
        self.closed = False

    def advance(self, n: int = 1) -> None:
        self.update(self.done + n)

    def update(self, done: int, total: int | None = None) -> None:
        self.done = done
        if total is not None:
            self.total = total
        self.owner._show(self)

    def close(self) -> None:
        if not self.closed:
            self.closed = True
            self.owner._finish(self)

    def rate(self) -> float:
        """Items per second since the task started (from where it started: a resumed
        campaign's earlier episodes are not counted)."""
        elapsed = time.monotonic() - self.t0
        return (self.done - self.start) / elapsed if elapsed > 0 else 0.0

    def line(self) -> str:
        """`what done/total unit, rate unit/s, N s left`: the plain form."""
        rate = self.rate()
        text = f"{self.what} {self.done}"
        text += f"/{self.total} {self.unit}" if self.total is not None else f" {self.unit}"
        text += f", {rate:.1f} {self.unit}/s"
        if self.total is not None and self.done < self.total:
            left = (self.total - self.done) / rate if rate > 0 else None
            text += f", {left:,.0f} s left" if left is not None else ", time left unknown"
        return text

    def __enter__(self) -> Task:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class Progress:
    """Plain progress through `say` (nothing when None): status lines as given, each
    task's line at most every `interval` seconds and when it closes."""

    def __init__(
        self, say: Callable[[str], None] | None = None, interval: float = PLAIN_INTERVAL_S
    ):
        self._say = say
        self.interval = interval
        self._last: dict[int, float] = {}

    def say(self, text: str) -> None:
        if self._say is not None:
            self._say(text)

    __call__ = say  # a Progress goes where a `say(text)` callable is expected

    def task(self, what: str, total: int | None = None, unit: str = "", done: int = 0) -> Task:
        return Task(self, what, total, unit, done)

    @contextlib.contextmanager
    def paused(self) -> Iterator[None]:
        """While a prompt waits for the operator (plain lines need no pause)."""
        yield

    def close(self) -> None:
        """End the display (the plain form has nothing to end)."""

    def _show(self, task: Task) -> None:
        now = time.monotonic()
        if now - self._last.get(id(task), task.t0) >= self.interval:
            self._last[id(task)] = now
            self.say(task.line())

    def _finish(self, task: Task) -> None:
        self._last.pop(id(task), None)
        self.say(task.line())

    def __enter__(self) -> Progress:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class BarProgress(Progress):
    """`rich` bars on `stream` (a terminal): description, bar, done/total, rate, time
    left, elapsed; status lines above them. Stopped while a prompt waits."""

    def __init__(self, stream: IO[str], *, force_terminal: bool | None = None):
        from rich.console import Console
        from rich.progress import (
            BarColumn,
            MofNCompleteColumn,
            TextColumn,
            TimeElapsedColumn,
            TimeRemainingColumn,
        )
        from rich.progress import Progress as RichProgress

        super().__init__(None)
        self.console = Console(file=stream, force_terminal=force_terminal, highlight=False)
        self.bars: RichProgress = RichProgress(
            TextColumn("{task.description}"),
            BarColumn(),
            MofNCompleteColumn(),
            TextColumn("{task.fields[unit]}"),
            TextColumn("{task.fields[rate]}"),
            TimeRemainingColumn(),
            TimeElapsedColumn(),
            console=self.console,
            redirect_stdout=False,  # stdout is the command's result (`--json`)
            redirect_stderr=True,  # stray stderr lines land above the bars
        )
        self._ids: dict[int, object] = {}
        self._lock = threading.Lock()
        self._running = 0  # paused() nests
        self.bars.start()

    def say(self, text: str) -> None:
        self.console.print(text, markup=False, highlight=False)

    __call__ = say

    def task(self, what: str, total: int | None = None, unit: str = "", done: int = 0) -> Task:
        task = Task(self, what, total, unit, done)
        with self._lock:
            self._ids[id(task)] = self.bars.add_task(
                what, total=total, completed=done, unit=unit, rate=""
            )
        return task

    @contextlib.contextmanager
    def paused(self) -> Iterator[None]:
        with self._lock:
            self._running += 1
            if self._running == 1:
                self.bars.stop()
        try:
            yield
        finally:
            with self._lock:
                self._running -= 1
                if self._running == 0:
                    self.bars.start()

    def close(self) -> None:
        self.bars.stop()

    @property
    def showing(self) -> bool:
        """Whether the bars are on screen (not while `paused`, not once closed)."""
        return bool(self.bars.live.is_started)

    def _show(self, task: Task) -> None:
        tid = self._ids.get(id(task))
        if tid is not None:
            self.bars.update(
                tid,  # type: ignore[arg-type]
                completed=task.done,
                total=task.total,
                rate=f"{task.rate():.1f} {task.unit}/s",
            )

    def _finish(self, task: Task) -> None:
        self._show(task)
        tid = self._ids.get(id(task))
        if tid is not None:
            self.bars.stop_task(tid)  # type: ignore[arg-type]


def mode_from_env(default: Mode = Mode.AUTO) -> Mode:
    """`PUNCTURES_PROGRESS` (bar, plain, off or auto), else `default`."""
    raw = os.environ.get(ENV, "").strip().lower()
    try:
        return Mode(raw) if raw else default
    except ValueError:
        choices = ", ".join(m.value for m in Mode)
        raise InvalidInput(ENV, f"{excerpt(raw)} is not one of {choices}") from None


def open_progress(stream: IO[str] | None = None, mode: Mode | None = None) -> Progress:
    """The command line's progress on `stream` (stderr): bars on a terminal (or `mode`
    BAR), plain lines off one, nothing for OFF. `PUNCTURES_PROGRESS` overrides AUTO.
    Use it as a context manager, so the bars end before the result is printed."""
    out = stream if stream is not None else sys.stderr
    chosen = mode or mode_from_env()
    if chosen == Mode.AUTO:
        tty = out.isatty() and os.environ.get("TERM", "") != "dumb"
        chosen = Mode.BAR if tty else Mode.PLAIN
    if chosen == Mode.OFF:
        return Progress(None)
    if chosen == Mode.BAR:
        return BarProgress(out, force_terminal=True)
    return Progress(_line_writer(out))


def _line_writer(stream: IO[str]) -> Callable[[str], None]:
    def say(text: str) -> None:
        stream.write(text + "\n")
        stream.flush()

    return say


ProgressLike = Progress | Callable[[str], None] | IO[str] | None


def as_progress(progress: ProgressLike) -> Progress:
    """A `Progress` from what a caller gave: itself, a `say(text)` callable (plain lines
    through it), a text stream (plain lines on it) or None (nothing)."""
    if isinstance(progress, Progress):
        return progress
    if progress is None:
        return Progress(None)
    if callable(progress):
        return Progress(progress)
    return Progress(_line_writer(progress))
