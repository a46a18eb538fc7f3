"""Fast unit tests of the MCAP layer `make mutation` mutates (mcap_chunks, mcap_records,
mcap_scan, payloads): chunk bodies and records built here byte by byte with `struct`
from the MCAP specification's layout, so the reference is the format itself, not the
writer under test; each runs in milliseconds (the scans of recorded campaigns are in
test_mcap_scan_fuzz.py and test_recordings_check.py)."""

from __future__ import annotations

import struct

import lz4.frame
import numpy as np
import pytest
import zstandard

from punctures.recorder import mcap_chunks as ch
from punctures.recorder import mcap_records as rec

MESSAGE = 0x05
HEAD = 9 + 2 + 4 + 8 + 8  # opcode, length; channel, sequence, log time, publish time


def message(channel: int, seq: int, log: int, data: bytes, publish: int = 0) -> bytes:
    body = struct.pack("<HIQQ", channel, seq, log, publish) + data
    return struct.pack("<BQ", MESSAGE, len(body)) + body


def other(op: int, body: bytes) -> bytes:
    return struct.pack("<BQ", op, len(body)) + body


def offsets_of(records: list[bytes]) -> tuple[list[int], list[int]]:
    starts, lens, pos = [], [], 0
    for r in records:
        starts.append(pos)
        lens.append(len(r) - 9)
        pos += len(r)
    return starts, lens


def _arr(buf: bytes) -> np.ndarray:
    return np.frombuffer(buf, np.uint8)


# -- the message chain --------------------------------------------------------------------


def test_the_header_size_is_the_specifications() -> None:
    assert rec.MESSAGE_HEADER_SIZE == HEAD == 31


def test_a_plain_chain_is_found() -> None:
    records = [message(1, i, 100 + i, bytes([i]) * 6) for i in range(5)]
    got = ch.chain_positions(_arr(b"".join(records)))
    assert got is not None
    starts, lens = offsets_of(records)
    assert got[0].tolist() == starts and got[1].tolist() == lens


def test_a_chain_with_false_candidates_in_its_payloads_is_found() -> None:
    # payloads full of the Message opcode followed by lengths that fit: false candidates
    fake = bytes([MESSAGE]) + struct.pack("<Q", 22) + bytes([MESSAGE]) * 13
    records = [message(2, i, i, fake) for i in range(7)] + [message(3, 9, 9, b"")]
    got = ch.chain_positions(_arr(b"".join(records)))
    assert got is not None
    starts, lens = offsets_of(records)
    assert got[0].tolist() == starts and got[1].tolist() == lens
    one = message(2, 0, 0, fake)  # one record, false candidates after it
    got = ch.chain_positions(_arr(one))
    assert got is not None and got[0].tolist() == [0] and got[1].tolist() == [len(one) - 9]


def test_a_cut_or_mixed_chain_is_not_a_chain() -> None:
    records = [message(1, i, i, b"abcdef") for i in range(4)]
    whole = b"".join(records)
    assert ch.chain_positions(_arr(whole[:-3])) is None  # the last record cut
    assert ch.chain_positions(_arr(whole + b"\x05\x00")) is None  # bytes after the chain
    mixed = records[0] + other(0x06, b"\x00" * 12) + records[1]  # another record inside
    assert ch.chain_positions(_arr(mixed)) is None
    assert ch.chain_positions(_arr(b"\x06" + whole[1:])) is None  # not a message first
    assert ch.chain_positions(_arr(whole[: HEAD - 1])) is None  # shorter than a header
    short = struct.pack("<BQ", MESSAGE, HEAD - 10) + b"\x00" * (HEAD - 10)
    assert ch.chain_positions(_arr(short)) is None  # shorter than its fields
    empty = ch.chain_positions(_arr(b""))
    assert empty is not None and len(empty[0]) == 0 and len(empty[1]) == 0
    exact = struct.pack("<BQ", MESSAGE, HEAD - 9) + b"\x00" * (HEAD - 9)  # no payload
    got = ch.chain_positions(_arr(exact))
    assert got is not None and got[0].tolist() == [0] and got[1].tolist() == [HEAD - 9]


def test_a_long_chain_with_false_candidates_of_every_kind() -> None:
    rng = np.random.default_rng(5)
    records = []
    for i in range(300):
        data = rng.integers(0, 256, int(rng.integers(0, 40)), dtype=np.uint8).tobytes()
        if i % 3 == 0:
            data = bytes([MESSAGE]) + struct.pack("<Q", int(rng.integers(22, 200))) + data
        records.append(message(i % 4, i, i, data))
    got = ch.chain_positions(_arr(b"".join(records)))
    assert got is not None
    starts, lens = offsets_of(records)
    assert got[0].tolist() == starts and got[1].tolist() == lens


def test_record_lengths_reads_the_little_endian_length_field() -> None:
    buf = other(0x05, b"x" * 300) + other(0x07, b"")
    got = ch.record_lengths(_arr(buf), np.array([0, 309]))
    assert got.tolist() == [300, 0]
    w = ch.windows(_arr(b"abcdef"), 4)
    assert w.shape == (3, 4) and w[2].tobytes() == b"cdef"


# -- the slow path ------------------------------------------------------------------------


def test_walk_records_lists_messages_and_other_records() -> None:
    parts = [message(1, 0, 0, b"ab"), other(0x06, b"xyz"), message(1, 1, 1, b""), other(0x0F, b"")]
    msgs, rest = ch.walk_records(b"".join(parts))
    starts, _ = offsets_of(parts)
    assert msgs == [starts[0], starts[2]]
    assert rest == [(0x06, starts[1], 3), (0x0F, starts[3], 0)]
    assert ch.walk_records(b"") == ([], [])


def test_walk_records_refuses_cut_short_and_trailing_records() -> None:
    whole = message(1, 0, 0, b"abcd") + message(1, 1, 1, b"efgh")
    with pytest.raises(ValueError, match=f"at offset {len(whole) // 2} is cut off"):
        ch.walk_records(whole[:-1])
    with pytest.raises(ValueError, match="the chunk ends inside a record"):
        ch.walk_records(whole + b"\x05\x00\x00")
    short = struct.pack("<BQ", MESSAGE, 4) + b"\x00" * 4
    with pytest.raises(ValueError, match="at offset 0 is shorter than its fields"):
        ch.walk_records(short)
    exact = struct.pack("<BQ", MESSAGE, HEAD - 9) + b"\x00" * (HEAD - 9)
    assert ch.walk_records(exact) == ([0], [])
    cut_at_end = message(1, 0, 0, b"ab")
    assert ch.walk_records(cut_at_end + other(0x06, b""))[1] == [(0x06, len(cut_at_end), 0)]


# -- grouping by channel ------------------------------------------------------------------


def test_messages_are_grouped_by_a_two_byte_channel_id() -> None:
    parts = [
        message(1, 10, 1000, b"aaaa"),
        message(0x0102, 11, 2000, b"bbbb"),
        message(1, 12, 3000, b"cccc"),
        message(0x0201, 13, 2**40, b"dd"),
    ]
    buf = b"".join(parts)
    starts, lens = offsets_of(parts)
    out = ch.group_messages(buf, np.array(starts), np.array(lens))
    assert sorted(out) == [1, 0x0102, 0x0201]
    one = out[1]
    assert len(one) == 2
    assert one.log_time.tolist() == [1000, 3000] and one.log_time.dtype == np.int64
    assert one.sequence.tolist() == [10, 12]
    assert isinstance(one.payloads, np.ndarray) and one.payloads.shape == (2, 4)
    assert one.payload(0) == b"aaaa" and one.payload(1) == b"cccc"
    assert out[0x0102].payload(0) == b"bbbb" and out[0x0102].sequence.tolist() == [11]
    assert out[0x0201].log_time.tolist() == [2**40]
    assert ch.group_messages(buf, np.zeros(0, np.int64), np.zeros(0, np.int64)) == {}


def test_messages_of_several_sizes_keep_each_payload() -> None:
    parts = [message(7, 1, 5, b"x"), message(7, 2, 6, b"yyyy"), message(7, 3, 7, b"")]
    buf = b"".join(parts)
    starts, lens = offsets_of(parts)
    got = ch.group_messages(buf, np.array(starts), np.array(lens))[7]
    assert got.payloads == [b"x", b"yyyy", b""]
    assert got.payload(1) == b"yyyy"
    assert got.sequence.tolist() == [1, 2, 3] and got.log_time.tolist() == [5, 6, 7]


def test_concat_keeps_order_and_a_matrix_when_it_can() -> None:
    def part(rows: list[bytes], start: int) -> ch.ChannelMessages:
        n = len(rows)
        same = len({len(r) for r in rows}) == 1
        payloads = np.frombuffer(b"".join(rows), np.uint8).reshape(n, -1) if same else rows
        return ch.ChannelMessages(
            np.arange(start, start + n, dtype=np.int64),
            np.arange(start, start + n, dtype=np.uint32),
            payloads,
        )

    a, b = part([b"ab", b"cd"], 0), part([b"ef"], 2)
    assert ch.concat([a]) is a
    both = ch.concat([a, b])
    assert isinstance(both.payloads, np.ndarray) and both.payloads.shape == (3, 2)
    assert both.log_time.tolist() == [0, 1, 2] and both.sequence.tolist() == [0, 1, 2]
    wide = part([b"xyz"], 3)
    mixed = ch.concat([a, wide, part([b"q", b"rs"], 4)])
    assert mixed.payloads == [b"ab", b"cd", b"xyz", b"q", b"rs"]
    assert mixed.log_time.tolist() == [0, 1, 3, 4, 5]


# -- decompression ------------------------------------------------------------------------


def test_chunks_are_decompressed_by_their_named_codec_within_the_bound() -> None:
    data = bytes(range(256)) * 40
    assert ch.decompress("", data, len(data)) == data
    z = zstandard.ZstdCompressor().compress(data)
    assert ch.decompress("zstd", z, len(data)) == data
    assert isinstance(ch.decompress("zstd", z, len(data)), bytes)
    assert ch.decompress("lz4", lz4.frame.compress(data), len(data)) == data
    with pytest.raises(ValueError, match="unknown chunk compression 'gzip'"):
        ch.decompress("gzip", data, len(data))
    with pytest.raises(ValueError, match="declares 2,147,483,649 bytes uncompressed"):
        ch.decompress("", data, ch.MAX_CHUNK_BYTES + 1)
    assert ch.decompress("", data, ch.MAX_CHUNK_BYTES) == data
    assert ch.MAX_CHUNK_BYTES == 2**31
    with pytest.raises(zstandard.ZstdError):  # more than it declares: never allocated
        ch.decompress(
            "zstd", zstandard.ZstdCompressor(write_content_size=False).compress(data), 100
        )


# -- records, against the mcap library's own encoder --------------------------------------


def _theirs(record: object) -> bytes:
    from mcap.data_stream import RecordBuilder

    b = RecordBuilder()
    record.write(b)  # type: ignore[attr-defined]
    return b.end()


def _pairs() -> list[tuple[object, object]]:
    """(our record, the mcap library's record of the same fields) with distinct values in
    every field, wide enough to need every byte of its width."""
    import dataclasses

    from mcap import records as theirs

    big = 0x0102030405060708
    crc = 0xA1B2C3D4
    body = bytes(range(200))
    ours = [
        rec.Header("ros2é", "lib 1"),
        rec.Footer(big, big + 1, crc),
        rec.Schema(0x0A0B, "pkg.Msg", "protobuf", body),
        rec.Channel(0x0C0D, 0x0A0B, "/imu", "protobuf", {"k": "v", "kk": "vé"}),
        rec.Message(0x0C0D, 0x01020304, big, big + 9, body),
        rec.Chunk(big, big + 2, 0x1122334455, crc, "zstd", body),
        rec.MessageIndex(0x0C0D, struct.pack("<4Q", big, 7, big + 1, 2**40)),
        rec.ChunkIndex(big, big + 1, 2**33, 2**34, {0x0102: big, 3: 4}, 99, "lz4", 2**35, 2**36),
        rec.Attachment(big, big + 3, "a.bin", "application/x", body, 0).with_crc(),
        rec.AttachmentIndex(2**40, 2**41, big, big + 3, 2**42, "a.bin", "application/x"),
        rec.Statistics(big, 0x0102, 0x01020304, 5, 6, 7, big, big + 1, {0x0C0D: big, 1: 2}),
        rec.Metadata("meta", {"a": "1", "bé": "2"}),
        rec.MetadataIndex(big, 2**40, "meta"),
        rec.SummaryOffset(0x0B, big, 2**40),
        rec.DataEnd(crc),
    ]
    out = []
    for r in ours:
        fields = dataclasses.asdict(r)  # type: ignore[call-overload]
        cls = getattr(theirs, type(r).__name__)
        if isinstance(r, rec.Chunk):
            fields["data"] = fields.pop("records")
        if isinstance(r, rec.MessageIndex):
            fields["records"] = list(zip(*[iter(struct.unpack("<4Q", r.records))] * 2, strict=True))
        if isinstance(r, rec.Attachment):
            del fields["crc"]  # the library computes it
        out.append((r, cls(**fields)))
    return out


def test_every_record_encodes_as_the_mcap_library_does_and_parses_back() -> None:
    from mcap.opcode import Opcode

    for ours, theirs in _pairs():
        wire = _theirs(theirs)
        assert ours.encode() == wire, type(ours).__name__  # type: ignore[attr-defined]
        op, length = struct.unpack_from("<BQ", wire)
        assert op == int(ours.OP) and length == len(wire) - 9  # type: ignore[attr-defined]
        assert type(ours).parse(wire[9:]) == ours  # type: ignore[attr-defined]
        assert type(ours).parse(memoryview(wire)[9:]) == ours  # type: ignore[attr-defined]
        assert rec.record(ours.OP, wire[9:]) == wire  # type: ignore[attr-defined]
    assert {o.name: int(o) for o in rec.Op} == {o.name: int(o) for o in Opcode}


def test_a_body_longer_than_its_fields_is_accepted_a_shorter_one_refused() -> None:
    for ours, _ in _pairs():
        body = ours.encode()[9:]  # type: ignore[attr-defined]
        cls = type(ours)
        if cls is not rec.Message:  # a Message's payload is the rest of its body
            assert cls.parse(body + b"\x00\x01future") == ours
        for cut in sorted({1, 2, 5, len(body) // 2, len(body) - 1} - {0}):
            if cls is rec.Message and cut <= len(body) - (HEAD - 9):
                continue  # shorter data, still a message
            if cut > len(body):
                continue
            with pytest.raises(rec.RecordError):
                cls.parse(body[: len(body) - cut])


def test_field_errors_name_what_is_wrong() -> None:
    header = rec.Header("p", "l").encode()[9:]
    with pytest.raises(rec.RecordError, match="a field runs past the end of its record"):
        rec.Header.parse(header[:-1])
    bad_utf8 = struct.pack("<I", 2) + b"\xff\xfe" + struct.pack("<I", 0)
    with pytest.raises(rec.RecordError, match=r"a string is not UTF-8 \(invalid start byte\)"):
        rec.Header.parse(bad_utf8)
    with pytest.raises(rec.RecordError, match="a field runs past the end of its record"):
        rec.Footer.parse(b"\x00" * 19)
    assert rec.Footer.parse(b"\x00" * 20) == rec.Footer(0, 0, 0)
    meta = rec.Metadata("m", {"a": "b"}).encode()[9:]
    # the map's byte length says one byte more than its entries hold
    n = struct.unpack_from("<I", meta, 5)[0]
    over = meta[:5] + struct.pack("<I", n + 1) + meta[9:] + b"\x00"
    with pytest.raises(rec.RecordError, match="a field runs past the end of its record"):
        rec.Metadata.parse(over)
    longer = meta[:5] + struct.pack("<I", n + 50) + meta[9:]
    with pytest.raises(rec.RecordError, match="a map runs past the end of its record"):
        rec.Metadata.parse(longer)
    # entries running past the map's length inside a longer body
    short = meta[:5] + struct.pack("<I", n - 1) + meta[9:]
    with pytest.raises(rec.RecordError, match="a map's entries overrun its length"):
        rec.Metadata.parse(short)
    exact = meta[:5] + struct.pack("<I", n) + meta[9:]
    assert rec.Metadata.parse(exact) == rec.Metadata("m", {"a": "b"})
    stats = rec.Statistics(1, 2, 3, 4, 5, 6, 7, 8, {1: 2}).encode()[9:]
    m = struct.unpack_from("<I", stats, 42)[0]
    assert m == 10
    with pytest.raises(rec.RecordError, match="overrun"):
        rec.Statistics.parse(stats[:42] + struct.pack("<I", 9) + stats[46:])
    with pytest.raises(rec.RecordError):
        rec.Schema.parse(
            struct.pack("<H", 1)
            + struct.pack("<I", 1)
            + b"n"
            + struct.pack("<I", 0)
            + struct.pack("<I", 5)
            + b"abcd"
        )


def test_message_index_offsets_and_the_numpy_layouts() -> None:
    big = 2**63 + 5
    index = rec.MessageIndex(1, struct.pack("<6Q", 10, 0, 11, 31, 12, big) + b"\x01\x02")
    got = index.offsets()
    assert got.dtype == np.uint64 and got.tolist() == [0, 31, big]
    assert rec.MessageIndex(1, b"").offsets().tolist() == []
    assert rec.MESSAGE_INDEX_ENTRY.itemsize == 16
    assert rec.MESSAGE_INDEX_ENTRY.names == ("log_time", "offset")
    wire = message(0x0102, 0x01020304, 2**40 + 3, b"xyz", publish=2**41)
    row = np.frombuffer(wire, rec.message_dtype(3))[0]
    assert rec.message_dtype(3).itemsize == len(wire)
    assert int(row["op"]) == MESSAGE and int(row["length"]) == len(wire) - 9
    assert int(row["channel_id"]) == 0x0102 and int(row["sequence"]) == 0x01020304
    assert int(row["log_time"]) == 2**40 + 3 and int(row["publish_time"]) == 2**41
    assert row["data"].tobytes() == b"xyz"


def test_an_attachment_crc_is_of_its_fields_and_zero_means_unchecked() -> None:
    import zlib

    a = rec.Attachment(1, 2, "n", "t", b"data", 0)
    assert a.crc_ok  # 0: not checked
    signed = a.with_crc()
    assert signed.crc == zlib.crc32(signed.encode()[9:-4]) and signed.crc_ok
    assert not rec.Attachment(1, 2, "n", "t", b"datA", signed.crc).crc_ok
    assert not rec.Attachment(1, 2, "n", "t", b"data", signed.crc ^ 1).crc_ok
