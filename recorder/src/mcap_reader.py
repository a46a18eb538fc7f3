"""A front-to-back MCAP scanner that reads whole and truncated files alike.

A recording cut by a crash has no summary section, so index-based readers refuse it; this
scanner walks the records from the start, keeps every whole record, and says where and
why it stopped (a `kinds.ScanProblem`: its kind for code, a sentence for people).
Messages come back per channel as numpy arrays (log time, sequence and, when a channel's
payloads all have one size, an (n, size) uint8 payload matrix), which is what a
vectorised decoder of the fixed-layout messages (`messages.FixedLayout.decode`) needs.
It reads any MCAP file (unknown opcodes are skipped, zstd/lz4/uncompressed chunks), not
only ours.
"""

from __future__ import annotations

import struct
import zlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from punctures.recorder import mcap_format as fmt
from punctures.recorder.kinds import ProblemKind, ScanProblem


@dataclass
class Schema:
    id: int
    name: str
    encoding: str
    data: bytes


@dataclass
class Channel:
    id: int
    schema_id: int
    topic: str
    message_encoding: str
    metadata: dict[str, str]


@dataclass
class ChannelMessages:
    """All messages of one channel in file order."""

    log_time: np.ndarray  # int64 ns
    sequence: np.ndarray  # uint32
    payloads: np.ndarray | list[bytes]  # (n, size) uint8 when all payloads have one size

    def __len__(self) -> int:
        return len(self.log_time)

    def payload(self, i: int) -> bytes:
        p = self.payloads[i]
        return p.tobytes() if isinstance(p, np.ndarray) else p


@dataclass
class McapScan:
    """What a scan found: records up to the first damage, and whether the file is whole."""

    path: Path
    size: int
    library: str = ""
    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    attachments: dict[str, tuple[str, bytes]] = field(default_factory=dict)
    messages: dict[int, ChannelMessages] = field(default_factory=dict)
    chunks: int = 0
    has_summary: bool = False  # Data End, summary and Footer were all found
    readable_bytes: int = 0  # end of the last whole record
    problem: ScanProblem | None = None  # why the scan stopped early or skipped data (last)

    @property
    def is_mcap(self) -> bool:
        """False when the file does not start with the MCAP magic."""
        return self.problem is None or self.problem.kind is not ProblemKind.NOT_MCAP

    def topic(self, topic: str) -> ChannelMessages | None:
        for cid, ch in self.channels.items():
            if ch.topic == topic:
                return self.messages.get(cid, _EMPTY)
        return None


_EMPTY = ChannelMessages(np.zeros(0, np.int64), np.zeros(0, np.uint32), [])


class _Cursor:
    def __init__(self, buf: bytes | memoryview, pos: int = 0) -> None:
        self.buf = buf
        self.pos = pos

    def u16(self) -> int:
        (v,) = struct.unpack_from("<H", self.buf, self.pos)
        self.pos += 2
        return v

    def u32(self) -> int:
        (v,) = struct.unpack_from("<I", self.buf, self.pos)
        self.pos += 4
        return v

    def u64(self) -> int:
        (v,) = struct.unpack_from("<Q", self.buf, self.pos)
        self.pos += 8
        return v

    def blob(self, n: int) -> bytes:
        if self.pos + n > len(self.buf):
            raise ValueError("field runs past its record")
        v = bytes(self.buf[self.pos : self.pos + n])
        self.pos += n
        return v

    def text(self) -> str:
        return self.blob(self.u32()).decode("utf-8")

    def str_map(self) -> dict[str, str]:
        end = self.pos + 4 + self.u32()
        out: dict[str, str] = {}
        while self.pos < end:
            key = self.text()
            out[key] = self.text()
        return out


def _decompress(compression: str, data: bytes, size: int) -> bytes:
    if compression == "":
        return data
    if compression == "zstd":
        import zstandard

        return zstandard.ZstdDecompressor().decompress(data, max_output_size=size)
    if compression == "lz4":
        import lz4.frame

        return lz4.frame.decompress(data)
    raise ValueError(f"unknown chunk compression {compression!r}")


class _Collector:
    """Gathers message records (by offset into a buffer) and turns them into arrays."""

    def __init__(self) -> None:
        self.parts: dict[int, list[tuple[np.ndarray, np.ndarray, np.ndarray | list[bytes]]]] = {}

    def add_buffer(
        self, buf: bytes, offsets: list[int], lengths: list[int], chans: list[int]
    ) -> None:
        if not offsets:
            return
        arr = np.frombuffer(buf, dtype=np.uint8)
        offs = np.asarray(offsets, np.int64)
        lens = np.asarray(lengths, np.int64)
        ch = np.asarray(chans, np.int64)
        for cid in np.unique(ch):
            sel = ch == cid
            o, ln = offs[sel], lens[sel]
            if np.all(ln == ln[0]):
                rec = arr[o[:, None] + np.arange(9 + int(ln[0]))]
                seq = rec[:, 11:15].copy().view("<u4").reshape(-1)
                log = rec[:, 15:23].copy().view("<u8").reshape(-1).astype(np.int64)
                payload: np.ndarray | list[bytes] = rec[:, 31:]
            else:
                seq = np.array([struct.unpack_from("<I", buf, x + 11)[0] for x in o], np.uint32)
                log = np.array([struct.unpack_from("<Q", buf, x + 15)[0] for x in o], np.int64)
                payload = [bytes(buf[x + 31 : x + 9 + n]) for x, n in zip(o, ln, strict=True)]
            self.parts.setdefault(int(cid), []).append((log, seq, payload))

    def finish(self) -> dict[int, ChannelMessages]:
        out: dict[int, ChannelMessages] = {}
        for cid, parts in self.parts.items():
            log = np.concatenate([p[0] for p in parts])
            seq = np.concatenate([p[1] for p in parts])
            mats = [p[2] for p in parts]
            arrays = [m for m in mats if isinstance(m, np.ndarray)]
            payloads: np.ndarray | list[bytes]
            if len(arrays) == len(mats) and len({m.shape[1] for m in arrays}) == 1:
                payloads = np.concatenate(arrays)
            else:
                payloads = []
                for m in mats:
                    payloads += [r.tobytes() for r in m] if isinstance(m, np.ndarray) else m
            out[cid] = ChannelMessages(log, seq, payloads)
        return out


def _walk(buf: bytes, start: int, end: int, scan: McapScan, col: _Collector, top: bool) -> int:
    """Walk records in buf[start:end]; return the end of the last whole record."""
    pos = start
    offsets: list[int] = []
    lengths: list[int] = []
    chans: list[int] = []
    in_summary = False
    try:
        while pos + 9 <= end:
            op, ln = struct.unpack_from("<BQ", buf, pos)
            body = pos + 9
            if body + ln > end:
                scan.problem = (
                    ScanProblem(
                        ProblemKind.TRUNCATED, f"record at byte {pos} is cut off (file truncated)"
                    )
                    if top
                    else ScanProblem(
                        ProblemKind.CHUNK_RECORD_CUT,
                        f"a record inside the chunk at byte {pos} is cut off",
                    )
                )
                break
            if op == fmt.OP_MESSAGE and not in_summary:
                offsets.append(pos)
                lengths.append(ln)
                (cid,) = struct.unpack_from("<H", buf, body)
                chans.append(cid)
            elif in_summary:
                if op == fmt.OP_FOOTER:
                    if buf[body + ln : body + ln + 8] == fmt.MAGIC:
                        scan.has_summary = True
                    else:
                        scan.problem = ScanProblem(
                            ProblemKind.BAD_FOOTER, "footer is not followed by the closing magic"
                        )
                    pos = body + ln
                    break
            elif op == fmt.OP_HEADER:
                c = _Cursor(buf, body)
                c.text()
                scan.library = c.text()
            elif op == fmt.OP_SCHEMA:
                c = _Cursor(buf, body)
                sid = c.u16()
                name, encoding = c.text(), c.text()
                scan.schemas[sid] = Schema(sid, name, encoding, c.blob(c.u32()))
            elif op == fmt.OP_CHANNEL:
                c = _Cursor(buf, body)
                cid, sid = c.u16(), c.u16()
                topic, enc = c.text(), c.text()
                scan.channels[cid] = Channel(cid, sid, topic, enc, c.str_map())
            elif op == fmt.OP_METADATA:
                c = _Cursor(buf, body)
                name = c.text()
                scan.metadata[name] = c.str_map()
            elif op == fmt.OP_ATTACHMENT:
                c = _Cursor(buf, body)
                c.u64(), c.u64()
                name, media = c.text(), c.text()
                data = c.blob(c.u64())
                (crc,) = struct.unpack_from("<I", buf, c.pos)
                if crc and crc != zlib.crc32(buf[body : c.pos]):
                    scan.problem = ScanProblem(
                        ProblemKind.CORRUPT_ATTACHMENT, f"attachment {name!r} fails its CRC"
                    )
                else:
                    scan.attachments[name] = (media, data)
            elif op == fmt.OP_CHUNK and top:
                c = _Cursor(buf, body)
                c.u64(), c.u64()
                usize, ucrc = c.u64(), c.u32()
                compression = c.text()
                data = c.blob(c.u64())
                try:
                    inner = _decompress(compression, data, usize)
                except Exception as err:  # any codec error is damage of this chunk
                    scan.problem = ScanProblem(
                        ProblemKind.CORRUPT_CHUNK,
                        f"chunk at byte {pos} cannot be decompressed: {err}",
                    )
                    inner = None
                if inner is not None and ucrc and zlib.crc32(inner) != ucrc:
                    scan.problem = ScanProblem(
                        ProblemKind.CORRUPT_CHUNK, f"chunk at byte {pos} fails its CRC"
                    )
                    inner = None
                if inner is not None:
                    _walk(inner, 0, len(inner), scan, col, top=False)
                    scan.chunks += 1
            elif op == fmt.OP_DATA_END and top:
                in_summary = True
            pos = body + ln
    except (struct.error, ValueError, UnicodeDecodeError) as err:
        scan.problem = ScanProblem(
            ProblemKind.MALFORMED_RECORD, f"malformed record at byte {pos}: {err}"
        )
    col.add_buffer(buf, offsets, lengths, chans)
    return pos


def scan_mcap(path: str | Path) -> McapScan:
    """Read every whole record of an MCAP file, truncated or not (see module docstring)."""
    p = Path(path)
    buf = p.read_bytes()
    scan = McapScan(path=p, size=len(buf))
    if buf[:8] != fmt.MAGIC:
        scan.problem = ScanProblem(ProblemKind.NOT_MCAP, "not an MCAP file (no magic at the start)")
        return scan
    col = _Collector()
    scan.readable_bytes = _walk(buf, 8, len(buf), scan, col, top=True)
    scan.messages = col.finish()
    if not scan.has_summary and scan.problem is None:
        scan.problem = ScanProblem(
            ProblemKind.CUT, "file ends without its summary and footer (recording was cut)"
        )
    return scan
