"""Streaming, vectorised MCAP reading: one chunk in memory at a time.

Why not the recorder's `scan_mcap`: it reads a whole file into memory, and a campaign ten
times the paper's is one 400 MB session file. Why not the stock `mcap` reader: it decodes
one message per Python call, and a campaign has millions of IMU messages.

How: the top level of a file is walked record by record from the front (a recording cut
by a crash has no summary, so the front is the only way in; the top level holds only a
few records per episode, so this loop is short). Every byte read is fed to sha256, so the
source checksum of the catalog costs no second read. Inside a chunk, where the messages
are, records are located without a Python loop per message:

- when the writer added Message Index records after the chunk (the stock `mcap` writer
  does), their offsets are the record positions;
- otherwise (the recorder writes none) every byte equal to the Message opcode is a
  candidate record start, each candidate's length gives its successor, and pointer
  doubling follows the chain from the chunk's first record in log2(n) numpy steps. The
  chain must end exactly at the chunk's end; if it does not (a Schema or Channel record
  inside the chunk, an opcode we do not know) the chunk is walked record by record.

Messages come back per channel as (log time, sequence, payload matrix) numpy arrays,
ready for `messages.FixedLayout.decode`. Damage (a cut record, a chunk failing its CRC or
decompression) is reported in `kinds.ScanProblem`s (a kind for code, a sentence for
people) and the walk goes on where it can.
"""

from __future__ import annotations

import functools
import hashlib
import struct
import zlib
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np

from punctures.recorder import mcap_format as fmt
from punctures.recorder.kinds import ProblemKind, ScanProblem
from punctures.recorder.mcap_reader import ChannelMessages

READ_BLOCK = 1 << 20  # bytes hashed per read when skipping


@dataclass(frozen=True)
class ChannelInfo:
    id: int
    topic: str
    schema_name: str
    message_encoding: str
    metadata: dict[str, str]


@dataclass
class FileFacts:
    """Top-level facts found so far: channels, metadata, attachments, damage."""

    path: Path
    size: int
    channels: dict[int, ChannelInfo] = field(default_factory=dict)
    schemas: dict[int, tuple[str, str, bytes]] = field(default_factory=dict)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    attachments: dict[str, bytes] = field(default_factory=dict)
    problems: list[ScanProblem] = field(default_factory=list)
    chunks: int = 0
    complete: bool = False  # Data End, summary and footer were all found
    sha256: str = ""  # of the whole file, set when the walk has read it to the end

    def topic_ids(self, topic: str) -> list[int]:
        return [c.id for c in self.channels.values() if c.topic == topic]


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


def _str(buf: bytes | memoryview, pos: int) -> tuple[str, int]:
    (n,) = struct.unpack_from("<I", buf, pos)
    end = pos + 4 + n
    if end > len(buf):
        raise ValueError("string runs past its record")
    return bytes(buf[pos + 4 : end]).decode("utf-8"), end


def _str_map(buf: bytes, pos: int) -> tuple[dict[str, str], int]:
    (n,) = struct.unpack_from("<I", buf, pos)
    end = pos + 4 + n
    out: dict[str, str] = {}
    pos += 4
    while pos < end:
        key, pos = _str(buf, pos)
        out[key], pos = _str(buf, pos)
    return out, end


@functools.cache
def _zstd() -> Any:
    import zstandard

    return zstandard.ZstdDecompressor()


def _decompress(compression: str, data: bytes, size: int) -> bytes:
    if compression == "":
        return data
    if compression == "zstd":
        return _zstd().decompress(data, max_output_size=size)
    if compression == "lz4":
        import lz4.frame

        return lz4.frame.decompress(data)
    raise ValueError(f"unknown chunk compression {compression!r}")


def chain_positions(arr: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """(start offsets, lengths) of the Message records filling `arr`, or None.

    `arr` is a chunk's records as uint8. Vectorised: candidates are bytes equal to the
    Message opcode whose length field fits; each candidate points at its successor;
    pointer doubling lists the chain from offset 0 in log2(n) steps. None when the chain
    does not cover the buffer exactly (another record kind inside the chunk).
    """
    n = len(arr)
    if n == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    if n < fmt.MESSAGE_HEADER_SIZE or arr[0] != fmt.OP_MESSAGE:
        return None
    cand = np.flatnonzero(arr[: n - fmt.MESSAGE_HEADER_SIZE + 1] == fmt.OP_MESSAGE)
    lens = _windows(arr, 9)[cand][:, 1:].copy().view("<u8").reshape(-1)
    ok = (lens >= fmt.MESSAGE_HEADER_SIZE - 9) & (lens <= n)
    cand, lens = cand[ok], lens[ok].astype(np.int64)
    if not len(cand) or cand[0] != 0:
        return None
    nxt_pos = cand + 9 + lens
    if nxt_pos[-1] == n and np.array_equal(nxt_pos[:-1], cand[1:]):
        return cand, lens  # no false candidate: the candidates are the chain
    m = len(cand)
    nxt = np.searchsorted(cand, nxt_pos)
    found = nxt < m
    found[found] = cand[nxt[found]] == nxt_pos[found]
    nxt = np.where(found, nxt, m)
    jump = np.append(nxt, m)  # the sentinel m maps to itself
    path = np.zeros(1, np.int64)
    while True:
        step = jump[path]
        alive = step != m
        if not alive.all():
            path = np.concatenate((path, step[: int(np.argmin(alive))]))
            break
        path = np.concatenate((path, step))
        jump = jump[jump]
    if nxt_pos[path[-1]] != n:
        return None
    return cand[path], lens[path]


def _windows(arr: np.ndarray, width: int) -> np.ndarray:
    """Zero-copy (len - width + 1, width) view: row i is arr[i:i+width]. Indexing its
    rows gathers whole records with one contiguous copy each."""
    return np.ndarray((len(arr) - width + 1, width), np.uint8, arr, 0, (1, 1))


def _walk_records(buf: bytes) -> tuple[list[int], list[tuple[int, int, int]]]:
    """Slow path: (message offsets, other records (op, offset, length)) of a chunk."""
    pos, n = 0, len(buf)
    msgs: list[int] = []
    other: list[tuple[int, int, int]] = []
    while pos + 9 <= n:
        op, ln = struct.unpack_from("<BQ", buf, pos)
        if pos + 9 + ln > n:
            raise ValueError(f"a record inside the chunk at offset {pos} is cut off")
        if op == fmt.OP_MESSAGE:
            msgs.append(pos)
        else:
            other.append((op, pos, ln))
        pos += 9 + ln
    if pos != n:
        raise ValueError("the chunk ends inside a record")
    return msgs, other


def _group(buf: bytes, offsets: np.ndarray, lens: np.ndarray) -> dict[int, ChannelMessages]:
    """Group Message records (at `offsets` in `buf`, bodies `lens` long) by channel."""
    out: dict[int, ChannelMessages] = {}
    if not len(offsets):
        return out
    arr = np.frombuffer(buf, np.uint8)
    chans = arr[offsets + 9].astype(np.uint16) | (arr[offsets + 10].astype(np.uint16) << 8)
    for cid in np.unique(chans):
        sel = chans == cid
        o, ln = offsets[sel], lens[sel]
        if np.all(ln == ln[0]):
            size = int(ln[0]) + 9 - fmt.MESSAGE_HEADER_SIZE
            rec = _windows(arr, 9 + int(ln[0]))[o].view(_record_dtype(size)).reshape(-1)
            seq = rec["seq"]
            log = rec["log"].astype(np.int64)
            payload: np.ndarray | list[bytes] = rec["data"]
        else:
            h = _windows(arr, fmt.MESSAGE_HEADER_SIZE)[o]
            seq = h[:, 11:15].copy().view("<u4").reshape(-1)
            log = h[:, 15:23].copy().view("<u8").reshape(-1).astype(np.int64)
            payload = [
                bytes(buf[x + fmt.MESSAGE_HEADER_SIZE : x + 9 + k])
                for x, k in zip(o.tolist(), ln.tolist(), strict=True)
            ]
        out[int(cid)] = ChannelMessages(log, seq, payload)
    return out


def _record_dtype(size: int) -> np.dtype:
    return np.dtype(
        [
            ("head", "u1", (11,)),
            ("seq", "<u4"),
            ("log", "<u8"),
            ("pub", "<u8"),
            ("data", "u1", (size,)),
        ]
    )


BATCH_BYTES = 4 << 20  # decompressed chunk bytes handled by one round of numpy calls


@dataclass
class _OpenChunk:
    inner: bytes  # decompressed, CRC checked
    start: int  # byte offset of the Chunk record in the file
    found: tuple[np.ndarray, np.ndarray] | None  # (offsets, lengths), None: use the chain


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
        found = None
        if all(c.found is None for c in chunks):
            found = chain_positions(np.frombuffer(big, np.uint8))
        if found is None:
            offs, lens, base = [], [], 0
            for c in chunks:
                f = c.found or chain_positions(np.frombuffer(c.inner, np.uint8))
                f = f or stream._slow(c.inner, c.start)
                if f is not None:
                    offs.append(f[0] + base)
                    lens.append(f[1])
                base += len(c.inner)
            if not offs:
                return
            found = np.concatenate(offs), np.concatenate(lens)
        yield _group(big, *found)


class McapStream:
    """Iterate the chunks of one MCAP file as per-channel message batches.

    `facts` fills in as the walk goes (channels before the chunks that use them);
    after iteration `facts.complete`, `facts.problems` and `facts.sha256` are final.
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.facts = FileFacts(self.path, self.path.stat().st_size)

    def __iter__(self) -> Iterator[dict[int, ChannelMessages]]:
        facts = self.facts
        with open(self.path, "rb") as fh:
            r = _HashingReader(fh)
            try:
                yield from self._walk(r)
            finally:
                r.skip_to_end()
                facts.sha256 = r.hash.hexdigest()

    def _walk(self, r: _HashingReader) -> Iterator[dict[int, ChannelMessages]]:
        facts = self.facts
        if r.read(8) != fmt.MAGIC:
            facts.problems.append(
                ScanProblem(ProblemKind.NOT_MCAP, "not an MCAP file (no magic at the start)")
            )
            return
        pending: tuple[bytes, int] | None = None  # a chunk waiting for its message indexes
        index_offsets: list[np.ndarray] = []
        batch = _Batch()
        in_summary = False
        while True:
            start = r.pos
            head = r.read(9)
            if len(head) < 9:
                facts.problems.append(
                    ScanProblem(
                        ProblemKind.CUT,
                        "file ends without its summary and footer (recording was cut)",
                    )
                )
                break
            op, ln = struct.unpack("<BQ", head)
            if ln > facts.size - r.pos:
                facts.problems.append(
                    ScanProblem(
                        ProblemKind.TRUNCATED, f"record at byte {start} is cut off (file truncated)"
                    )
                )
                break
            if op == fmt.OP_MESSAGE_INDEX and pending is not None and not in_summary:
                body = r.read(ln)
                index_offsets.append(_message_index_offsets(body))
                continue
            if pending is not None:
                batch.add(self._chunk(*pending, index_offsets))
                pending, index_offsets = None, []
                if batch.size >= BATCH_BYTES:
                    yield from batch.flush(self)
            if op == fmt.OP_CHUNK and not in_summary:
                pending = (r.read(ln), start)
                continue
            if op == fmt.OP_DATA_END:
                in_summary = True
                r.read(ln)
                continue
            if op == fmt.OP_FOOTER:
                r.read(ln)
                if r.read(8) == fmt.MAGIC:
                    facts.complete = True
                else:
                    facts.problems.append(
                        ScanProblem(
                            ProblemKind.BAD_FOOTER, "footer is not followed by the closing magic"
                        )
                    )
                break
            body = r.read(ln)
            if in_summary:
                continue  # summary repeats what the data section held
            try:
                self._top_record(op, body)
            except (struct.error, ValueError, UnicodeDecodeError) as err:
                facts.problems.append(
                    ScanProblem(
                        ProblemKind.MALFORMED_RECORD, f"malformed record at byte {start}: {err}"
                    )
                )
        if pending is not None:
            batch.add(self._chunk(*pending, index_offsets))
        yield from batch.flush(self)

    def _top_record(self, op: int, body: bytes) -> None:
        facts = self.facts
        if op == fmt.OP_SCHEMA:
            (sid,) = struct.unpack_from("<H", body, 0)
            name, pos = _str(body, 2)
            enc, pos = _str(body, pos)
            (n,) = struct.unpack_from("<I", body, pos)
            facts.schemas[sid] = (name, enc, bytes(body[pos + 4 : pos + 4 + n]))
        elif op == fmt.OP_CHANNEL:
            cid, sid = struct.unpack_from("<HH", body, 0)
            topic, pos = _str(body, 4)
            enc, pos = _str(body, pos)
            meta, _ = _str_map(body, pos)
            schema = facts.schemas.get(sid, ("", "", b""))[0]
            facts.channels[cid] = ChannelInfo(cid, topic, schema, enc, meta)
        elif op == fmt.OP_METADATA:
            name, pos = _str(body, 0)
            facts.metadata[name], _ = _str_map(body, pos)
        elif op == fmt.OP_ATTACHMENT:
            pos = 16
            name, pos = _str(body, pos)
            _, pos = _str(body, pos)
            (n,) = struct.unpack_from("<Q", body, pos)
            data = bytes(body[pos + 8 : pos + 8 + n])
            (crc,) = struct.unpack_from("<I", body, pos + 8 + n)
            if crc and crc != zlib.crc32(body[: pos + 8 + n]):
                facts.problems.append(
                    ScanProblem(
                        ProblemKind.CORRUPT_ATTACHMENT, f"attachment {name!r} fails its CRC"
                    )
                )
            else:
                facts.attachments[name] = data

    def _chunk(self, body: bytes, start: int, index_offsets: list[np.ndarray]) -> _OpenChunk | None:
        """Decompress and check one chunk; record positions from its message indexes
        (or None: found later by the chain over the whole batch)."""
        facts = self.facts
        try:
            _, _, usize, ucrc = struct.unpack_from("<QQQI", body, 0)
            compression, pos = _str(body, 28)
            (clen,) = struct.unpack_from("<Q", body, pos)
            data = body[pos + 8 : pos + 8 + clen]
            inner = _decompress(compression, data, usize)
        except Exception as err:  # any codec error is damage of this one chunk
            facts.problems.append(
                ScanProblem(
                    ProblemKind.CORRUPT_CHUNK, f"chunk at byte {start} cannot be read: {err}"
                )
            )
            return None
        if ucrc and zlib.crc32(inner) != ucrc:
            facts.problems.append(
                ScanProblem(
                    ProblemKind.CORRUPT_CHUNK, f"chunk at byte {start} fails its CRC (damaged data)"
                )
            )
            return None
        facts.chunks += 1
        found: tuple[np.ndarray, np.ndarray] | None = None
        if index_offsets:
            arr = np.frombuffer(inner, np.uint8)
            offs = np.sort(np.concatenate(index_offsets))  # a repeat fails `_between`
            if len(offs) and offs.max() + 9 <= len(arr):
                lens = _windows(arr, 9)[offs][:, 1:].copy().view("<u8").reshape(-1)
                lens = lens.astype(np.int64)
                if self._between(inner, offs, lens, start):
                    found = offs, lens
            if found is None:
                found = self._slow(inner, start)
                if found is None:
                    return None
        return _OpenChunk(inner, start, found)

    def _slow(self, inner: bytes, start: int) -> tuple[np.ndarray, np.ndarray] | None:
        """Walk a chunk record by record (other record kinds inside it, odd writers)."""
        try:
            msgs, other = _walk_records(inner)
        except ValueError as err:
            self.facts.problems.append(
                ScanProblem(ProblemKind.CHUNK_RECORD_CUT, f"chunk at byte {start}: {err}")
            )
            return None
        for op, pos, ln in other:
            self._top_record(op, inner[pos + 9 : pos + 9 + ln])
        offs = np.asarray(msgs, np.int64)
        lens = np.array([struct.unpack_from("<Q", inner, x + 1)[0] for x in msgs], np.int64)
        return offs, lens

    def _between(self, inner: bytes, offs: np.ndarray, lens: np.ndarray, start: int) -> bool:
        """Read the records the message index does not list (Schema and Channel records
        that writers put inside chunks); False when the index does not fit the chunk."""
        ends = offs + 9 + lens
        if ends[-1] > len(inner) or np.any(ends[:-1] > offs[1:]):
            return False
        if np.any(np.frombuffer(inner, np.uint8)[offs] != fmt.OP_MESSAGE):
            return False  # an offset that is not a Message record: a damaged index
        gap_starts = np.concatenate(([0], ends))
        gap_ends = np.concatenate((offs, [len(inner)]))
        gaps = np.flatnonzero(gap_ends > gap_starts)  # usually none: no loop per message
        for a, b in zip(gap_starts[gaps].tolist(), gap_ends[gaps].tolist(), strict=True):
            try:
                msgs, other = _walk_records(inner[a:b])
            except ValueError:
                return False
            if msgs:
                return False  # messages the index leaves out: walk the whole chunk
            for op, pos, ln in other:
                self._top_record(op, inner[a + pos + 9 : a + pos + 9 + ln])
        return True


def _message_index_offsets(body: bytes) -> np.ndarray:
    """Record offsets (into the chunk's records) listed by one Message Index record."""
    (n,) = struct.unpack_from("<I", body, 2)
    pairs = np.frombuffer(body, "<u8", count=n // 8, offset=6).reshape(-1, 2)
    return pairs[:, 1].astype(np.int64)
