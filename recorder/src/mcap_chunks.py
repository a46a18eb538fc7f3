"""Inside a chunk: finding the Message records of a chunk's records without a Python
call per message, and grouping them per channel as numpy arrays.

Used by the one scanner (`mcap_scan`, whose docstring says how records are found: Message
Index offsets, else the vectorised chain, else a record-by-record walk). Split out so
each module holds one thing: this one the byte work on decompressed records, the
scanner the walk over a file.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Any

import numpy as np

from punctures.recorder import mcap_records as rec
from punctures.recorder.mcap_records import Op

MAX_CHUNK_BYTES = 1 << 31  # a chunk declaring more (uncompressed) is damage, not allocated


@dataclass
class ChannelMessages:
    """Messages of one channel in file order."""

    log_time: np.ndarray  # int64 ns; rig clock once the scanner has taken the file's offset off
    sequence: np.ndarray  # uint32
    payloads: np.ndarray | list[bytes]  # (n, size) uint8 when all payloads have one size

    def __len__(self) -> int:
        return len(self.log_time)

    def payload(self, i: int) -> bytes:
        p = self.payloads[i]
        return p.tobytes() if isinstance(p, np.ndarray) else p


@functools.cache
def _zstd() -> Any:
    import zstandard

    return zstandard.ZstdDecompressor()


def decompress(compression: str, data: bytes, size: int) -> bytes:
    if size > MAX_CHUNK_BYTES:
        raise ValueError(f"it declares {size:,} bytes uncompressed")
    if compression == "":
        return data
    if compression == "zstd":
        return bytes(_zstd().decompress(data, max_output_size=size))
    if compression == "lz4":
        import lz4.frame

        return bytes(lz4.frame.decompress(data))
    raise ValueError(f"unknown chunk compression {compression!r}")


def windows(arr: np.ndarray, width: int) -> np.ndarray:
    """Zero-copy (len - width + 1, width) view: row i is arr[i:i+width]. Indexing its
    rows gathers whole records with one contiguous copy each."""
    return np.ndarray((len(arr) - width + 1, width), np.uint8, arr, 0, (1, 1))


def record_lengths(arr: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """The length fields of the records starting at `offsets` (each + 9 <= len(arr))."""
    return windows(arr, 9)[offsets][:, 1:].copy().view("<u8").reshape(-1)


def chain_positions(arr: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """(start offsets, lengths) of the Message records filling `arr`, or None.

    `arr` is a chunk's records as uint8. Vectorised: candidates are bytes equal to the
    Message opcode whose length field fits; each candidate points at its successor;
    pointer doubling lists the chain from offset 0 in log2(n) steps. None when the chain
    does not cover the buffer exactly (another record kind inside the chunk).
    """
    n = len(arr)
    head = rec.MESSAGE_HEADER_SIZE
    if n == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    if n < head or arr[0] != Op.MESSAGE:
        return None
    cand = np.flatnonzero(arr[: n - head + 1] == Op.MESSAGE)
    lens = record_lengths(arr, cand)
    ok = (lens >= head - 9) & (lens <= n)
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


def walk_records(buf: bytes) -> tuple[list[int], list[tuple[int, int, int]]]:
    """Slow path: (message offsets, other records (op, offset, length)) of a chunk."""
    pos, n = 0, len(buf)
    msgs: list[int] = []
    other: list[tuple[int, int, int]] = []
    while pos + 9 <= n:
        op, ln = rec.RECORD_HEAD.unpack_from(buf, pos)
        if pos + 9 + ln > n:
            raise ValueError(f"a record inside the chunk at offset {pos} is cut off")
        if op == Op.MESSAGE:
            if ln < rec.MESSAGE_HEADER_SIZE - 9:
                raise ValueError(f"the message at offset {pos} is shorter than its fields")
            msgs.append(pos)
        else:
            other.append((op, pos, ln))
        pos += 9 + ln
    if pos != n:
        raise ValueError("the chunk ends inside a record")
    return msgs, other


def group_messages(buf: bytes, offsets: np.ndarray, lens: np.ndarray) -> dict[int, ChannelMessages]:
    """Group Message records (at `offsets` in `buf`, bodies `lens` long) by channel."""
    out: dict[int, ChannelMessages] = {}
    if not len(offsets):
        return out
    arr = np.frombuffer(buf, np.uint8)
    chans = arr[offsets + 9].astype(np.uint16) | (arr[offsets + 10].astype(np.uint16) << 8)
    head = rec.MESSAGE_HEADER_SIZE
    for cid in np.unique(chans):
        sel = chans == cid
        o, ln = offsets[sel], lens[sel]
        if np.all(ln == ln[0]):
            size = int(ln[0]) + 9 - head
            rows = windows(arr, 9 + int(ln[0]))[o].view(rec.message_dtype(size)).reshape(-1)
            seq = rows["sequence"]
            log = rows["log_time"].astype(np.int64)
            payload: np.ndarray | list[bytes] = rows["data"]
        else:
            h = windows(arr, head)[o].copy().view(rec.message_dtype(0)).reshape(-1)
            seq = h["sequence"]
            log = h["log_time"].astype(np.int64)
            payload = [
                bytes(buf[x + head : x + 9 + k])
                for x, k in zip(o.tolist(), ln.tolist(), strict=True)
            ]
        out[int(cid)] = ChannelMessages(log, seq, payload)
    return out


def concat(parts: list[ChannelMessages]) -> ChannelMessages:
    if len(parts) == 1:
        return parts[0]
    log = np.concatenate([p.log_time for p in parts])
    seq = np.concatenate([p.sequence for p in parts])
    mats = [p.payloads for p in parts]
    arrays = [m for m in mats if isinstance(m, np.ndarray)]
    payloads: np.ndarray | list[bytes]
    if len(arrays) == len(mats) and len({m.shape[1] for m in arrays}) == 1:
        payloads = np.concatenate(arrays)
    else:
        payloads = []
        for m in mats:
            payloads += [r.tobytes() for r in m] if isinstance(m, np.ndarray) else m
    return ChannelMessages(log, seq, payloads)
