"""A campaign folder: the plan, the campaign's identity and its session files.

    DIR/plan.yaml          the plan as run, every default filled in
    DIR/campaign.yaml      identity: plan name and sha256, seed, rig, planned episodes
    DIR/session-0001.mcap  one file per recording session, numbered in order
    DIR/.lock              while a recording writes the folder: its process id

The identity decides whether a folder "holds this campaign": same plan content, same
seed, same rig (the simulated rig with its profile; a serial rig by its board, firmware
and data settings, never its port: `rigs.campaign_rig`). Resume rule: the complete
episodes across all sessions must be episodes 0..k-1 of the plan, each exactly once with
the plan's labels; recording continues at episode k in a new session file. Anything else
is damage and is refused.

One writer at a time: `prepare` takes the folder's lock (`punctures.locks`) before it
reads anything, and the recording holds it to its end, so a second `record` into the
folder is refused naming the first one's PID. A crashed recorder's lock is free at once.

A first start that failed before `campaign.yaml` was in place (a full disk, a kill) leaves
at most `plan.yaml` (this plan's own text) and `*.tmp` files: the folder is still new, and
the next start writes them again.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from punctures.errors import DamagedData, InvalidInput, PuncturesError
from punctures.locks import exclusive
from punctures.recorder import mcap_format as fmt
from punctures.recorder.plans import Plan, PlannedEpisode
from punctures.recorder.session_reader import read_session
from punctures.yamlio import dump_yaml, load_yaml

MANIFEST = "campaign.yaml"
PLAN_FILE = "plan.yaml"
MANIFEST_FORMAT = "punctures-campaign/1"
LOCK_FILE = ".lock"


class RecordingError(PuncturesError):
    """The recording cannot go on: folder not writable, disk full. Exit 2."""


@dataclass(frozen=True)
class Identity:
    plan: str
    plan_sha256: str
    seed: int
    rig: str
    episodes: int
    profile: str = ""  # the simulated rig's profile (name), empty for other rigs
    profile_sha256: str = ""  # sha256 of the profile file: part of the identity

    @property
    def campaign_id(self) -> str:
        text = f"{self.plan_sha256}|{self.seed}|{self.rig}"
        if self.profile_sha256:
            text += f"|{self.profile_sha256}"
        return hashlib.sha256(text.encode()).hexdigest()[:16]

    def to_dict(self) -> dict[str, Any]:
        return {
            "format": MANIFEST_FORMAT,
            "plan": self.plan,
            "plan_sha256": self.plan_sha256,
            "seed": self.seed,
            "rig": self.rig,
            **(
                {"profile": self.profile, "profile_sha256": self.profile_sha256}
                if self.profile
                else {}
            ),
            "episodes": self.episodes,
            "campaign_id": self.campaign_id,
        }


def identity_of(plan: Plan, seed: int, rig: str) -> Identity:
    """The campaign `plan` recorded with `seed` on the rig `--rig rig` (`rig_identity`)."""
    return rig_identity(plan.name, plan.sha256(), seed, rig, plan.count)


def rig_identity(name: str, plan_sha256: str, seed: int, rig: str, episodes: int) -> Identity:
    """The identity of a campaign on the rig `--rig rig`. Every spec of the simulated rig
    is the rig `sim` with its profile (name and file sha256), so `sim` and
    `sim:profile=uncalibrated` are the same campaign, and two profiles two campaigns; a
    spec that changes the profile's chamber count is the rig `sim:chambers=N`."""
    from punctures.recorder.rigs import rig_profile, sim_spec

    profile, spec = rig_profile(rig), sim_spec(rig)
    if profile is None or spec is None:
        return Identity(name, plan_sha256, seed, rig, episodes)
    return Identity(
        name, plan_sha256, seed, spec.identity_rig, episodes, profile.name, profile.sha256
    )


def session_files(folder: Path, depth: int | None = 0) -> list[Path]:
    """Session files, sorted by path (a campaign's in recording order): those of the
    campaign folder `folder` (depth 0), of the folders `depth` levels inside it, or of
    every folder under it at any depth (None).

    Hidden folders inside `folder` are skipped: they hold work in progress (a sweep's
    `.partial/` campaigns, a build's temporary folder), never a finished recording."""
    if depth is None:
        found = folder.rglob(fmt.SESSION_GLOB)
    else:
        found = folder.glob("/".join(["*"] * depth + [fmt.SESSION_GLOB]))
    return sorted(
        p for p in found if not any(part.startswith(".") for part in p.relative_to(folder).parts)
    )


def read_manifest(folder: Path) -> dict[str, Any] | None:
    path = folder / MANIFEST
    if not path.exists():
        return None
    data = load_yaml(path)
    if not isinstance(data, dict) or data.get("format") != MANIFEST_FORMAT:
        raise DamagedData(f"{path}: not a campaign manifest ({MANIFEST_FORMAT})")
    return data


def _tmp(path: Path) -> Path:
    return path.with_name(path.name + ".tmp")


def _atomic_write(path: Path, text: str) -> None:
    tmp = _tmp(path)
    with open(tmp, "w", encoding="utf-8") as fh:
        fh.write(text)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)


def complete_episodes(folder: Path) -> dict[int, tuple[Path, dict[str, Any]]]:
    """Complete episodes of every session: id -> (file, labels). Duplicates are damage."""
    out: dict[int, tuple[Path, dict[str, Any]]] = {}
    for path in session_files(folder):
        for ep in read_session(path).episodes:
            if not ep.complete:
                continue
            if ep.episode_id in out:
                raise DamagedData(
                    f"episode {ep.episode_id} is complete in both {out[ep.episode_id][0].name} "
                    f"and {path.name}; run `punctures recordings check {folder}`"
                )
            out[ep.episode_id] = (path, ep.labels)
    return out


def labels_match(planned: PlannedEpisode, labels: dict[str, Any]) -> list[str]:
    """Names of labels that differ from the plan (empty when they agree)."""
    from punctures.recorder.session import episode_labels

    expected = episode_labels(planned, labels.get("rig_id", ""), labels.get("campaign", ""))
    return [k for k, v in expected.items() if k != "rig_id" and labels.get(k) != v]


@dataclass
class CampaignState:
    folder: Path
    identity: Identity
    done: int  # episodes 0..done-1 are complete
    next_session: int
    last_end_ns: int | None = None  # rig clock at the end of episode done-1
    created_folder: bool = False  # this call made the folder
    created_manifest: bool = False  # this call wrote plan.yaml and campaign.yaml

    def discard_if_new(self) -> bool:
        """Undo a new campaign's manifest when its rig could not be opened or its first
        files could not be written, so that the same folder can be used again; True when
        the folder itself is new and may go once its lock is released (`remove_if_empty`)."""
        if not self.created_manifest or session_files(self.folder):
            return False
        for name in (PLAN_FILE, MANIFEST):
            for path in (self.folder / name, _tmp(self.folder / name)):
                path.unlink(missing_ok=True)
        return self.created_folder


def remove_if_empty(folder: Path) -> None:
    """Remove `folder` when nothing is in it (a new folder a failed start undid)."""
    with contextlib.suppress(OSError):
        folder.rmdir()


def lock_folder(folder: Path, kind: str = "campaign") -> contextlib.AbstractContextManager[None]:
    """The writer lock of a campaign (or sweep) folder (module docstring); refused at
    once when another process holds it."""
    return exclusive(
        folder / LOCK_FILE, wait=False, what=f"the {kind} folder {folder}", field="--out"
    )


def _leftovers_of_a_failed_start(folder: Path, plan: Plan) -> bool:
    """Whether `folder` (without a manifest) holds only what a first start of this plan
    leaves when it fails before `campaign.yaml` is written (module docstring)."""
    ours = {LOCK_FILE, _tmp(folder / PLAN_FILE).name, _tmp(folder / MANIFEST).name}
    for path in folder.iterdir():
        if path.name == PLAN_FILE and path.is_file():
            try:
                if path.read_text("utf-8") == plan.to_yaml():
                    continue
            except (OSError, UnicodeDecodeError):
                pass
            return False
        if path.name not in ours or not path.is_file():
            return False
    return True


def prepare(
    folder: Path,
    plan: Plan,
    seed: int,
    rig: str,
    resume: bool,
    lock: contextlib.ExitStack | None = None,
) -> CampaignState:
    """Create or reopen the campaign folder; refuse one that holds something else.

    With `lock`, the folder's writer lock is taken into it before the folder is read
    (the caller holds it for the whole recording)."""
    ident = identity_of(plan, seed, rig)
    if resume and not folder.is_dir():
        raise InvalidInput("--resume", f"{folder} does not exist: nothing to resume; drop --resume")
    created_folder = not folder.exists()
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise RecordingError(
            f"--out {folder}: cannot create the folder ({err.strerror}); choose a folder you can write"
        ) from None
    if not os.access(folder, os.W_OK | os.X_OK):
        raise RecordingError(
            f"--out {folder}: the folder is not writable; choose one you can write"
        )
    if lock is not None:
        lock.enter_context(lock_folder(folder))
    manifest = read_manifest(folder)
    if manifest is None:
        if not _leftovers_of_a_failed_start(folder, plan):
            raise InvalidInput(
                "--out",
                f"{folder} is not empty and holds no campaign; choose an empty or new folder",
            )
        if resume:
            raise InvalidInput("--resume", f"{folder} holds no campaign to resume; drop --resume")
        state = CampaignState(folder, ident, 0, 1, None, created_folder, True)
        try:
            _atomic_write(folder / PLAN_FILE, plan.to_yaml())
            _atomic_write(folder / MANIFEST, dump_yaml(ident.to_dict()))
        except OSError as err:
            state.discard_if_new()  # the caller removes a new folder with its lock
            raise RecordingError(
                f"--out {folder}: cannot write ({err.strerror}); nothing was recorded, free "
                "space or fix the folder and run the same command again"
            ) from None
        return state
    theirs = (
        f"plan {manifest.get('plan')!r}, seed {manifest.get('seed')}, rig {manifest.get('rig')}"
    )
    if manifest.get("profile"):
        theirs += f", profile {manifest['profile']} ({str(manifest.get('profile_sha256'))[:12]})"
    if manifest.get("campaign_id") != ident.campaign_id:
        what = "plan" if manifest.get("plan_sha256") != ident.plan_sha256 else "seed or rig"
        if what != "plan" and manifest.get("profile_sha256", "") != ident.profile_sha256:
            what = "rig profile"
        raise InvalidInput(
            "--out",
            f"{folder} holds a different campaign ({theirs}; the {what} differs); "
            "choose another folder, or record the same plan with the same seed, rig and rig "
            "profile to resume it",
        )
    complete = complete_episodes(folder)
    episodes = plan.episodes()
    done = 0
    while done in complete:
        done += 1
    stray = sorted(set(complete) - set(range(done)))
    if stray:
        raise DamagedData(
            f"{folder}: episodes {stray[:5]} are complete but episode {done} is not, so the "
            "campaign cannot be resumed in order; record it again into a new folder, or build "
            "datasets from it as it is (`punctures recordings check` shows what is missing)"
        )
    for eid in range(done):
        bad = labels_match(episodes[eid], complete[eid][1])
        if bad:
            raise DamagedData(
                f"{complete[eid][0]}: episode {eid} is labelled differently from the plan "
                f"({', '.join(bad)}); run `punctures recordings check {folder}`"
            )
    if not resume:
        raise InvalidInput(
            "--out",
            f"{folder} already holds this campaign ({done} of {ident.episodes} episodes); "
            "add --resume to continue it, or choose another folder",
        )
    sessions = session_files(folder)
    last = max((_session_number(p) for p in sessions), default=0)
    last_end = int(complete[done - 1][1]["end_ns"]) if done else None
    return CampaignState(folder, ident, done, last + 1, last_end)


def _session_number(path: Path) -> int:
    try:
        return int(path.stem.split("-")[1])
    except (IndexError, ValueError):
        return 0


def session_path(folder: Path, number: int) -> Path:
    return folder / f"session-{number:04d}.mcap"


def load_folder_plan(folder: Path) -> dict[str, Any] | None:
    """The plan saved beside the recordings, as data (None when there is none)."""
    path = folder / PLAN_FILE
    if not path.exists():
        return None
    return yaml.safe_load(path.read_text("utf-8"))
