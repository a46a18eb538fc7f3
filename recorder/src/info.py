"""`punctures recordings info`: what a recording holds, as `mcap info` and `ros2 bag info`
show it (duration, start and end, size, compression, messages per topic), with episodes.

One streaming pass of the scanner (`mcap_scan.McapStream`): nothing but the episode
boundaries is decoded, and a cut file is described up to its cut (its summary is
missing, so every figure is counted from the records read, not taken from a summary).
`recordings check` says what is wrong; this says what is there.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from datetime import UTC, datetime, timedelta
from pathlib import Path
from typing import Any

from punctures.errors import InvalidInput
from punctures.recorder import mcap_format as fmt
from punctures.recorder import messages as msg
from punctures.recorder.campaign_dir import session_files
from punctures.recorder.check import id_ranges
from punctures.recorder.mcap_scan import McapStream


@dataclass
class TopicInfo:
    topic: str
    schema: str
    message_encoding: str
    messages: int
    rate_hz: float | None  # messages over the file's duration


@dataclass
class FileInfo:
    file: str
    bytes: int
    whole: bool  # has its summary and footer
    problems: list[str]  # why the scan stopped or what it skipped
    library: str
    format_version: str  # of the recording format (punctures.session metadata)
    created_utc: str  # when the session was written (host clock)
    start_ns: int | None  # first and last message time (rig clock)
    end_ns: int | None
    log_time_offset_ns: int  # MCAP log time - rig time: 0 before format 2 (rig-clock logs)
    duration_s: float
    messages: int
    chunks: int
    compression: dict[str, int]  # chunks per compression ("" is none)
    chunk_bytes: int  # the chunks' records as stored
    uncompressed_bytes: int
    topics: list[TopicInfo]
    episodes_complete: int
    episodes_incomplete: int
    episode_ids: str  # complete episodes, as ranges
    attachments: list[str]
    metadata: list[str]
    statistics_agree: bool | None  # summary's counts == counted; None: no summary


@dataclass
class Info:
    path: str
    files: list[FileInfo] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        files = [asdict(f) for f in self.files]
        return {
            "path": self.path,
            "files": files,
            "total": {
                "bytes": sum(f.bytes for f in self.files),
                "messages": sum(f.messages for f in self.files),
                "episodes_complete": sum(f.episodes_complete for f in self.files),
                "duration_s": round(sum(f.duration_s for f in self.files), 6),
            },
        }


def file_info(path: Path) -> FileInfo:
    """One file, in one pass (see module docstring)."""
    stream = McapStream(path)
    scan = stream.scan
    begun: set[int] = set()
    ended: set[int] = set()
    for batch in stream:
        for cid in scan.topic_ids(fmt.TOPIC_EPISODES):
            data = batch.get(cid)
            for i in range(len(data) if data is not None else 0):
                try:
                    b = msg.decode_boundary(data.payload(i))  # type: ignore[union-attr]
                except Exception:  # an undecodable boundary: `recordings check` names it
                    continue
                (begun if b["boundary"] == msg.BEGIN else ended).add(int(b["episode_id"]))
    if not scan.is_mcap:
        raise InvalidInput(str(path), f"{scan.problems[0].text}; give an MCAP recording")
    duration = (
        (scan.end_ns - scan.start_ns) * 1e-9
        if scan.start_ns is not None and scan.end_ns is not None
        else 0.0
    )
    topics = [
        TopicInfo(
            ch.topic,
            scan.schema_name(cid),
            ch.message_encoding,
            scan.message_counts.get(cid, 0),
            round(scan.message_counts.get(cid, 0) / duration, 3) if duration > 0 else None,
        )
        for cid, ch in sorted(scan.channels.items())
    ]
    stats = scan.statistics
    session = scan.metadata.get(fmt.METADATA_SESSION, {})
    complete = sorted(begun & ended)
    return FileInfo(
        file=str(path),
        bytes=scan.size,
        whole=scan.complete,
        problems=[p.text for p in scan.problems],
        library=scan.library,
        format_version=session.get("format_version", ""),
        created_utc=session.get("created_utc", ""),
        start_ns=scan.start_ns,
        end_ns=scan.end_ns,
        log_time_offset_ns=scan.clock_offset_ns,
        duration_s=round(duration, 9),
        messages=sum(scan.message_counts.values()),
        chunks=scan.chunks,
        compression=dict(scan.compression),
        chunk_bytes=scan.chunk_bytes,
        uncompressed_bytes=scan.chunk_uncompressed_bytes,
        topics=topics,
        episodes_complete=len(complete),
        episodes_incomplete=len(begun - ended),
        episode_ids=id_ranges(complete),
        attachments=sorted(scan.attachments),
        metadata=sorted(scan.metadata),
        statistics_agree=None
        if stats is None
        else {k: v for k, v in stats.channel_message_counts.items() if v}
        == {k: v for k, v in scan.message_counts.items() if v},
    )


def recording_info(path: str | Path) -> Info:
    """A session file, or every session file of a campaign folder (or of the campaign
    folders inside it)."""
    p = Path(path)
    if p.is_file():
        return Info(str(p), [file_info(p)])
    if not p.is_dir():
        raise InvalidInput("PATH", f"{p} does not exist; give a session .mcap file or a folder")
    files = session_files(p) or session_files(p, depth=None)
    if not files:
        raise InvalidInput("PATH", f"{p} holds no recordings (no {fmt.SESSION_GLOB} files)")
    return Info(str(p), [file_info(f) for f in files])


def format_info(info: Info) -> str:
    """The human-readable description, one block per file, then totals for a folder."""
    lines: list[str] = []
    for f in info.files:
        lines.append(f"{f.file}")
        state = "whole" if f.whole else "cut: " + "; ".join(f.problems)
        lines.append(f"  size:        {_size(f.bytes)} ({state})")
        version = f", recording format {f.format_version}" if f.format_version else ""
        lines.append(f"  library:     {f.library or '?'}{version}")
        if f.created_utc:
            lines.append(f"  created:     {f.created_utc} (host clock, UTC)")
        if f.start_ns is not None and f.end_ns is not None:
            for what, when_ns in (("start", f.start_ns), ("end", f.end_ns)):
                wall = f" = {_utc(when_ns + f.log_time_offset_ns)} (log time)"
                lines.append(
                    f"  {what + ':':<12} {when_ns * 1e-9:.6f} s (rig clock)"
                    f"{wall if f.log_time_offset_ns else ''}"
                )
        lines.append(f"  duration:    {f.duration_s:.3f} s")
        kinds = ", ".join(f"{k or 'none'}: {n}" for k, n in sorted(f.compression.items()))
        ratio = f", {f.chunk_bytes / f.uncompressed_bytes:.0%}" if f.uncompressed_bytes else ""
        lines.append(
            f"  chunks:      {f.chunks} ({kinds or 'none'}; {_size(f.chunk_bytes)} of "
            f"{_size(f.uncompressed_bytes)} uncompressed{ratio})"
        )
        ids = f" (ids {f.episode_ids})" if f.episode_ids else ""
        lines.append(
            f"  episodes:    {f.episodes_complete} complete, {f.episodes_incomplete} "
            f"incomplete{ids}"
        )
        lines.append(f"  messages:    {f.messages:,}")
        width = max((len(t.topic) for t in f.topics), default=0)
        schema_width = max((len(t.schema) for t in f.topics), default=0)
        lines.append("  channels:")
        for t in f.topics:
            rate = f" ({t.rate_hz:g} Hz)" if t.rate_hz else ""
            lines.append(
                f"    {t.topic:<{width}}  {t.schema:<{schema_width}}  {t.messages:>10,} msgs{rate}"
            )
        lines.append(f"  attachments: {', '.join(f.attachments) or 'none'}")
        lines.append(f"  metadata:    {', '.join(f.metadata) or 'none'}")
    if len(info.files) > 1:
        d = info.to_dict()["total"]
        lines.append(
            f"total: {len(info.files)} files, {_size(d['bytes'])}, {d['messages']:,} messages, "
            f"{d['episodes_complete']} complete episodes, {d['duration_s']:.3f} s"
        )
    return "\n".join(lines)


def _size(n: int) -> str:
    if n < 1024:
        return f"{n} B"
    value = float(n)
    for unit in ("KiB", "MiB", "GiB"):
        value /= 1024
        if value < 1024 or unit == "GiB":
            break
    return f"{value:.1f} {unit}"


def _utc(t_ns: int) -> str:
    """A log time (ns since 1970 UTC) to the microsecond, ISO 8601."""
    seconds, ns = divmod(t_ns, 1_000_000_000)
    when = datetime.fromtimestamp(seconds, tz=UTC) + timedelta(microseconds=ns // 1000)
    return when.strftime("%Y-%m-%dT%H:%M:%S.%fZ")
