"""Episodes out of recording folders: labels, signals and quality, one episode at a time.

Reads campaign folders as the recorder writes them (docs/recording-format.md): session
MCAP files, whole or truncated, each holding episodes between a BEGIN and an END
boundary on `/episodes`. An episode is yielded only when its END boundary was read and
it passes validation; everything else is left out and reported in `ReadReport`, with the
reason, so a build can say exactly what it dropped:

- cut: no END boundary (the file was truncated, or the chunk holding it is damaged);
- counts: the END announces more (or fewer) messages than were found;
- labels: missing or invalid labels, or BEGIN and END disagreeing;
- time: IMU log times not strictly increasing;
- rate: the measured IMU rate differs from the declared one by more than 2 %;
- payloads: a message inside the episode cannot be decoded (`recorder.payloads`).

A file of a recording format version this toolkit does not read yields no episode; its
report names the version.

Dropped and duplicated IMU samples (by sequence number) and the largest gap are counted,
not rejected: a recipe decides how many it tolerates.

Streaming: `McapStream` hands one chunk at a time and only the episode(s) in flight are
held, so memory does not grow with the size of a campaign.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from punctures.recorder import mcap_format as fmt
from punctures.recorder import messages as msg
from punctures.recorder import units
from punctures.recorder.campaign_dir import session_files
from punctures.recorder.kinds import VALVE_LABELS
from punctures.recorder.mcap_scan import ChannelMessages, McapStream
from punctures.recorder.payloads import decode_fixed, layout_of
from punctures.recorder.session_reader import (
    COUNT_FIELDS,
    LABEL_FIELDS,
    recording_chambers,
    version_problem,
)
from punctures.yamlio import load_yaml

RATE_TOLERANCE = 0.02
STATES = ("working", "punctured")
VALVE_KINDS = VALVE_LABELS  # the split format's text of each valve code


@dataclass
class Episode:
    """One complete, validated episode: labels, signals in SI units, quality."""

    episode_id: str  # <campaign>/<session file stem>/<index>
    index: int  # the recorder's episode id (position in its campaign plan)
    source: str  # <campaign folder name>/<session file>, the same wherever --from points
    labels: dict[str, Any]  # the BEGIN boundary's label fields
    rig_kind: str
    imu_rate_hz: float  # declared
    imu_t_ns: np.ndarray  # int64, rig clock
    imu: np.ndarray  # (6, n) float32: accel x y z (m/s^2), gyro x y z (rad/s), one row each
    valve_t_ns: np.ndarray
    valve_chamber: np.ndarray  # int8
    valve_kind: np.ndarray  # uint8: a kinds.Valve code, 0 inlet, 1 exhaust
    valve_open: np.ndarray  # bool
    pressure_t_ns: np.ndarray | None = None
    pressure_kpa: np.ndarray | None = None  # (m, chambers) float64
    force_t_ns: np.ndarray | None = None
    force_n: np.ndarray | None = None
    dropped_samples: int = 0
    duplicated_samples: int = 0
    max_gap_ms: float = 0.0
    flagged: bool = False  # the rig flagged the episode (END boundary, a serial link's damage)
    rig_quality: str = ""  # the rig's account of the link (END `quality_json`), "" when none

    @property
    def start_ns(self) -> int:
        return int(self.labels["start_ns"])

    @property
    def chamber(self) -> int:
        return int(self.labels["chamber"])

    @property
    def label(self) -> str:
        return str(self.labels["state"])

    @property
    def diameter_mm(self) -> float:
        return float(self.labels["puncture_diameter_mm"])

    @property
    def n_imu(self) -> int:
        return len(self.imu_t_ns)


@dataclass
class LeftOut:
    """An episode found but not usable, and why."""

    episode_id: str
    source: str
    reason: str
    index: int = -1


@dataclass
class FileReport:
    file: str
    sha256: str
    bytes: int
    complete: bool  # the file has its summary and footer
    campaign: str
    campaign_id: str
    episodes: int  # complete, validated episodes
    problems: list[str] = field(default_factory=list)
    rig_profile: str = ""  # the simulated rig's profile and its sha256 (else empty)
    rig_profile_sha256: str = ""


@dataclass
class ReadReport:
    """What reading found: per-file facts and every episode left out."""

    files: list[FileReport] = field(default_factory=list)
    left_out: list[LeftOut] = field(default_factory=list)
    missing: list[LeftOut] = field(default_factory=list)  # planned, found in no file
    rates: dict[float, list[str]] = field(default_factory=dict)  # declared rate -> files

    @property
    def episodes(self) -> int:
        return sum(f.episodes for f in self.files)

    def to_dict(self) -> dict[str, Any]:
        return {
            "files": [f.__dict__ for f in self.files],
            "left_out": [e.__dict__ for e in self.left_out],
            "missing": [e.__dict__ for e in self.missing],
        }


@dataclass
class _Acc:
    """An episode being read: BEGIN labels and the decoded chunks seen so far."""

    index: int
    labels: dict[str, Any]
    parts: dict[str, list[tuple[np.ndarray, np.ndarray, np.ndarray]]] = field(default_factory=dict)
    end: dict[str, Any] | None = None
    undecodable: dict[str, int] = field(default_factory=dict)  # topic -> messages


_TOPICS = {
    fmt.TOPIC_IMU: "imu",
    fmt.TOPIC_VALVES: "valves",
    fmt.TOPIC_PRESSURE: "pressure",
    fmt.TOPIC_FORCE: "force",
}
_COUNT_OF = {
    "imu": "imu_samples",
    "valves": "valve_events",
    "pressure": "pressure_samples",
    "force": "force_samples",
}


def read_folders(folders: list[Path], report: ReadReport) -> Iterator[Episode]:
    """Every valid episode of the session files under `folders`, in a fixed order:
    folders as given, campaign folders by path, files by name, episodes as recorded.
    Sources are named `<campaign folder>/<file>`, so the rows do not depend on where
    the recordings sit on disk."""
    for campaign_dir, _files in campaign_files(folders):
        yield from read_campaign(campaign_dir, report, base=campaign_dir.parent)


def campaign_files(folders: list[Path]) -> list[tuple[Path, list[tuple[Path, str]]]]:
    """The order `read_folders` reads in: each campaign folder with its session files and
    their source names (for a build that reads the files in parallel)."""
    out = []
    for folder in folders:
        for campaign_dir in sorted({p.parent for p in session_files(folder, depth=None)}):
            base = campaign_dir.parent
            out.append(
                (
                    campaign_dir,
                    [(p, p.relative_to(base).as_posix()) for p in session_files(campaign_dir)],
                )
            )
    return out


def read_campaign(folder: Path, report: ReadReport, base: Path) -> Iterator[Episode]:
    """One campaign folder's episodes; planned episodes found nowhere are reported."""
    seen: set[int] = set()
    for path in session_files(folder):
        for item in read_session(path, report, path.relative_to(base).as_posix()):
            seen.add(item.index)
            yield item
    report_missing(folder, report, base, seen)


def report_missing(folder: Path, report: ReadReport, base: Path, seen: set[int]) -> None:
    """Add to `report.missing` the planned episodes of the campaign `folder` found in none
    of its files, once its files are in `report` (`seen`: the valid episodes read)."""
    prefix = folder.relative_to(base).as_posix() + "/"
    mine = [f for f in report.files if f.file.startswith(prefix)]
    campaign = next((f.campaign for f in reversed(mine) if f.campaign), "")
    seen = seen | {lo.index for lo in report.left_out if lo.source.startswith(prefix)}
    planned = _planned_episodes(folder)
    if planned:
        name = campaign or folder.name
        damaged = [f.file for f in mine if f.problems]
        reason = (
            f"in no file: lost in the cut or damaged part of {', '.join(damaged)}"
            if damaged
            else "in no file: planned but not recorded (resume the campaign)"
        )
        report.missing += [
            LeftOut(f"{name}/{i}", prefix.rstrip("/"), reason, i)
            for i in range(planned)
            if i not in seen
        ]


def _planned_episodes(folder: Path) -> int:
    """Episodes the campaign plans (its campaign.yaml), 0 when unknown."""
    manifest = folder / "campaign.yaml"
    if not manifest.exists():
        return 0
    try:
        data = load_yaml(manifest)
    except Exception:
        return 0
    n = data.get("episodes") if isinstance(data, dict) else None
    return int(n) if isinstance(n, int) and not isinstance(n, bool) else 0


def read_session(path: Path, report: ReadReport, source: str) -> Iterator[Episode]:
    """The valid episodes of one session file, streamed chunk by chunk."""
    stream = McapStream(path)
    facts = stream.scan
    open_eps: dict[int, _Acc] = {}
    done: set[int] = set()
    file_report = FileReport(source, "", facts.size, False, "", "", 0)
    report.files.append(file_report)
    stem = path.stem
    session: dict[str, str] = {}
    labelled = False

    def episode_name(index: int, labels: dict[str, Any] | None) -> str:
        campaign = (labels or {}).get("campaign") or session.get("campaign") or path.parent.name
        return f"{campaign}/{stem}/{index}"

    def leave_out(index: int, labels: dict[str, Any] | None, reason: str) -> None:
        report.left_out.append(LeftOut(episode_name(index, labels), source, reason, index))

    for batch in stream:
        session = facts.metadata.get(fmt.METADATA_SESSION, {})
        version = version_problem(session)
        if version is not None:
            file_report.problems.append(version.text)
            labelled = True  # the version is the reason, not a lack of labels
            open_eps.clear()
            break
        topics = {cid: facts.channels[cid].topic for cid in batch if cid in facts.channels}
        bounds: list[dict[str, Any]] = []
        for cid, data in batch.items():
            if topics.get(cid) == fmt.TOPIC_EPISODES:
                for i in range(len(data)):
                    try:
                        bounds.append(msg.decode_boundary(data.payload(i)))
                    except Exception:
                        file_report.problems.append("an episode boundary cannot be decoded")
        bounds.sort(key=lambda b: b["start_ns"] if b["boundary"] == msg.BEGIN else b["end_ns"])
        for b in bounds:
            if b["boundary"] != msg.BEGIN:
                continue
            labelled = True
            eid = int(b["episode_id"])
            if eid in open_eps or eid in done:
                file_report.problems.append(f"episode {eid} begins twice")
                continue
            open_eps[eid] = _Acc(eid, {k: b[k] for k in LABEL_FIELDS})
        for cid, data in batch.items():
            kind = _TOPICS.get(topics.get(cid, ""))
            if kind is None or not len(data) or not open_eps:
                continue
            ch = facts.channels[cid]
            layout = layout_of(ch.topic, ch.metadata)
            assert layout is not None  # every kind of _TOPICS has a fixed layout
            decoded = decode_fixed(data, layout)
            _assign(open_eps.values(), kind, data, decoded.values)
            if decoded.n_bad:
                _count_bad(open_eps.values(), ch.topic, data.log_time[decoded.bad])
        for b in bounds:
            if b["boundary"] != msg.END:
                continue
            labelled = True
            eid = int(b["episode_id"])
            acc = open_eps.pop(eid, None)
            if acc is None:
                file_report.problems.append(f"episode {eid} ends without having begun")
                continue
            done.add(eid)
            acc.end = b
            ep, reason = _finish(
                acc,
                session,
                facts.channels,
                source,
                episode_name(eid, acc.labels),
                recording_chambers(facts.metadata),
            )
            if ep is None:
                leave_out(eid, acc.labels, reason)
                continue
            file_report.episodes += 1
            report.rates.setdefault(ep.imu_rate_hz, []).append(source)
            yield ep
    for eid, acc in open_eps.items():
        leave_out(
            eid, acc.labels, "cut before its closing boundary (the recording was cut or damaged)"
        )
    file_report.sha256 = facts.sha256
    file_report.complete = facts.complete
    file_report.problems += [p.text for p in facts.problems]
    file_report.campaign = session.get("campaign", "")
    file_report.campaign_id = session.get("campaign_id", "")
    file_report.rig_profile = session.get("rig_profile", "")
    file_report.rig_profile_sha256 = session.get("rig_profile_sha256", "")
    if not labelled and not facts.problems:
        file_report.problems.append("no episode boundaries: the recording carries no labels")
    elif not labelled:
        file_report.problems.append("no episode boundaries found before the damage")


def _count_bad(accs: Any, topic: str, t: np.ndarray) -> None:
    """Count, for each open episode, the undecodable messages inside its [start, end]."""
    for acc in accs:
        n = int(np.count_nonzero((t >= acc.labels["start_ns"]) & (t <= acc.labels["end_ns"])))
        if n:
            acc.undecodable[topic] = acc.undecodable.get(topic, 0) + n


def _assign(accs: Any, kind: str, data: ChannelMessages, decoded: np.ndarray) -> None:
    """Hand each open episode the messages inside its [start, end]: slices (no copy)
    when the log times are in order, as every writer we know writes them; masks if not."""
    lt = data.log_time
    ordered = len(lt) < 2 or bool(np.all(lt[1:] >= lt[:-1]))
    for acc in accs:
        lo, hi = acc.labels["start_ns"], acc.labels["end_ns"]
        if ordered:
            i0 = int(np.searchsorted(lt, lo, "left"))
            i1 = int(np.searchsorted(lt, hi, "right"))
            if i1 > i0:
                acc.parts.setdefault(kind, []).append(
                    (lt[i0:i1], data.sequence[i0:i1], decoded[i0:i1])
                )
            continue
        sel = (lt >= lo) & (lt <= hi)
        if sel.any():
            acc.parts.setdefault(kind, []).append((lt[sel], data.sequence[sel], decoded[sel]))


def _joined(acc: _Acc, kind: str) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    parts = acc.parts.get(kind)
    if not parts:
        return None
    if len(parts) == 1:
        return parts[0]
    return tuple(np.concatenate([p[i] for p in parts]) for i in range(3))  # type: ignore[return-value]


def _finish(
    acc: _Acc, session: dict[str, str], channels: dict, source: str, name: str, n_chambers: int
) -> tuple[Episode | None, str]:
    """Validate a closed episode and build it; (None, reason) when it is left out."""
    end, labels = acc.end or {}, acc.labels
    if acc.undecodable:
        what = ", ".join(f"{n} {topic}" for topic, n in sorted(acc.undecodable.items()))
        return None, f"{what} messages cannot be decoded (damaged payloads)"
    changed = [k for k in LABEL_FIELDS if end.get(k) != labels[k]]
    if changed:
        return None, f"labels differ between its begin and end: {', '.join(changed)}"
    bad = _label_problems(labels, n_chambers)
    if bad:
        return None, "labels missing or invalid: " + "; ".join(bad)
    joined = {kind: _joined(acc, kind) for kind in _COUNT_OF}
    for kind, key in _COUNT_OF.items():
        part = joined[kind]
        found = 0 if part is None else len(part[0])
        if key in COUNT_FIELDS and found != end.get(key, found):
            return None, f"{end[key]} {key.replace('_', ' ')} announced, {found} found"
    imu = joined["imu"]
    if imu is None or len(imu[0]) < 2:
        return None, "fewer than two IMU samples"
    t, seq, d = imu
    dt = np.diff(t)
    if np.any(dt <= 0):
        k = int(np.argmax(dt <= 0)) + 1
        return None, f"IMU time is not increasing at sample {k}"
    declared = _declared_rate(session, channels)
    measured = 1e9 / float(np.median(dt))
    if declared is None:
        return None, "the IMU rate is not declared (channel metadata rate_hz)"
    if abs(measured / declared - 1.0) > RATE_TOLERANCE:
        return None, f"IMU rate {measured:.1f} Hz measured, {declared:g} Hz declared"
    ds = np.diff(seq.astype(np.int64))
    # one contiguous float32 row per axis: what the Parquet list columns need
    imu_si = units.imu_si(d, np.float32)
    ep = Episode(
        episode_id=name,
        index=acc.index,
        source=source,
        labels=labels,
        rig_kind=session.get("rig_kind", ""),
        imu_rate_hz=declared,
        imu_t_ns=t,
        imu=imu_si,
        valve_t_ns=np.zeros(0, np.int64),
        valve_chamber=np.zeros(0, np.int8),
        valve_kind=np.zeros(0, np.uint8),
        valve_open=np.zeros(0, bool),
        dropped_samples=int(np.clip(ds - 1, 0, None).sum()),
        duplicated_samples=int((ds == 0).sum()),
        max_gap_ms=float(dt.max()) * 1e-6,
        flagged=bool(end.get("flagged", False)),
        rig_quality=str(end.get("quality_json", "")),
    )
    if joined["valves"] is not None:
        vt, _, vd = joined["valves"]
        ep.valve_t_ns = vt
        ep.valve_chamber = vd["chamber"].astype(np.int8)
        ep.valve_kind = msg.valve_from_proto(vd["valve"])
        ep.valve_open = vd["open"].astype(bool)
    if joined["pressure"] is not None:
        pt, _, pd = joined["pressure"]
        ep.pressure_t_ns = pt
        ep.pressure_kpa = units.pressure_kpa(pd)
    if joined["force"] is not None:
        ft, _, fd = joined["force"]
        ep.force_t_ns = ft
        ep.force_n = units.force_n(fd)
    return ep, ""


def _label_problems(labels: dict[str, Any], n_chambers: int) -> list[str]:
    """What is wrong with an episode's labels (`n_chambers`: its recording's actuator)."""
    out = []
    if labels.get("state") not in STATES:
        out.append(f"state {labels.get('state')!r} is not working or punctured")
    if not 1 <= int(labels.get("chamber", 0)) <= n_chambers:
        out.append(f"chamber {labels.get('chamber')!r} is not 1 to {n_chambers}")
    if not labels.get("protocol"):
        out.append("no protocol")
    if not labels.get("end_ns", 0) > labels.get("start_ns", 0):
        out.append("no episode start and end times")
    if (labels.get("state") == "punctured") != (labels.get("puncture_diameter_mm", 0) > 0):
        out.append("state and puncture diameter disagree")
    return out


def _declared_rate(session: dict[str, str], channels: dict) -> float | None:
    for ch in channels.values():
        if ch.topic == fmt.TOPIC_IMU and ch.metadata.get("rate_hz"):
            try:
                return float(ch.metadata["rate_hz"])
            except ValueError:
                return None
    try:
        return float(session["imu_rate_hz"])
    except (KeyError, ValueError):
        return None
