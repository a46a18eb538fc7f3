"""Reading one session file back: metadata, episodes (complete or not) and sample arrays.

Built on `mcap_scan.scan_mcap`, so it reads truncated files. Every payload is decoded
(`payloads`: one numpy view per sample channel, the protobuf runtime for the rest); an
episode holding a message that cannot be decoded is not complete, and says so.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from punctures.recorder import mcap_format as fmt
from punctures.recorder import messages as msg
from punctures.recorder.kinds import MAX_CHAMBERS, N_CHAMBERS, ProblemKind, ScanProblem
from punctures.recorder.mcap_scan import ChannelMessages, McapScan, scan_mcap
from punctures.recorder.payloads import decode_channel, undecodable

# Labels that must be equal in an episode's BEGIN and END boundaries.
LABEL_FIELDS = (
    "episode_id",
    "campaign",
    "protocol",
    "chamber",
    "state",
    "puncture_diameter_mm",
    "failed_chambers",
    "failed_diameters_mm",
    "contact",
    "rig_id",
    "repetition",
    "block",
    "block_name",
    "start_ns",
    "end_ns",
    "protocol_json",
    "condition_json",
)
COUNT_FIELDS = ("imu_samples", "pressure_samples", "force_samples", "valve_events")
TOPIC_OF_COUNT = {
    "imu_samples": fmt.TOPIC_IMU,
    "pressure_samples": fmt.TOPIC_PRESSURE,
    "force_samples": fmt.TOPIC_FORCE,
    "valve_events": fmt.TOPIC_VALVES,
}


@dataclass
class EpisodeRead:
    """One episode as found in a file."""

    episode_id: int
    labels: dict[str, Any]  # from BEGIN
    end: dict[str, Any] | None  # the END boundary, None when the episode was cut
    found: dict[str, int] = field(default_factory=dict)  # messages found in [start, end]
    problems: list[str] = field(default_factory=list)

    @property
    def complete(self) -> bool:
        """Closed by its END, labels agreeing, every announced message present."""
        return self.end is not None and not self.problems

    @property
    def quality(self) -> dict[str, Any]:
        """What the rig noticed about its link during the episode (END `quality_json`;
        empty when nothing, on the simulated rig, or when the episode was cut)."""
        text = self.end.get("quality_json", "") if self.end is not None else ""
        return json.loads(text) if text else {}

    @property
    def flagged(self) -> bool:
        """The rig flagged the episode: frames damaged or lost, samples missing."""
        return self.end is not None and bool(self.end.get("flagged", False))


@dataclass
class SessionRead:
    path: Path
    scan: McapScan
    session: dict[str, str]
    episodes: list[EpisodeRead]
    problems: list[str]  # boundary problems not tied to one episode
    undecodable: dict[str, int] = field(default_factory=dict)  # topic -> messages, outside episodes
    version: ScanProblem | None = None  # a recording format version this toolkit does not read

    def channel(self, topic: str) -> ChannelMessages | None:
        return self.scan.topic(topic)

    def imu(self) -> np.ndarray:
        """Decoded IMU messages (structured array, fields of `messages.IMU`)."""
        return decode_channel(self.channel(fmt.TOPIC_IMU), msg.IMU)


def version_problem(session: dict[str, str]) -> ScanProblem | None:
    """Why a recording's format version is not read, or None (no session metadata: not
    a recording of ours, which other checks report)."""
    version = session.get("format_version")
    if version is None or version in fmt.READABLE_FORMAT_VERSIONS:
        return None
    return ScanProblem(
        ProblemKind.UNSUPPORTED_VERSION,
        f"recording format version {version!r} is not one this toolkit reads (it reads "
        f"version {', '.join(fmt.READABLE_FORMAT_VERSIONS)}); read it with the "
        "softbot-punctures release that wrote it",
    )


def recording_chambers(metadata: dict[str, dict[str, str]]) -> int:
    """The chamber count of the actuator a recording was made on (a scan's metadata):
    its rig description's `n_chambers`; seven when the file names none (a cut file whose
    metadata was lost, or one written by another tool)."""
    try:
        rig = json.loads(metadata[fmt.METADATA_RIG]["description_json"])
        n = rig.get("n_chambers", N_CHAMBERS)
    except (KeyError, ValueError, AttributeError):
        return N_CHAMBERS
    return n if isinstance(n, int) and 1 <= n <= MAX_CHAMBERS else N_CHAMBERS


def read_session(path: str | Path) -> SessionRead:
    """Read a session file, whole or truncated, and pair its episode boundaries.

    A file of a recording format version this toolkit does not read comes back with
    `version` set and no episodes."""
    scan = scan_mcap(path)
    session = dict(scan.metadata.get(fmt.METADATA_SESSION, {}))
    version = version_problem(session)
    if version is not None:
        return SessionRead(Path(path), scan, session, [], [], version=version)
    problems: list[str] = []
    episodes: dict[int, EpisodeRead] = {}
    order: list[int] = []
    bounds = scan.topic(fmt.TOPIC_EPISODES)
    if bounds is not None:
        for i in range(len(bounds)):
            try:
                b = msg.decode_boundary(bounds.payload(i))
            except Exception:  # a protobuf decode error of one boundary
                problems.append(f"/episodes: boundary message {i} cannot be decoded")
                continue
            eid = int(b["episode_id"])
            if b["boundary"] == msg.BEGIN:
                if eid in episodes:
                    problems.append(f"episode {eid} begins twice in this file")
                    continue
                episodes[eid] = EpisodeRead(eid, {k: b[k] for k in LABEL_FIELDS}, None)
                order.append(eid)
            elif b["boundary"] == msg.END:
                ep = episodes.get(eid)
                if ep is None:
                    problems.append(f"episode {eid} ends without having begun")
                elif ep.end is not None:
                    problems.append(f"episode {eid} ends twice in this file")
                else:
                    ep.end = b
                    changed = [k for k in LABEL_FIELDS if b[k] != ep.labels[k]]
                    if changed:
                        ep.problems.append(
                            f"labels differ between its begin and end: {', '.join(changed)}"
                        )
    n_chambers = recording_chambers(scan.metadata)
    for ep in episodes.values():
        if not 1 <= int(ep.labels["chamber"]) <= n_chambers:
            ep.problems.append(
                f"chamber {ep.labels['chamber']} is not one of the actuator's {n_chambers}"
            )
    # count what each closed episode holds, by log time within [start, end]
    times = {}
    for topic in set(TOPIC_OF_COUNT.values()):
        ch = scan.topic(topic)
        times[topic] = np.sort(ch.log_time) if ch is not None else np.zeros(0, np.int64)
    for ep in episodes.values():
        start, end = ep.labels["start_ns"], ep.labels["end_ns"]
        for key, topic in TOPIC_OF_COUNT.items():
            t = times[topic]
            ep.found[key] = int(
                np.searchsorted(t, end, "right") - np.searchsorted(t, start, "left")
            )
        if ep.end is not None:
            for key in COUNT_FIELDS:
                if ep.found[key] != ep.end[key]:
                    ep.problems.append(
                        f"{ep.end[key]} {key.replace('_', ' ')} announced, {ep.found[key]} found"
                    )
    read = SessionRead(Path(path), scan, session, [episodes[e] for e in order], problems)
    _mark_undecodable(read)
    return read


def _mark_undecodable(read: SessionRead) -> None:
    """Name the undecodable messages of each episode (by log time in its window) as its
    problems; those outside every episode go to `read.undecodable`."""
    scan = read.scan
    windows = [(e, e.labels["start_ns"], e.labels["end_ns"]) for e in read.episodes]
    for cid, bad in undecodable(scan).items():
        if not bad.any():
            continue
        topic = scan.channels[cid].topic
        if topic == fmt.TOPIC_EPISODES:
            continue  # already named, one by one, above
        t = scan.messages[cid].log_time[bad]
        inside = np.zeros(len(t), bool)
        for ep, start, end in windows:
            here = (t >= start) & (t <= end)
            inside |= here
            if here.any():
                ep.problems.append(
                    f"{int(here.sum())} {topic} messages cannot be decoded "
                    f"(not valid {scan.schema_name(cid) or 'protobuf'})"
                )
        if (~inside).any():
            read.undecodable[topic] = int((~inside).sum())


def protocol_of(labels: dict[str, Any]) -> dict[str, Any]:
    return json.loads(labels["protocol_json"]) if labels.get("protocol_json") else {}
