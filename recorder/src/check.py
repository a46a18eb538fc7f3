"""`punctures recordings check`: is a recording whole, and if not, what is lost.

Per file: whether it ends with its summary (a file cut by a crash does not, which is
normal and not damage by itself), complete and incomplete episodes, dropped and
duplicated samples per channel by sequence number (within each episode), IMU rate and
timing gaps inside episodes, and episodes the rig flagged (link trouble while they were
recorded). Per campaign folder: planned against complete episodes, episodes complete in
two files, labels that differ from the plan, and incomplete episodes that a later session
re-recorded (superseded: not damage). Damage is anything that loses or corrupts data that
is not recorded again elsewhere; the command then exits 1. A single file checked on its
own that is cut is damaged (what followed the cut is gone from it); in a campaign folder
a cut file is not, as long as every planned episode is complete in some session.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from punctures.errors import InvalidInput
from punctures.recorder import mcap_format as fmt
from punctures.recorder.campaign_dir import MANIFEST, read_manifest, session_files
from punctures.recorder.kinds import N_CHAMBERS
from punctures.recorder.session_reader import SessionRead, read_session, recording_chambers

# the plan name of a campaign folder written by `datasets import-csv`: import-csv:MAPPING
IMPORTED_PLAN_PREFIX = "import-csv:"

GAP_FACTOR = 1.5  # an IMU interval longer than this many periods inside an episode is a gap


@dataclass
class ChannelReport:
    messages: int
    dropped: int  # sequence numbers skipped
    duplicated: int  # sequence numbers seen again or going back


@dataclass
class FileReport:
    file: str
    whole: bool  # has its summary and footer
    note: str | None  # why the scan stopped, when it did
    episodes_complete: list[int]
    episodes_incomplete: dict[int, str]  # id -> why
    episodes_flagged: dict[int, str]  # id -> what the rig noticed (complete but suspect)
    channels: dict[str, ChannelReport]
    imu_rate_hz: float | None
    imu_gaps: int
    problems: list[str] = field(default_factory=list)  # damage found in this file
    rig_profile: str = ""  # the simulated rig's profile and its sha256 (session metadata)
    rig_profile_sha256: str = ""
    chambers: int = N_CHAMBERS  # the actuator's chamber count (the rig description's)


@dataclass
class CampaignReport:
    planned: int | None
    complete: int
    missing: list[int]
    duplicated: list[int]
    superseded: list[int]  # incomplete in one file, complete in another
    label_mismatches: dict[int, list[str]]
    # the CSV mapping a folder written by `datasets import-csv` was imported with (its
    # plan.yaml holds the mapping, not a plan), empty for a recorded campaign
    imported_from: str = ""


@dataclass
class CheckReport:
    path: str
    files: list[FileReport]
    campaign: CampaignReport | None
    damaged: list[str]

    @property
    def ok(self) -> bool:
        return not self.damaged

    def to_dict(self, episodes: bool = False) -> dict[str, Any]:
        """The report as JSON data. By default a summary: the episode id lists of each
        file and of the campaign become counts and compact ranges ("0-101, 103"), while
        everything damaged is listed in full; `episodes` keeps every list."""
        out = {"path": self.path, "ok": self.ok, **asdict(self)}
        if episodes:
            return out
        for f in out["files"]:
            ids = f.pop("episodes_complete")
            f["episodes_complete"], f["episode_ids"] = len(ids), id_ranges(ids)
        c = out["campaign"]
        if c is not None:
            for key in ("missing", "superseded"):
                c[key], c[f"{key}_ids"] = len(c[key]), id_ranges(c[key])
        return out


def _sequence(seq: np.ndarray, group: np.ndarray | None = None) -> tuple[int, int]:
    """Sequence numbers skipped and repeated (or going back) between consecutive messages
    of the same group (the episode a message lies in; -1 outside every episode).

    Only neighbours inside one episode are compared: a rig may keep counting between
    episodes (a serial device streams all the time, and the recorder keeps only each
    episode's window), so a jump from one episode to the next is not a drop."""
    if len(seq) < 2:
        return 0, 0
    d = np.diff(seq.astype(np.int64))
    if group is not None:
        d = d[group[:-1] == group[1:]]
    return int(np.sum(d[d > 1] - 1)), int(np.sum(d <= 0))


def _episode_of(t: np.ndarray, starts: np.ndarray, ends: np.ndarray) -> np.ndarray:
    """For each log time, the index of the episode whose [start, end] holds it, else -1
    (`starts` sorted, episodes not overlapping)."""
    if not len(starts):
        return np.full(len(t), -1, np.int64)
    idx = np.searchsorted(starts, t, "right") - 1
    inside = (idx >= 0) & (t <= ends[np.clip(idx, 0, None)])
    return np.where(inside, idx, -1)


def check_file(path: Path) -> tuple[FileReport, SessionRead]:
    s = read_session(path)
    scan = s.scan
    problems = [p.text for p in scan.damage()]
    if s.version is not None:
        problems.append(s.version.text)
    problems += s.problems
    if fmt.METADATA_SESSION not in scan.metadata and scan.is_mcap and scan.size > 8:
        problems.append("no punctures.session metadata: not a punctures recording")
    for topic, n in s.undecodable.items():
        problems.append(f"{topic}: {n} messages outside every episode cannot be decoded")
    starts = np.array([e.labels["start_ns"] for e in s.episodes], np.int64)
    ends = np.array([e.labels["end_ns"] for e in s.episodes], np.int64)
    o = np.argsort(starts, kind="stable")
    starts, ends = starts[o], ends[o]
    channels: dict[str, ChannelReport] = {}
    for ch in scan.channels.values():
        data = scan.messages.get(ch.id)
        if ch.topic == fmt.TOPIC_EPISODES:
            continue
        seq = data.sequence if data is not None else np.zeros(0, np.uint32)
        if ch.topic == fmt.TOPIC_VALVES:  # numbered per episode, not a sensor sequence
            channels[ch.topic] = ChannelReport(len(seq), 0, 0)
            continue
        group = _episode_of(data.log_time, starts, ends) if data is not None else None
        dropped, dup = _sequence(seq, group)
        channels[ch.topic] = ChannelReport(len(seq), dropped, dup)
        if dropped:
            problems.append(f"{ch.topic}: {dropped} samples dropped (sequence numbers skipped)")
        if dup:
            problems.append(f"{ch.topic}: {dup} samples duplicated or out of order")
    rate, gaps = None, 0
    imu = scan.topic(fmt.TOPIC_IMU)
    if imu is not None and len(imu) > 1 and s.episodes:
        t = np.sort(imu.log_time)
        idx = _episode_of(t, starts, ends)
        same = (idx[:-1] >= 0) & (idx[:-1] == idx[1:])
        dt = np.diff(t)[same]
        if len(dt):
            period = float(np.median(dt))
            rate = 1e9 / period if period > 0 else None
            nominal = scan.channels[
                next(c for c, ch in scan.channels.items() if ch.topic == fmt.TOPIC_IMU)
            ].metadata.get("rate_hz")
            ref = 1e9 / float(nominal) if nominal else period
            gaps = int(np.sum(dt > GAP_FACTOR * ref))
            if gaps:
                problems.append(
                    f"/imu: {gaps} timing gaps inside episodes (> {GAP_FACTOR} periods)"
                )
    incomplete: dict[int, str] = {}
    flagged: dict[int, str] = {}
    n_chambers = recording_chambers(scan.metadata)
    for e in s.episodes:
        if e.end is None:
            incomplete[e.episode_id] = "no closing boundary (cut while recording)"
        elif e.problems:
            incomplete[e.episode_id] = "; ".join(e.problems)
        elif e.flagged:
            flagged[e.episode_id] = describe_quality(e.quality)
    for i, why in flagged.items():
        problems.append(
            f"episode {i} was flagged by the rig ({why}): its data may be incomplete; "
            "leave it out or record it again"
        )
    report = FileReport(
        file=str(path),
        whole=scan.complete,
        note="; ".join(p.text for p in scan.problems) or None,
        episodes_complete=[e.episode_id for e in s.episodes if e.complete],
        episodes_incomplete=incomplete,
        episodes_flagged=flagged,
        channels=channels,
        imu_rate_hz=round(rate, 3) if rate else None,
        imu_gaps=gaps,
        problems=problems,
    )
    session = scan.metadata.get(fmt.METADATA_SESSION) or {}
    report.rig_profile = session.get("rig_profile", "")
    report.rig_profile_sha256 = session.get("rig_profile_sha256", "")
    report.chambers = n_chambers
    return report, s


_QUALITY_WORDS = (
    ("bad_frames", "damaged frames"),
    ("lost_frames", "frames lost"),
    ("imu_dropped", "IMU samples missing"),
    ("pressure_dropped", "pressure samples missing"),
    ("force_dropped", "force samples missing"),
)


def describe_quality(q: dict[str, Any]) -> str:
    """`{"bad_frames": 2, "imu_dropped": 3, ...}` -> '2 damaged frames, 3 IMU samples missing'."""
    parts = [f"{q[k]} {words}" for k, words in _QUALITY_WORDS if q.get(k)]
    if q.get("late"):
        parts.append("samples arrived late")
    if q.get("marks_missing"):
        parts.append("the firmware's episode marks were lost")
    return ", ".join(parts) or "flagged"


def check_path(path: str | Path) -> CheckReport:
    """Check one session file or a whole campaign folder."""
    p = Path(path)
    if p.is_file():
        report, _ = check_file(p)
        in_file = [f"{p.name}: {x}" for x in report.problems]
        in_file += [
            f"{p.name}: episode {i} is damaged: {why}"
            for i, why in report.episodes_incomplete.items()
        ]
        if not report.whole:
            in_file.append(
                f"{p.name}: cut ({report.note or 'no summary'}): a crash ended it early, so "
                "what was recorded after the cut is lost from it; check its campaign folder "
                "to see whether a later session recorded it again"
            )
        return CheckReport(str(p), [report], None, in_file)
    if not p.is_dir():
        raise InvalidInput(
            "PATH", f"{p} does not exist; give a session .mcap file or a campaign folder"
        )
    files = session_files(p)
    manifest = read_manifest(p) if (p / MANIFEST).exists() else None
    if not files and manifest is None:
        raise InvalidInput("PATH", f"{p} holds no recordings (no {fmt.SESSION_GLOB} files)")
    reports: list[FileReport] = []
    damaged: list[str] = []
    complete_in: dict[int, list[str]] = {}
    labels: dict[int, dict[str, Any]] = {}
    incomplete_in: dict[int, list[tuple[str, str]]] = {}
    for f in files:
        r, s = check_file(f)
        reports.append(r)
        damaged += [f"{f.name}: {x}" for x in r.problems]
        for e in s.episodes:
            if e.complete:
                complete_in.setdefault(e.episode_id, []).append(f.name)
                labels[e.episode_id] = e.labels
        for i, why in r.episodes_incomplete.items():
            incomplete_in.setdefault(i, []).append((f.name, why))
    duplicated = sorted(i for i, names in complete_in.items() if len(names) > 1)
    for i in duplicated:
        damaged.append(
            f"episode {i} is complete in more than one file: {', '.join(complete_in[i])}"
        )
    superseded = sorted(i for i in incomplete_in if i in complete_in)
    for i, items in sorted(incomplete_in.items()):
        if i not in complete_in:
            for name, why in items:
                damaged.append(f"{name}: episode {i} is damaged: {why}")
    planned = int(manifest["episodes"]) if manifest else None
    mismatches: dict[int, list[str]] = {}
    missing: list[int] = []
    imported_from = imported_mapping(manifest)
    if imported_from:
        damaged += _mapping_problems(p, manifest or {})
    elif manifest is not None:
        mismatches = _label_mismatches(p, labels)
        for i, fields in sorted(mismatches.items()):
            damaged.append(
                f"episode {i} is labelled differently from the plan: {', '.join(fields)}"
            )
        missing = [i for i in range(planned or 0) if i not in complete_in]
    campaign = CampaignReport(
        planned, len(complete_in), missing, duplicated, superseded, mismatches, imported_from
    )
    return CheckReport(str(p), reports, campaign, damaged)


def imported_mapping(manifest: dict[str, Any] | None) -> str:
    """The mapping's file name when the campaign was imported by `datasets import-csv`
    (its plan is named `import-csv:MAPPING`), else ''."""
    plan = str((manifest or {}).get("plan", ""))
    return plan.removeprefix(IMPORTED_PLAN_PREFIX) if plan.startswith(IMPORTED_PLAN_PREFIX) else ""


def _mapping_problems(folder: Path, manifest: dict[str, Any]) -> list[str]:
    """An imported folder's plan.yaml is the mapping it was imported with, whose sha256
    the manifest holds: there are no planned labels to compare, but a changed mapping
    is damage."""
    import hashlib

    from punctures.recorder.campaign_dir import PLAN_FILE

    path = folder / PLAN_FILE
    if not path.exists():
        return [f"{PLAN_FILE}: missing (it holds the mapping the folder was imported with)"]
    if hashlib.sha256(path.read_bytes()).hexdigest() != manifest.get("plan_sha256"):
        return [f"{PLAN_FILE}: differs from the mapping the folder was imported with"]
    return []


def _label_mismatches(folder: Path, labels: dict[int, dict[str, Any]]) -> dict[int, list[str]]:
    from punctures.recorder.campaign_dir import PLAN_FILE, labels_match
    from punctures.recorder.plans import parse_plan
    from punctures.yamlio import load_yaml

    plan = parse_plan(load_yaml(folder / PLAN_FILE), str(folder / PLAN_FILE))
    episodes = plan.episodes()
    out: dict[int, list[str]] = {}
    for i, lab in labels.items():
        if i >= len(episodes):
            out[i] = ["episode_id (beyond the plan)"]
            continue
        bad = labels_match(episodes[i], lab)
        if bad:
            out[i] = bad
    return out


def format_report(r: CheckReport) -> str:
    """The human-readable report."""
    lines: list[str] = []
    for f in r.files:
        state = "whole" if f.whole else f"cut ({f.note})"
        if f.whole and f.problems:
            state = "whole, with damage (see DAMAGED below)"
        lines.append(f"{Path(f.file).name}: {state}")
        if f.rig_profile:
            lines.append(f"  rig profile: {f.rig_profile} (sha256 {f.rig_profile_sha256})")
        lines.append(f"  actuator: {f.chambers} chambers")
        lines.append(
            f"  episodes: {len(f.episodes_complete)} complete, {len(f.episodes_incomplete)} incomplete"
            + (f" (ids {id_ranges(f.episodes_complete)})" if f.episodes_complete else "")
        )
        for i, why in f.episodes_incomplete.items():
            lines.append(f"  episode {i} incomplete: {why}")
        for i, why in f.episodes_flagged.items():
            lines.append(f"  episode {i} flagged by the rig: {why}")
        for topic, ch in f.channels.items():
            lines.append(
                f"  {topic}: {ch.messages} messages, {ch.dropped} dropped, {ch.duplicated} duplicated"
            )
        if f.imu_rate_hz:
            lines.append(
                f"  IMU rate {f.imu_rate_hz:g} Hz, {f.imu_gaps} timing gaps inside episodes"
            )
    c = r.campaign
    if c is not None:
        planned = "?" if c.planned is None else str(c.planned)
        if c.imported_from:
            lines.append(f"campaign: imported by datasets import-csv with {c.imported_from}")
        lines.append(f"campaign: {c.complete} of {planned} planned episodes complete")
        if c.missing and c.missing == list(range(c.missing[0], c.planned or 0)):  # the tail
            lines.append(
                f"  not recorded yet: {len(c.missing)} (from episode {c.missing[0]}; resume with --resume)"
            )
        elif c.missing:
            lines.append(
                f"  missing between complete episodes: {id_ranges(c.missing)}; --resume continues "
                "only in order, so record the campaign again into a new folder, or build "
                "datasets from it as it is (they leave the missing episodes out)"
            )
        if c.superseded:
            lines.append(f"  re-recorded after a cut: episodes {id_ranges(c.superseded)}")
    if r.damaged:
        lines.append("DAMAGED:")
        lines += [f"  {d}" for d in r.damaged]
    else:
        lines.append("ok: nothing damaged")
    return "\n".join(lines)


def id_ranges(ids: list[int]) -> str:
    """Compact ranges: 0-4, 7, 9-12."""
    if not ids:
        return ""
    s = sorted(ids)
    parts, start, prev = [], s[0], s[0]
    for x in [*s[1:], None]:
        if x is not None and x == prev + 1:
            prev = x
            continue
        parts.append(f"{start}-{prev}" if prev > start else str(start))
        if x is not None:
            start = prev = x
    return ", ".join(parts)
