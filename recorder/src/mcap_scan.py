"""The one MCAP scanner: front to back, streaming, vectorised, whole or cut files alike.

Every reader of recordings goes through it: `recordings check` and `recordings info`,
the datasets build, the viewer, the simulator's fit. Why not the stock `mcap` reader:
it decodes one message per Python call, and a campaign has millions of IMU messages;
its seeking reader also refuses a file cut by a crash, which has no summary.

How: the top level of a file is walked record by record from the front (a cut file has
no summary, so the front is the only way in; the top level holds only a few records per
episode, so this loop is short). Records are parsed by `mcap_records`. Every byte read is
fed to sha256, so the catalog's source checksum costs no second read. Inside a chunk,
where the messages are, records are located without a Python loop per message
(`mcap_chunks`):

- when the writer added Message Index records after the chunk (ours and the stock
  `mcap` writer do), their offsets are the record positions;
- otherwise (files written before they were) every byte equal to the Message opcode is
  a candidate record start, each candidate's length gives its successor, and pointer
  doubling follows the chain from the chunk's first record in log2(n) numpy steps. The
  chain must end exactly at the chunk's end; if it does not (a Schema or Channel record
  inside the chunk, an opcode we do not know) the chunk is walked record by record.

`McapStream` yields the messages one batch of chunks at a time (per channel: log time,
sequence and payload arrays, `ChannelMessages`) while its `scan` (an `McapScan`, the one
result type) fills in; `scan_mcap` keeps every message of the file in `scan.messages`.
Times: the messages' times come out on the rig clock. A recording of format version 2
logs on the wall clock and says by how much it is ahead in its `punctures.clock` metadata
record (written before its first chunk); the scanner takes that offset off every log
time (`McapScan.clock_offset_ns`), so every reader works on the rig clock the episode
boundaries use, for old files (offset 0) and new alike.

Damage is a `kinds.ScanProblem` (a `ProblemKind` for code, a sentence for people); the
walk goes on where it can and keeps every whole chunk before a cut.
"""

from __future__ import annotations

import hashlib
import zlib
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import BinaryIO

import numpy as np

from punctures.recorder import mcap_format as fmt
from punctures.recorder import mcap_records as rec
from punctures.recorder.kinds import ProblemKind, ScanProblem
from punctures.recorder.mcap_chunks import (
    ChannelMessages,
    chain_positions,
    concat,
    decompress,
    group_messages,
    record_lengths,
    walk_records,
)
from punctures.recorder.mcap_records import Op

READ_BLOCK = 1 << 20  # bytes hashed per read when skipping
BATCH_BYTES = 4 << 20  # decompressed chunk bytes handled by one round of numpy calls
MCAP_VERSION = "0"  # the MCAP major version in the magic, the only one published


@dataclass
class McapScan:
    """What a scan found; final once the file has been walked to its end.

    `messages` is filled by `scan_mcap` (the whole file) and stays empty for a
    `McapStream`, whose batches are the messages. Counts, times and chunk facts are
    gathered as the walk goes, so they hold for a cut file too (its summary is missing).
    """

    path: Path
    size: int
    header: rec.Header | None = None
    schemas: dict[int, rec.Schema] = field(default_factory=dict)
    channels: dict[int, rec.Channel] = field(default_factory=dict)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    attachments: dict[str, rec.Attachment] = field(default_factory=dict)
    statistics: rec.Statistics | None = None  # from the summary, when the file has one
    problems: list[ScanProblem] = field(default_factory=list)  # in file order
    chunks: int = 0  # whole chunks read
    compression: dict[str, int] = field(default_factory=dict)  # chunks per compression
    chunk_bytes: int = 0  # their compressed records
    chunk_uncompressed_bytes: int = 0
    message_counts: dict[int, int] = field(default_factory=dict)  # per channel id
    start_ns: int | None = None  # smallest and largest message time read (rig clock)
    end_ns: int | None = None
    clock_offset_ns: int = 0  # MCAP log time - rig time (`punctures.clock`; 0 before v2)
    complete: bool = False  # Data End, summary, Footer and the closing magic were found
    readable_bytes: int = 0  # end of the last whole top-level record
    sha256: str = ""  # of the whole file
    messages: dict[int, ChannelMessages] = field(default_factory=dict)

    @property
    def is_mcap(self) -> bool:
        """False when the file is not MCAP (or a version of it this scanner does not read)."""
        return not any(
            p.kind in (ProblemKind.NOT_MCAP, ProblemKind.UNSUPPORTED_VERSION) for p in self.problems
        )

    @property
    def library(self) -> str:
        return self.header.library if self.header is not None else ""

    def topic_ids(self, topic: str) -> list[int]:
        return [c.id for c in self.channels.values() if c.topic == topic]

    def channel_of(self, topic: str) -> rec.Channel | None:
        return next((c for c in self.channels.values() if c.topic == topic), None)

    def schema_name(self, channel_id: int) -> str:
        ch = self.channels.get(channel_id)
        schema = self.schemas.get(ch.schema_id) if ch is not None else None
        return schema.name if schema is not None else ""

    def topic(self, topic: str) -> ChannelMessages | None:
        """The messages of `topic` (`scan_mcap` only); None when no channel has it."""
        ids = self.topic_ids(topic)
        return self.messages.get(ids[0], _empty()) if ids else None

    def damage(self) -> list[ScanProblem]:
        """Problems that are damage: all of them in a whole file; in a cut one, all but
        the cut itself (a crash's normal trace: the file ends early, or mid-record)."""
        if self.complete:
            return list(self.problems)
        return [p for p in self.problems if p.kind not in CUT_KINDS]


CUT_KINDS = frozenset({ProblemKind.CUT, ProblemKind.TRUNCATED, ProblemKind.CHUNK_RECORD_CUT})
"""What a file cut by a crash shows: it ends early, or its last record is cut off (a
record cut inside a chunk has always been counted with them)."""


def _empty() -> ChannelMessages:
    return ChannelMessages(np.zeros(0, np.int64), np.zeros(0, np.uint32), [])


class _HashingReader:
    """Reads a file front to back, hashing every byte exactly once."""

    def __init__(self, fh: BinaryIO) -> None:
        self.fh = fh
        self.pos = 0
        self.hash = hashlib.sha256()

    def read(self, n: int) -> bytes:
        data = self.fh.read(n)
        self.hash.update(data)
        self.pos += len(data)
        return data

    def skip_to_end(self) -> None:
        while self.read(READ_BLOCK):
            pass


@dataclass
class _OpenChunk:
    inner: bytes  # decompressed, CRC checked
    start: int  # byte offset of the Chunk record in the file
    index: np.ndarray | None  # its Message Index offsets (sorted uint64, as stored), or None


class _Batch:
    """Consecutive chunks handled together: the records of chunks laid end to end are
    still one valid record sequence, so one chain and one grouping serve them all and
    the per-call cost of numpy is paid once per few megabytes, not once per chunk."""

    def __init__(self) -> None:
        self.chunks: list[_OpenChunk] = []
        self.size = 0

    def add(self, chunk: _OpenChunk | None) -> None:
        if chunk is not None:
            self.chunks.append(chunk)
            self.size += len(chunk.inner)

    def flush(self, stream: McapStream) -> Iterator[dict[int, ChannelMessages]]:
        chunks, self.chunks, self.size = self.chunks, [], 0
        if not chunks:
            return
        big = chunks[0].inner if len(chunks) == 1 else b"".join(c.inner for c in chunks)
        arr = np.frombuffer(big, np.uint8)
        found = None
        if all(c.index is None for c in chunks):
            found = chain_positions(arr)
        else:
            found = _tiling(arr, chunks)
        if found is None:  # one chunk at a time: an odd writer, a damaged index, old files
            offs, lens, base = [], [], 0
            for c in chunks:
                if c.index is not None:
                    f = stream._indexed(c)
                else:
                    f = chain_positions(np.frombuffer(c.inner, np.uint8))
                    f = f or stream._slow(c.inner, c.start)
                if f is not None:
                    offs.append(f[0] + base)
                    lens.append(f[1])
                base += len(c.inner)
            if not offs:
                return
            found = np.concatenate(offs), np.concatenate(lens)
        batch = group_messages(big, *found)
        offset = stream.scan.clock_offset_ns
        if offset:
            for m in batch.values():
                m.log_time -= offset
        stream._count(batch)
        yield batch


class McapStream:
    """Iterate the messages of one MCAP file, a batch of chunks at a time.

    `scan` fills in as the walk goes (channels before the chunks that use them); after
    iteration its problems, counts, `complete` and `sha256` are final.
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.scan = McapScan(self.path, self.path.stat().st_size)

    def __iter__(self) -> Iterator[dict[int, ChannelMessages]]:
        scan = self.scan
        with open(self.path, "rb") as fh:
            r = _HashingReader(fh)
            try:
                yield from self._walk(r)
            finally:
                r.skip_to_end()
                scan.sha256 = r.hash.hexdigest()

    def _problem(self, kind: ProblemKind, text: str) -> None:
        self.scan.problems.append(ScanProblem(kind, text))

    def _count(self, batch: dict[int, ChannelMessages]) -> None:
        scan = self.scan
        for cid, m in batch.items():
            scan.message_counts[cid] = scan.message_counts.get(cid, 0) + len(m)
            if len(m):
                lo, hi = int(m.log_time.min()), int(m.log_time.max())
                scan.start_ns = lo if scan.start_ns is None else min(scan.start_ns, lo)
                scan.end_ns = hi if scan.end_ns is None else max(scan.end_ns, hi)

    def _walk(self, r: _HashingReader) -> Iterator[dict[int, ChannelMessages]]:
        scan = self.scan
        magic = r.read(8)
        if magic[:5] != rec.MAGIC[:5] or magic[6:] != rec.MAGIC[6:]:
            self._problem(ProblemKind.NOT_MCAP, "not an MCAP file (no magic at the start)")
            return
        if magic != rec.MAGIC:
            version = chr(magic[5]) if 32 < magic[5] < 127 else f"byte {magic[5]:#04x}"
            self._problem(
                ProblemKind.UNSUPPORTED_VERSION,
                f"MCAP version {version} is not read by this toolkit (it reads MCAP version "
                f"{MCAP_VERSION}); convert the file with the `mcap` CLI of that version",
            )
            return
        pending: tuple[bytes, int] | None = None  # a chunk waiting for its message indexes
        index_offsets: list[np.ndarray] = []
        loose: list[bytes] = []  # Message records outside chunks (unchunked writers)
        batch = _Batch()
        in_summary = False
        scan.readable_bytes = 8
        while True:
            start = r.pos
            head = r.read(9)
            op = head[0] if head else -1
            if pending is not None and not (op == Op.MESSAGE_INDEX and len(head) == 9):
                batch.add(self._chunk(*pending, index_offsets))
                pending, index_offsets = None, []
            if loose and op != Op.MESSAGE:
                batch.add(_OpenChunk(b"".join(loose), start, None))
                loose = []
            if batch.size >= BATCH_BYTES:
                yield from batch.flush(self)
            if len(head) < 9:
                what = "file ends without its summary and footer (recording was cut)"
                if head:
                    what = f"record at byte {start} is cut off (file truncated)"
                self._problem(ProblemKind.CUT if not head else ProblemKind.TRUNCATED, what)
                break
            op, ln = rec.RECORD_HEAD.unpack(head)
            if ln > scan.size - r.pos:
                self._problem(
                    ProblemKind.TRUNCATED, f"record at byte {start} is cut off (file truncated)"
                )
                break
            body = r.read(ln)
            scan.readable_bytes = r.pos
            if op == Op.FOOTER:
                if r.read(8) == rec.MAGIC:
                    scan.complete = True
                    scan.readable_bytes = r.pos
                else:
                    self._problem(
                        ProblemKind.BAD_FOOTER, "footer is not followed by the closing magic"
                    )
                break
            if op == Op.DATA_END:
                in_summary = True
                continue
            try:
                if in_summary:
                    if op == Op.STATISTICS:
                        scan.statistics = rec.Statistics.parse(body)
                    continue  # the rest of the summary repeats what the data section held
                if op == Op.MESSAGE_INDEX and pending is not None:
                    index_offsets.append(rec.MessageIndex.parse(body).offsets())
                elif op == Op.CHUNK:
                    pending = (body, start)
                elif op == Op.MESSAGE:
                    if ln < rec.MESSAGE_HEADER_SIZE - 9:
                        raise rec.RecordError("a message shorter than its fields")
                    loose.append(head + body)
                else:
                    self._top_record(op, body)
            except rec.RecordError as err:
                self._problem(
                    ProblemKind.MALFORMED_RECORD, f"malformed record at byte {start}: {err}"
                )
        if pending is not None:
            batch.add(self._chunk(*pending, index_offsets))
        if loose:
            batch.add(_OpenChunk(b"".join(loose), r.pos, None))
        yield from batch.flush(self)

    def _top_record(self, op: int, body: bytes) -> None:
        """A Header, Schema, Channel, Metadata or Attachment record; others are skipped."""
        scan = self.scan
        if op == Op.HEADER:
            scan.header = rec.Header.parse(body)
        elif op == Op.SCHEMA:
            schema = rec.Schema.parse(body)
            scan.schemas[schema.id] = schema
        elif op == Op.CHANNEL:
            channel = rec.Channel.parse(body)
            scan.channels[channel.id] = channel
        elif op == Op.METADATA:
            meta = rec.Metadata.parse(body)
            scan.metadata[meta.name] = meta.metadata
            if meta.name == fmt.METADATA_CLOCK:
                scan.clock_offset_ns = _clock_offset(meta.metadata)
        elif op == Op.ATTACHMENT:
            att = rec.Attachment.parse(body)
            if att.crc_ok:
                scan.attachments[att.name] = att
            else:
                self._problem(
                    ProblemKind.CORRUPT_ATTACHMENT, f"attachment {att.name!r} fails its CRC"
                )

    def _chunk(self, body: bytes, start: int, index_offsets: list[np.ndarray]) -> _OpenChunk | None:
        """Decompress and check one chunk; record positions from its message indexes
        (or None: found later by the chain over the whole batch)."""
        scan = self.scan
        try:
            chunk = rec.Chunk.parse(body)
            inner = decompress(chunk.compression, chunk.records, chunk.uncompressed_size)
        except Exception as err:  # any codec error is damage of this one chunk
            self._problem(ProblemKind.CORRUPT_CHUNK, f"chunk at byte {start} cannot be read: {err}")
            return None
        if chunk.uncompressed_crc and zlib.crc32(inner) != chunk.uncompressed_crc:
            self._problem(
                ProblemKind.CORRUPT_CHUNK, f"chunk at byte {start} fails its CRC (damaged data)"
            )
            return None
        scan.chunks += 1
        scan.compression[chunk.compression] = scan.compression.get(chunk.compression, 0) + 1
        scan.chunk_bytes += len(chunk.records)
        scan.chunk_uncompressed_bytes += len(inner)
        raw = np.sort(np.concatenate(index_offsets)) if index_offsets else None
        return _OpenChunk(inner, start, raw)  # a repeated offset fails the checks

    def _indexed(self, c: _OpenChunk) -> tuple[np.ndarray, np.ndarray] | None:
        """Record positions of one chunk from its Message Index offsets, checked against
        the chunk (records between them read, `_between`), else by walking it."""
        raw = c.index
        arr = np.frombuffer(c.inner, np.uint8)
        if raw is not None and len(raw) and int(raw[-1]) + 9 <= len(arr):  # uint64: no < 0
            offs = raw.astype(np.int64)
            lens = record_lengths(arr, offs).astype(np.int64)
            if self._between(c.inner, offs, lens):
                return offs, lens
        return self._slow(c.inner, c.start)

    def _slow(self, inner: bytes, start: int) -> tuple[np.ndarray, np.ndarray] | None:
        """Walk a chunk record by record (other record kinds inside it, odd writers)."""
        try:
            msgs, other = walk_records(inner)
            for op, pos, ln in other:
                self._top_record(op, inner[pos + 9 : pos + 9 + ln])
        except (ValueError, rec.RecordError) as err:
            self._problem(ProblemKind.CHUNK_RECORD_CUT, f"chunk at byte {start}: {err}")
            return None
        offs = np.asarray(msgs, np.int64)
        lens = np.array([rec.RECORD_HEAD.unpack_from(inner, x)[1] for x in msgs], np.int64)
        return offs, lens

    def _between(self, inner: bytes, offs: np.ndarray, lens: np.ndarray) -> bool:
        """Read the records the message index does not list (Schema and Channel records
        that writers put inside chunks); False when the index does not fit the chunk."""
        ends = offs + 9 + lens
        if ends[-1] > len(inner) or np.any(ends[:-1] > offs[1:]):
            return False
        if np.any(np.frombuffer(inner, np.uint8)[offs] != Op.MESSAGE):
            return False  # an offset that is not a Message record: a damaged index
        if np.any(lens < rec.MESSAGE_HEADER_SIZE - 9):
            return False
        gap_starts = np.concatenate(([0], ends))
        gap_ends = np.concatenate((offs, [len(inner)]))
        gaps = np.flatnonzero(gap_ends > gap_starts)  # usually none: no loop per message
        for a, b in zip(gap_starts[gaps].tolist(), gap_ends[gaps].tolist(), strict=True):
            try:
                msgs, other = walk_records(inner[a:b])
                if msgs:
                    return False  # messages the index leaves out: walk the whole chunk
                for op, pos, ln in other:
                    self._top_record(op, inner[a + pos + 9 : a + pos + 9 + ln])
            except (ValueError, rec.RecordError):
                return False
        return True


def _tiling(arr: np.ndarray, chunks: list[_OpenChunk]) -> tuple[np.ndarray, np.ndarray] | None:
    """Record positions in a batch of indexed chunks (`arr`: their records laid end to
    end) when their Message Index offsets tile every chunk exactly with Message records,
    as our writer and the stock one write them; None otherwise (checked chunk by chunk
    then). One set of numpy calls for the batch, not one per chunk."""
    indexes = [c.index for c in chunks if c.index is not None and len(c.index)]
    if len(indexes) != len(chunks):
        return None  # a chunk without its index, or with an empty one
    sizes = np.array([len(c.inner) for c in chunks], np.int64)
    bases = np.concatenate(([0], np.cumsum(sizes)[:-1]))
    if any(int(ix[-1]) + 9 > size for ix, size in zip(indexes, sizes.tolist(), strict=True)):
        return None  # an offset past its chunk (a damaged index; uint64, so never < 0)
    counts = np.array([len(ix) for ix in indexes], np.int64)
    offs = np.concatenate(indexes).astype(np.int64)
    offs += np.repeat(bases, counts)
    lens = record_lengths(arr, offs).astype(np.int64)
    ends = offs + 9 + lens
    firsts = np.concatenate(([0], np.cumsum(counts)[:-1]))
    if (
        ends[-1] != len(arr)
        or not np.array_equal(ends[:-1], offs[1:])
        or not np.array_equal(offs[firsts], bases)
        or np.any(arr[offs] != Op.MESSAGE)
        or np.any(lens < rec.MESSAGE_HEADER_SIZE - 9)
    ):
        return None
    return offs, lens


def _clock_offset(values: dict[str, str]) -> int:
    raw = values.get(fmt.CLOCK_OFFSET_KEY, "")
    try:
        return int(raw)
    except ValueError:
        raise rec.RecordError(
            f"{fmt.METADATA_CLOCK} metadata has {fmt.CLOCK_OFFSET_KEY} {raw!r}, not a whole "
            "number of ns"
        ) from None


def scan_mcap(path: str | Path) -> McapScan:
    """Walk a whole file, keeping every message in `scan.messages` (per channel)."""
    stream = McapStream(path)
    parts: dict[int, list[ChannelMessages]] = {}
    for batch in stream:
        for cid, m in batch.items():
            parts.setdefault(cid, []).append(m)
    stream.scan.messages = {cid: concat(ms) for cid, ms in parts.items()}
    return stream.scan
