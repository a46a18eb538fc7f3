"""Fuzzing the one MCAP scanner (hypothesis, a few seconds): on any bytes it returns a
scan and never raises; on any prefix of a recording it reads exactly the chunks that are
whole before the cut; on flipped bytes every reader reports instead of raising."""

from __future__ import annotations

import struct
from pathlib import Path

import pytest
import zstandard
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st
from recorder_helpers import chunk_spans

from punctures.recorder.check import check_file
from punctures.recorder.mcap_records import MAGIC, Op
from punctures.recorder.mcap_scan import McapStream, scan_mcap
from punctures.recorder.plans import parse_plan
from punctures.recorder.runner import record_campaign

FUZZ = settings(
    max_examples=40,
    deadline=None,
    database=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)


class _Bytes(bytes):
    """A recording's bytes, shown short in a falsifying example."""

    def __repr__(self) -> str:
        return f"<recording of {len(self)} bytes>"


@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory) -> bytes:
    out = tmp_path_factory.mktemp("rec") / "fuzz"
    plan = parse_plan({"name": "fuzz", "blocks": [{"chambers": [1, 2, 3], "repetitions": 1}]})
    record_campaign(plan, out, progress=None)
    return _Bytes((out / "session-0001.mcap").read_bytes())


def _messages_per_chunk(data: bytes) -> list[tuple[int, int]]:
    """(end of the Chunk record, messages in it), by a walk of its own (struct, zstd)."""
    out = []
    for start, end in chunk_spans(data):
        (usize,) = struct.unpack_from("<Q", data, start + 9 + 16)
        (n,) = struct.unpack_from("<I", data, start + 9 + 28)
        (clen,) = struct.unpack_from("<Q", data, start + 9 + 32 + n)
        body = data[start + 9 + 40 + n : start + 9 + 40 + n + clen]
        inner = zstandard.ZstdDecompressor().decompress(body, max_output_size=usize)
        pos, count = 0, 0
        while pos < len(inner):
            op, ln = struct.unpack_from("<BQ", inner, pos)
            count += op == Op.MESSAGE
            pos += 9 + ln
        out.append((end, count))
    return out


def _scan_everything(path: Path) -> int:
    """Scan `path` every way a reader does; the messages read (the ways must agree)."""
    scan = scan_mcap(path)
    stream = McapStream(path)
    streamed = sum(len(m) for batch in stream for m in batch.values())
    assert stream.scan.problems == scan.problems
    total = sum(len(m) for m in scan.messages.values())
    assert streamed == total == sum(scan.message_counts.values())
    assert scan.readable_bytes <= scan.size
    check_file(path)  # never raises either
    return total


@FUZZ
@given(cut=st.integers(min_value=0, max_value=10**9))
def test_a_cut_recording_keeps_every_whole_chunk(
    recording: bytes, cut: int, tmp_path: Path
) -> None:
    cut %= len(recording) + 1
    path = tmp_path / "cut.mcap"
    path.write_bytes(recording[:cut])
    read = _scan_everything(path)
    if cut < len(MAGIC):
        assert read == 0
        return
    expected = sum(n for end, n in _messages_per_chunk(recording) if end <= cut)
    assert read == expected


def test_a_message_index_pointing_anywhere_is_not_trusted(recording: bytes, tmp_path: Path) -> None:
    """An offset past the chunk (here: one with its top bit set, negative as int64) makes
    the chunk be walked record by record; every message is still read."""
    _, end = chunk_spans(recording)[0]
    (ln,) = struct.unpack_from("<Q", recording, end + 1)
    assert recording[end] == Op.MESSAGE_INDEX and ln > 6 + 16
    data = bytearray(recording)
    data[end + 9 + 6 + 8 + 7] |= 0x80  # the top byte of the first entry's offset
    path = tmp_path / "index.mcap"
    path.write_bytes(bytes(data))
    assert _scan_everything(path) == sum(n for _, n in _messages_per_chunk(recording))
    assert scan_mcap(path).problems == []


@FUZZ
@example(flips=[(55296, 128)])  # once found: a damaged Message Index offset
@given(
    flips=st.lists(
        st.tuples(st.integers(min_value=8, max_value=10**9), st.integers(1, 255)),
        min_size=1,
        max_size=8,
    )
)
def test_flipped_bytes_are_reported_never_raised(
    recording: bytes, flips: list[tuple[int, int]], tmp_path: Path
) -> None:
    data = bytearray(recording)
    for at, mask in flips:
        data[8 + at % (len(data) - 8)] ^= mask
    path = tmp_path / "flipped.mcap"
    path.write_bytes(bytes(data))
    total = sum(n for _, n in _messages_per_chunk(recording))
    assert _scan_everything(path) <= total + 2 * len(flips)  # a flip may split a record


_RECORD = st.tuples(
    st.one_of(st.sampled_from(list(Op)), st.integers(0, 255)),
    st.binary(max_size=64),
)


@FUZZ
@given(
    records=st.lists(_RECORD, max_size=12),
    magic=st.sampled_from([MAGIC, b"", b"\x89MCAP1\r\n"]),
    tail=st.binary(max_size=16),
)
def test_any_bytes_give_a_scan(
    records: list[tuple[int, bytes]], magic: bytes, tail: bytes, tmp_path: Path
) -> None:
    """Records of any opcode with any body (lengths true or not) between any magic."""
    parts = [magic]
    for op, body in records:
        parts.append(struct.pack("<BQ", op, len(body)) + body)
    path = tmp_path / "any.mcap"
    data = b"".join(parts) + tail
    path.write_bytes(data)
    _scan_everything(path)
    scan = scan_mcap(path)
    # what the file starts with, not the magic drawn: b"" before a tail that is the
    # magic makes a file that does start with it
    if not data.startswith(MAGIC):
        assert not scan.is_mcap and scan.problems
