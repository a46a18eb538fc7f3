"""Many simulated campaigns at once (`punctures sweep`): one plan over seeds and rig specs.

One task per campaign, run by the execution layer (`punctures.cluster`), in this process
or on a Dask cluster. The sweep folder holds:

    OUT/sweep.yaml                   what the sweep is: plan, seeds, rig specs, creation time
    OUT/<plan>-seed0003/             one campaign folder per task, as `punctures record` writes
    OUT/<plan>-rig2-seed0003/        ... named with the rig's position when there are several
    OUT/.partial/                    campaigns being recorded (gone when the sweep ends)

Whole or not at all: a task records its campaign into its own folder under `.partial/`
and renames it into place only when every episode is on disk. A campaign folder in OUT is
therefore complete, a task that Dask runs again (its worker died) finds it there or
records it afresh, and an episode is never written twice. Ctrl-C, a dead worker or a
dead machine leave only `.partial/`, which `--resume` clears before it records the
campaigns still missing. One sweep at a time: the sweep holds OUT's writer lock
(`campaign_dir.lock_folder`) from before it clears `.partial/` to its end, so a second
sweep into OUT is refused naming the first one's PID, and never clears its campaigns.

The same bytes whatever runs it: every campaign is a function of (plan, seed, rig spec)
alone, and the one fact that would differ between runs, the sessions' `created_utc`, is
the sweep's: `SOURCE_DATE_EPOCH` when set, else the time the sweep started, written in
`sweep.yaml` and kept by `--resume`. A sweep on one worker, on two, or on a cluster that
lost a worker, writes the same files.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import socket
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from punctures.cluster import ClusterSpec, Engine, open_engine
from punctures.errors import DamagedData, InvalidInput
from punctures.progress import ProgressLike, as_progress
from punctures.recorder.campaign_dir import LOCK_FILE, MANIFEST, lock_folder
from punctures.recorder.plans import Plan
from punctures.recorder.rigs import open_rig
from punctures.timestamps import created_utc
from punctures.validate import PARTIAL, task_folder
from punctures.yamlio import dump_yaml, load_yaml

SWEEP_FILE = "sweep.yaml"
SWEEP_FORMAT = "punctures-sweep/1"
MAX_SEED = 2**32 - 1


def parse_seeds(text: str) -> tuple[int, ...]:
    """`0-7`, `3`, `0,2,5-9`: seeds in the order given; a seed given twice is refused."""
    seeds: list[int] = []
    for part in text.split(","):
        part = part.strip()
        lo, dash, hi = part.partition("-")
        try:
            first, last = (int(lo), int(hi)) if dash else (int(part), int(part))
        except ValueError:
            raise InvalidInput(
                "--seeds", f"{part!r} is not a seed or a range; write e.g. 0-7 or 0,3,10-12"
            ) from None
        if first < 0 or last > MAX_SEED or last < first:
            raise InvalidInput(
                "--seeds", f"{part!r}: seeds run from 0 to {MAX_SEED}, a range low-high"
            )
        seeds += range(first, last + 1)
    twice = sorted(s for s, n in Counter(seeds).items() if n > 1)
    if twice:
        raise InvalidInput("--seeds", f"seed {twice[0]} is given twice; give each seed once")
    return tuple(seeds)


@dataclass(frozen=True)
class CampaignTask:
    """One campaign of a sweep: what a worker needs to record it into `out/name`."""

    plan: Plan
    out: Path
    name: str
    rig: str
    seed: int
    created_utc: str


@dataclass(frozen=True)
class CampaignDone:
    name: str
    seed: int
    rig: str
    episodes: int
    seconds: float
    recorded: bool  # False: the campaign was already in place
    worker: str = ""


def record_task(task: CampaignTask) -> CampaignDone:
    """Record one campaign into `.partial/`, then rename it into place (module docstring).

    Runs on a worker; the partial folder's name carries the worker's host and process id,
    which says, after a crash, whose it was."""
    from punctures.recorder.runner import record_campaign

    final = task.out / task.name
    me = f"{socket.gethostname()}:{os.getpid()}"
    if (final / MANIFEST).is_file():
        return CampaignDone(task.name, task.seed, task.rig, task.plan.count, 0.0, False, me)
    t0 = time.perf_counter()
    with task_folder(task.out, task.name, MANIFEST) as partial:
        result = record_campaign(
            task.plan, partial, rig_spec=task.rig, seed=task.seed, created_utc=task.created_utc
        )
        if not result.complete:  # stopped by Ctrl-C (the in-process engine)
            raise KeyboardInterrupt
    return CampaignDone(
        task.name, task.seed, task.rig, task.plan.count, time.perf_counter() - t0, True, me
    )


@dataclass(frozen=True)
class Sweep:
    """A plan recorded once per (rig spec, seed)."""

    plan: Plan
    seeds: tuple[int, ...]
    rigs: tuple[str, ...] = ("sim",)

    def __post_init__(self) -> None:
        if not self.seeds:
            raise InvalidInput("--seeds", "no seeds; give e.g. --seeds 0-7")
        if not self.rigs:
            raise InvalidInput("--rig", "no rig spec; give e.g. --rig sim")
        if len(set(self.rigs)) < len(self.rigs):
            raise InvalidInput("--rig", "a rig spec is given twice; give each once")

    def names(self) -> list[tuple[str, str, int]]:
        """(campaign folder name, rig spec, seed) of every task, rig by rig, seed by seed."""
        out = []
        for k, rig in enumerate(self.rigs, start=1):
            tag = f"-rig{k}" if len(self.rigs) > 1 else ""
            out += [(f"{self.plan.name}{tag}-seed{s:04d}", rig, s) for s in self.seeds]
        return out

    def identity(self) -> dict[str, Any]:
        return {
            "format": SWEEP_FORMAT,
            "plan": self.plan.name,
            "plan_sha256": self.plan.sha256(),
            "rigs": list(self.rigs),
            "seeds": list(self.seeds),
            "campaigns": len(self.seeds) * len(self.rigs),
        }


@dataclass
class SweepResult:
    folder: Path
    campaigns: int
    done: list[CampaignDone] = field(default_factory=list)
    interrupted: bool = False
    workers: int = 1
    where: str = "this process"
    elapsed_s: float = 0.0

    @property
    def recorded(self) -> int:
        return sum(d.recorded for d in self.done)

    def to_dict(self) -> dict[str, Any]:
        return {
            "folder": str(self.folder),
            "campaigns": self.campaigns,
            "complete": len(self.done),
            "recorded_now": self.recorded,
            "interrupted": self.interrupted,
            "episodes": sum(d.episodes for d in self.done),
            "workers": self.workers,
            "where": self.where,
            "elapsed_s": round(self.elapsed_s, 3),
        }


def check_rigs(rigs: tuple[str, ...]) -> None:
    """Each spec opens (the rig's own checks, before anything is written) and needs no
    operator: a sweep runs many campaigns at once, which only simulated rigs can."""
    for spec in rigs:
        with open_rig(spec, seed=0) as rig:
            if rig.needs_operator:
                raise InvalidInput(
                    "--rig",
                    f"{spec!r} is a real rig: a sweep records many campaigns at once on "
                    "simulated rigs; record a real rig with `punctures record`",
                )


def _prepare(sweep: Sweep, out: Path, resume: bool) -> str:
    """Check OUT before any work: new or empty, or this same sweep with `resume`.
    Returns the sweep's creation time (kept from `sweep.yaml` on resume)."""
    path = out / SWEEP_FILE
    if out.exists() and not out.is_dir():
        raise InvalidInput("--out", f"{out} is a file; give a folder")
    if not path.is_file():
        if resume:
            raise InvalidInput("--resume", f"{out} holds no sweep to resume; drop --resume")
        if out.is_dir() and any(p.name != LOCK_FILE for p in out.iterdir()):
            raise InvalidInput(
                "--out", f"{out} is not empty and holds no sweep; choose an empty or new folder"
            )
        return created_utc()
    data = load_yaml(path)
    if not isinstance(data, dict) or data.get("format") != SWEEP_FORMAT:
        raise DamagedData(f"{path}: not a sweep file ({SWEEP_FORMAT})")
    mine = sweep.identity()
    theirs = {k: data.get(k) for k in mine}
    if theirs != mine:
        what = [k for k in mine if theirs[k] != mine[k]]
        raise InvalidInput(
            "--out",
            f"{out} holds another sweep (its {', '.join(what)} differ); choose another "
            "folder, or give the same plan, seeds and rigs to resume it",
        )
    if not resume:
        raise InvalidInput(
            "--out",
            f"{out} already holds this sweep; add --resume to finish it, or choose another folder",
        )
    return str(data["created_utc"])


def run_sweep(
    sweep: Sweep,
    out: Path,
    spec: ClusterSpec,
    *,
    resume: bool = False,
    say: ProgressLike = None,
    engine: Engine | None = None,
) -> SweepResult:
    """Record every campaign of `sweep` into `out` on the engine `spec` names (or the
    open `engine` given). Refuses bad options, a folder holding something else, and a
    cluster that cannot run the tasks before anything is written."""
    shown = as_progress(say)
    tell = shown.say
    t0 = time.perf_counter()
    check_rigs(sweep.rigs)
    stamp = _prepare(sweep, out, resume)
    names = sweep.names()
    result = SweepResult(out, len(names))
    own = engine is None
    eng = engine or open_engine(spec, tell)
    result.workers, result.where = eng.workers, eng.where
    held = contextlib.ExitStack()  # one sweep at a time in OUT (`campaign_dir.lock_folder`)
    locked = False
    try:
        out.mkdir(parents=True, exist_ok=True)
        held.enter_context(lock_folder(out, "sweep"))
        locked = True
        shutil.rmtree(out / PARTIAL, ignore_errors=True)  # what a stopped run left
        if not (out / SWEEP_FILE).is_file():
            text = dump_yaml(sweep.identity() | {"created_utc": stamp})
            (out / f"{SWEEP_FILE}.tmp").write_text(text, encoding="utf-8")
            os.replace(out / f"{SWEEP_FILE}.tmp", out / SWEEP_FILE)
        tasks = [CampaignTask(sweep.plan, out, n, rig, seed, stamp) for n, rig, seed in names]
        there = [t for t in tasks if (out / t.name / MANIFEST).is_file()]
        result.done += [
            CampaignDone(t.name, t.seed, t.rig, t.plan.count, 0.0, False) for t in there
        ]
        todo = [t for t in tasks if t not in there]
        if there:
            tell(f"{len(there)} of {len(tasks)} campaigns already complete in {out}")
        with shown.task("swept", len(tasks), "campaigns", done=len(there)) as bar:
            for done in eng.map(record_task, todo):
                result.done.append(done)
                tell(
                    f"campaign {len(result.done)}/{len(tasks)} complete: {done.name} "
                    f"({done.episodes} episodes, {done.seconds:.1f} s)"
                )
                bar.advance()
    except KeyboardInterrupt:
        result.interrupted = True
    finally:
        if own:
            eng.close()
        with held:  # another sweep's `.partial/` is its own
            if locked and out.is_dir():
                shutil.rmtree(out / PARTIAL, ignore_errors=True)
    order = {n: i for i, (n, _, _) in enumerate(names)}
    result.done.sort(key=lambda d: order[d.name])
    result.elapsed_s = time.perf_counter() - t0
    return result
