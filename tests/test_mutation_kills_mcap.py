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
from recorder_helpers import write_two_episode_session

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


@pytest.mark.parametrize("sizes", [(b"x", b"yyyy", b""), (b"wxyz", b"a", b"bc")])
def test_messages_of_several_sizes_keep_each_payload(sizes: tuple[bytes, ...]) -> None:
    """Rising and falling: with the first message the longest, one size for all would
    read into the next."""
    parts = [message(7, i + 1, i + 5, data) for i, data in enumerate(sizes)]
    buf = b"".join(parts)
    starts, lens = offsets_of(parts)
    got = ch.group_messages(buf, np.array(starts), np.array(lens))[7]
    assert got.payloads == list(sizes)
    assert got.payload(1) == sizes[1]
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


def test_concat_of_a_matrix_and_a_list_or_of_two_widths_keeps_every_payload() -> None:
    matrix = ch.ChannelMessages(
        np.arange(2, dtype=np.int64),
        np.arange(2, dtype=np.uint32),
        np.frombuffer(b"abcd", np.uint8).reshape(2, 2),
    )
    listed = ch.ChannelMessages(np.array([2], np.int64), np.array([2], np.uint32), [b"ef"])
    assert ch.concat([matrix, listed]).payloads == [b"ab", b"cd", b"ef"]
    wide = ch.ChannelMessages(
        np.array([3], np.int64), np.array([3], np.uint32), np.frombuffer(b"xyz", np.uint8)[None]
    )
    assert ch.concat([matrix, wide]).payloads == [b"ab", b"cd", b"xyz"]


def test_a_chain_starting_with_a_message_shorter_than_its_fields_is_not_a_chain() -> None:
    """Long enough for a header as a whole, so the length check itself must refuse it."""
    for length in (4, HEAD - 10):
        short = struct.pack("<BQ", MESSAGE, length) + b"\x00" * length
        assert ch.chain_positions(_arr(short + message(1, 0, 0, b"ab"))) is None


def test_a_record_of_a_later_opcode_inside_the_chain_is_not_a_message() -> None:
    first, second = message(1, 0, 0, b"abcdef"), message(1, 1, 1, b"ghijkl")
    for op in (0x01, 0x03, 0x04, 0x06, 0x09, 0x0F):  # header, schema, channel, later ones
        inside = first + other(op, b"\x00" * 40) + second  # long enough for a message
        assert ch.chain_positions(_arr(inside)) is None


def test_a_first_message_whose_length_runs_past_the_buffer_is_not_a_chain() -> None:
    """No candidate fits at all: None, not an error."""
    beyond = struct.pack("<BQ", MESSAGE, 10**6) + b"\x00" * 40
    assert ch.chain_positions(_arr(beyond)) is None


def test_a_chain_of_messages_without_payloads_is_found_by_the_fast_path() -> None:
    records = [message(1, i, i, b"") for i in range(3)]
    got = ch.chain_positions(_arr(b"".join(records)))
    assert got is not None and got[1].tolist() == [HEAD - 9] * 3


def test_walk_records_refuses_eight_trailing_bytes_and_a_21_byte_message() -> None:
    whole = message(1, 0, 0, b"abcd")
    with pytest.raises(ValueError, match="the chunk ends inside a record"):
        ch.walk_records(whole + b"\x05" * 8)
    short = struct.pack("<BQ", MESSAGE, HEAD - 10) + b"\x00" * (HEAD - 10)
    with pytest.raises(ValueError, match="at offset 0 is shorter than its fields"):
        ch.walk_records(short)


def test_a_compression_name_that_sorts_after_zstd_is_unknown() -> None:
    data = zstandard.ZstdCompressor().compress(b"payload")
    for name in ("zz", "zstd2"):
        with pytest.raises(ValueError, match=f"unknown chunk compression '{name}'"):
            ch.decompress(name, data, 7)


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


# -- payloads -----------------------------------------------------------------------------


def _imu_rows(n: int) -> np.ndarray:
    from punctures.recorder import messages as msg

    rows = msg.IMU.empty(n)
    rows["seq"] = np.arange(n) + 100
    rows["accel_x"] = -np.arange(n) - 1
    rows["gyro_z"] = 7
    rows["accel_scale"] = 0.5
    return rows


def _channel(payloads: list[bytes] | np.ndarray) -> ch.ChannelMessages:
    n = len(payloads)
    return ch.ChannelMessages(np.arange(n, dtype=np.int64), np.arange(n, dtype=np.uint32), payloads)


def _proto_imu(**fields: object) -> bytes:
    from punctures.recorder import messages as msg

    return msg._message_class(msg.IMU.full_name)(**fields).SerializeToString()


def test_fixed_payloads_decode_by_one_view() -> None:
    from punctures.recorder import messages as msg
    from punctures.recorder import payloads as pl

    rows = _imu_rows(4)
    # the fixed layout is a protobuf encoding: the runtime parses it
    parsed = msg.decode_fixed_slow(msg.IMU, rows[1].tobytes())
    assert parsed["seq"] == 101 and parsed["accel_x"] == -2 and parsed["accel_scale"] == 0.5
    matrix = np.frombuffer(rows.tobytes(), np.uint8).reshape(4, -1)
    got = pl.decode_fixed(_channel(matrix), msg.IMU)
    assert got.n_bad == 0 and got.bad.tolist() == [False] * 4
    assert got.values["seq"].tolist() == [100, 101, 102, 103]
    assert got.values["accel_x"].tolist() == [-1, -2, -3, -4]
    assert pl.decode_channel(_channel(matrix), msg.IMU)["gyro_z"].tolist() == [7] * 4
    empty = pl.decode_fixed(None, msg.IMU)
    assert len(empty.values) == 0 and empty.values.dtype == msg.IMU.dtype and empty.n_bad == 0
    assert len(pl.decode_fixed(_channel([]), msg.IMU).bad) == 0


def test_damaged_and_short_payloads_take_the_slow_path() -> None:
    from punctures.recorder import messages as msg
    from punctures.recorder import payloads as pl

    rows = _imu_rows(5)
    matrix = np.frombuffer(rows.tobytes(), np.uint8).reshape(5, -1).copy()
    matrix[1, 0] = 0xFF  # a tag byte wrong: protobuf cannot parse it either
    matrix[4, 5] = 0x00  # a tag byte below its value (field 2's): the slow path too
    rng = np.random.default_rng(1)
    matrix[3] = rng.integers(0, 256, matrix.shape[1], dtype=np.uint8)
    matrix[3, 0] = 0x07  # an invalid wire type at once
    got = pl.decode_fixed(_channel(matrix), msg.IMU)
    assert got.bad.tolist() == [False, True, False, True, True] and got.n_bad == 3
    assert got.values["seq"].tolist() == [100, 0, 102, 0, 0]
    assert got.values["_t1"].tolist() == [(1 << 3) | 5] * 5  # bad rows are empty messages
    with pytest.raises(pl.UndecodablePayloads, match=r"^3 of 5 messages cannot be decoded as punctures\.v1\.ImuSample$") as e:  # fmt: skip
        pl.decode_channel(_channel(matrix), msg.IMU)
    assert e.value.bad == 3
    # a third-party writer omitting zero fields: other sizes, decoded one by one
    short = [_proto_imu(seq=5, accel_x=-9), _proto_imu(seq=6), b"\xff\xff", b""]
    got = pl.decode_fixed(_channel(short), msg.IMU)
    assert got.bad.tolist() == [False, False, True, False]
    assert got.values["seq"].tolist() == [5, 6, 0, 0] and got.values["accel_x"].tolist()[0] == -9
    # a matrix of another width than the layout: the slow path too
    wide = np.zeros((2, msg.IMU.size + 1), np.uint8)
    assert pl.decode_fixed(_channel(wide), msg.IMU).n_bad == 2


def test_each_sample_topic_has_its_layout() -> None:
    from punctures.recorder import mcap_format as fmt
    from punctures.recorder import messages as msg
    from punctures.recorder import payloads as pl

    assert pl.layout_of(fmt.TOPIC_IMU, {}) is msg.IMU
    assert pl.layout_of(fmt.TOPIC_VALVES, {}) is msg.VALVE
    assert pl.layout_of(fmt.TOPIC_FORCE, {}) is msg.FORCE
    for other in (fmt.TOPIC_EPISODES, "/zzz", "/valvesx", "/tip_forcex", "/a", "/imux"):
        assert pl.layout_of(other, {}) is None, other
    counts = [
        ({}, 7), ({"chambers": "5"}, 5), ({"chambers": "x"}, 7), ({"chambers": "0"}, 1),
        ({"chambers": "-3"}, 1), ({"chambers": "64"}, 64), ({"chambers": "65"}, 64),
        ({"chambers": "1"}, 1),
    ]  # fmt: skip
    for meta, n in counts:
        layout = pl.layout_of(fmt.TOPIC_PRESSURE, meta)
        assert layout == msg.pressure_layout(n), meta


def test_schema_decoders_come_from_the_files_own_schema() -> None:
    from punctures.recorder import messages as msg
    from punctures.recorder import payloads as pl

    data = msg.schema_data()
    good = rec.Schema(1, f"{msg.PACKAGE}.EpisodeBoundary", "protobuf", data)
    cls = pl.schema_decoder(good)
    assert cls is not None and cls.DESCRIPTOR.full_name == f"{msg.PACKAGE}.EpisodeBoundary"
    assert pl.schema_decoder(None) is None
    assert pl.schema_decoder(rec.Schema(1, good.name, "jsonschema", data)) is None
    assert pl.schema_decoder(rec.Schema(1, good.name, "protobuf", b"\xff garbage")) is None
    assert pl.schema_decoder(rec.Schema(1, "no.Such", "protobuf", data)) is None


def test_undecodable_marks_bad_messages_per_channel() -> None:
    from pathlib import Path

    from punctures.recorder import mcap_format as fmt
    from punctures.recorder import messages as msg
    from punctures.recorder import payloads as pl
    from punctures.recorder.mcap_scan import McapScan

    data = msg.schema_data()
    schemas = {
        1: rec.Schema(1, msg.IMU.full_name, "protobuf", data),
        2: rec.Schema(2, f"{msg.PACKAGE}.EpisodeBoundary", "protobuf", data),
        3: rec.Schema(3, "x.Y", "protobuf", b"\x01broken"),
    }
    channels = {
        10: rec.Channel(10, 1, fmt.TOPIC_IMU, "protobuf", {}),
        11: rec.Channel(11, 2, fmt.TOPIC_EPISODES, "protobuf", {}),
        12: rec.Channel(12, 3, "/other", "protobuf", {}),
        13: rec.Channel(13, 2, "/json", "json", {}),
        14: rec.Channel(14, 2, fmt.TOPIC_IMU, "protobuf", {}),  # /imu of another schema
    }
    rows = np.frombuffer(_imu_rows(3).tobytes(), np.uint8).reshape(3, -1).copy()
    rows[2, 0] = 0xFF
    boundary = msg.encode_boundary()
    messages = {
        10: _channel(rows),
        11: _channel([boundary, b"\xff\xff\xff", boundary]),
        12: _channel([b"", b"x"]),
        13: _channel([b"{not json"]),
        14: _channel([boundary]),
        15: _channel([b"\xff"]),  # no channel record: not checked
        16: _channel([]),
    }
    channels[16] = rec.Channel(16, 2, "/empty", "protobuf", {})
    scan = McapScan(Path("x.mcap"), 0, schemas=schemas, channels=channels, messages=messages)
    out = pl.undecodable(scan)
    assert sorted(out) == [10, 11, 12, 14]
    assert out[10].tolist() == [False, False, True]
    assert out[11].tolist() == [False, True, False]
    assert out[12].tolist() == [True, True]  # its schema cannot be read: all marked
    assert out[14].tolist() == [False]


def test_records_are_immutable_values() -> None:
    import dataclasses

    for ours, _ in _pairs():
        with pytest.raises(dataclasses.FrozenInstanceError):
            ours.OP_FIELD = 1  # type: ignore[attr-defined]
        first = dataclasses.fields(ours)[0].name  # type: ignore[arg-type]
        with pytest.raises(dataclasses.FrozenInstanceError):
            setattr(ours, first, getattr(ours, first))
        if not any(isinstance(getattr(ours, f.name), dict) for f in dataclasses.fields(ours)):  # type: ignore[arg-type]
            assert hash(ours) == hash(dataclasses.replace(ours))  # type: ignore[type-var]


# -- the scanner, on files of the stock mcap writer ---------------------------------------


def _stock_file(path, compression: str = "zstd", chunking: bool = True, n: int = 60) -> bytes:
    from mcap.writer import CompressionType, Writer

    kinds = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "": CompressionType.NONE}
    with open(path, "wb") as fh:
        w = Writer(fh, chunk_size=600, compression=kinds[compression], use_chunking=chunking)
        w.start(profile="prof", library="stock")
        sid = w.register_schema("pkg.S", "protobuf", b"\x0a\x00")
        a = w.register_channel("/a", "protobuf", sid, {"chambers": "5"})
        b = w.register_channel("/b", "json", 0)
        for i in range(n):
            w.add_message(
                a, log_time=1000 + 10 * i, data=bytes([i]) * 8, publish_time=i, sequence=i
            )
            if i % 3 == 0:
                w.add_message(
                    b,
                    log_time=1005 + 10 * i,
                    data=b"{}" * (i % 4 + 1),
                    publish_time=0,
                    sequence=7 + i,
                )
        w.add_metadata("rig", {"id": "r1"})
        w.add_attachment(
            create_time=1, log_time=2, name="notes.txt", media_type="text/plain", data=b"hello"
        )
        w.finish()
    return path.read_bytes()


@pytest.mark.parametrize(("compression", "chunking"), [("zstd", True), ("lz4", True), ("", True), ("", False)])  # fmt: skip
def test_a_stock_file_scans_whole(tmp_path, compression: str, chunking: bool) -> None:
    import hashlib

    from punctures.recorder.mcap_scan import scan_mcap

    data = _stock_file(tmp_path / "f.mcap", compression, chunking)
    scan = scan_mcap(tmp_path / "f.mcap")
    assert scan.complete and scan.problems == [] and scan.damage() == [] and scan.is_mcap
    assert scan.size == len(data) == scan.readable_bytes
    assert scan.sha256 == hashlib.sha256(data).hexdigest()
    assert scan.header == rec.Header("prof", "stock") and scan.library == "stock"
    assert [s.name for s in scan.schemas.values()] == ["pkg.S"]
    a, b = scan.topic_ids("/a")[0], scan.topic_ids("/b")[0]
    assert scan.channel_of("/a").metadata == {"chambers": "5"} and scan.channel_of("/x") is None
    assert (
        scan.schema_name(a) == "pkg.S" and scan.schema_name(b) == "" and scan.schema_name(99) == ""
    )
    assert scan.metadata == {"rig": {"id": "r1"}}
    assert (
        list(scan.attachments) == ["notes.txt"] and scan.attachments["notes.txt"].data == b"hello"
    )
    assert scan.message_counts == {a: 60, b: 20}
    assert scan.start_ns == 1000 and scan.end_ns == 1000 + 10 * 59
    assert scan.statistics is not None and scan.statistics.message_count == 80
    ma, mb = scan.topic("/a"), scan.topic("/b")
    assert ma.log_time.tolist() == [1000 + 10 * i for i in range(60)]
    assert ma.sequence.tolist() == list(range(60))
    assert [ma.payload(i) for i in (0, 59)] == [b"\x00" * 8, bytes([59]) * 8]
    assert mb.sequence.tolist() == [7 + i for i in range(0, 60, 3)]
    assert [mb.payload(i) for i in range(4)] == [b"{}" * (i % 4 + 1) for i in (0, 3, 6, 9)]
    assert scan.topic("/none") is None
    if chunking:
        assert scan.chunks > 3 and scan.compression == {compression: scan.chunks}
        assert scan.chunk_bytes > 0 and scan.chunk_uncompressed_bytes >= 80 * 31
        if not compression:
            assert scan.chunk_bytes == scan.chunk_uncompressed_bytes
    else:
        assert scan.chunks == 0


def test_a_cut_file_keeps_every_whole_chunk(tmp_path) -> None:
    from punctures.recorder.kinds import ProblemKind
    from punctures.recorder.mcap_scan import scan_mcap

    data = _stock_file(tmp_path / "f.mcap")
    whole = scan_mcap(tmp_path / "f.mcap")
    kinds = set()
    for cut in [*range(9, len(data) - 1, 97), len(data) - 37]:  # the last: before the footer
        (tmp_path / "c.mcap").write_bytes(data[:cut])
        scan = scan_mcap(tmp_path / "c.mcap")
        assert not scan.complete and scan.damage() == [] and scan.readable_bytes <= cut
        assert len(scan.problems) == 1
        kinds.add(scan.problems[0].kind)
        n = sum(scan.message_counts.values())
        assert n <= 80 and (n == 0 or scan.start_ns == 1000)
        for cid, m in scan.messages.items():  # a prefix of the whole file's messages
            assert m.sequence.tolist() == whole.messages[cid].sequence[: len(m)].tolist()
    assert kinds == {ProblemKind.CUT, ProblemKind.TRUNCATED}


def test_damage_is_named_by_kind(tmp_path) -> None:
    from punctures.recorder.kinds import ProblemKind
    from punctures.recorder.mcap_scan import scan_mcap

    data = _stock_file(tmp_path / "f.mcap", "")
    f = tmp_path / "d.mcap"

    def kinds(blob: bytes) -> list:
        f.write_bytes(blob)
        return [p.kind for p in scan_mcap(f).problems]

    assert kinds(b"PK\x03\x04" + data[4:]) == [ProblemKind.NOT_MCAP]
    assert not scan_mcap(f).is_mcap
    f.write_bytes(data[:5] + b"1" + data[6:])
    scan = scan_mcap(f)
    assert [p.kind for p in scan.problems] == [ProblemKind.UNSUPPORTED_VERSION]
    assert "MCAP version 1 is not read" in scan.problems[0].text and not scan.is_mcap
    f.write_bytes(data[:5] + b"\x01" + data[6:])
    assert "MCAP version byte 0x01" in scan_mcap(f).problems[0].text
    assert kinds(data[:-8] + b"XXXXXXXX") == [ProblemKind.BAD_FOOTER]
    # the attachment's data changed: its CRC fails
    at = data.index(b"hello")
    assert kinds(data[:at] + b"jello" + data[at + 5 :]) == [ProblemKind.CORRUPT_ATTACHMENT]
    # a byte inside an uncompressed chunk's messages: the chunk's CRC fails
    chunk = data.index(bytes([5]) * 8)
    blob = data[:chunk] + b"\x06" + data[chunk + 1 :]
    assert kinds(blob) == [ProblemKind.CORRUPT_CHUNK]
    assert [p.kind for p in scan_mcap(f).damage()] == [ProblemKind.CORRUPT_CHUNK]
    # a Header whose string runs past its record
    h = 8 + 9
    assert kinds(data[:h] + b"\xff\xff\x00\x00" + data[h + 4 :])[0] == ProblemKind.MALFORMED_RECORD


def test_a_message_index_listing_a_message_twice_is_not_trusted(tmp_path) -> None:
    from punctures.recorder.mcap_scan import scan_mcap

    data = _stock_file(tmp_path / "f.mcap", "")
    whole = scan_mcap(tmp_path / "f.mcap")
    # the first Message Index record: one (log time, offset) pair more, a repeat
    pos = 8
    while data[pos] != rec.Op.MESSAGE_INDEX:
        pos += 9 + struct.unpack_from("<Q", data, pos + 1)[0]
    length = struct.unpack_from("<Q", data, pos + 1)[0]
    body = data[pos + 9 : pos + 9 + length]
    cid, n = struct.unpack_from("<HI", body)
    pairs = body[6 : 6 + n] + body[6 : 6 + 16]  # the first entry again
    new = struct.pack("<HI", cid, n + 16) + pairs
    damaged = (
        data[:pos]
        + struct.pack("<BQ", rec.Op.MESSAGE_INDEX, len(new))
        + new
        + data[pos + 9 + length :]
    )
    (tmp_path / "d.mcap").write_bytes(damaged)
    scan = scan_mcap(tmp_path / "d.mcap")
    for c, m in whole.messages.items():
        assert scan.messages[c].sequence.tolist() == m.sequence.tolist()


# -- which path a scan takes: the fallbacks give the same messages, slower ---------------


def _refuse(*args: object, **kwargs: object) -> None:
    raise AssertionError("a slower path was taken")


def _same_messages(a, b) -> bool:
    return sorted(a.messages) == sorted(b.messages) and all(
        np.array_equal(a.messages[c].log_time, b.messages[c].log_time)
        and [a.messages[c].payload(i) for i in range(len(a.messages[c]))]
        == [b.messages[c].payload(i) for i in range(len(b.messages[c]))]
        for c in a.messages
    )


def test_our_recordings_are_read_through_their_message_indexes_alone(tmp_path, monkeypatch) -> None:
    from punctures.recorder import mcap_scan as scanner

    write_two_episode_session(tmp_path / "s.mcap")
    reference = scanner.scan_mcap(tmp_path / "s.mcap")
    for name in ("chain_positions", "walk_records"):
        monkeypatch.setattr(scanner, name, _refuse)
    monkeypatch.setattr(scanner.McapStream, "_indexed", _refuse)
    monkeypatch.setattr(scanner.McapStream, "_slow", _refuse)
    fast = scanner.scan_mcap(tmp_path / "s.mcap")
    assert fast.complete and fast.problems == [] and len(fast.messages) >= 3
    assert _same_messages(fast, reference)


def test_channel_records_inside_indexed_chunks_are_read_between_the_messages(
    tmp_path, monkeypatch
) -> None:
    """The stock writer puts Schema and Channel records inside its chunks: the index
    still places the messages, and only the records between them are walked."""
    from punctures.recorder import mcap_scan as scanner

    _stock_file(tmp_path / "f.mcap")
    reference = scanner.scan_mcap(tmp_path / "f.mcap")
    monkeypatch.setattr(scanner.McapStream, "_slow", _refuse)
    monkeypatch.setattr(scanner, "chain_positions", _refuse)
    fast = scanner.scan_mcap(tmp_path / "f.mcap")
    assert fast.complete and fast.problems == [] and sorted(fast.channels) == [1, 2]
    assert fast.channels == reference.channels and fast.schemas == reference.schemas
    assert _same_messages(fast, reference)


def test_metadata_named_before_the_clock_record_is_just_metadata(tmp_path) -> None:
    from mcap.writer import Writer

    from punctures.recorder.mcap_scan import scan_mcap

    with open(tmp_path / "m.mcap", "wb") as fh:
        w = Writer(fh)
        w.start(profile="", library="stock")
        w.add_metadata("a-note", {"text": "not a clock"})
        w.finish()
    scan = scan_mcap(tmp_path / "m.mcap")
    assert scan.complete and scan.problems == [] and scan.clock_offset_ns == 0


def _after_header(data: bytes) -> int:
    """Where the record after the file's Header record starts."""
    (length,) = struct.unpack_from("<Q", data, 8 + 1)
    return 8 + 9 + length


def test_records_of_unknown_opcodes_are_skipped(tmp_path) -> None:
    """A reserved (0x00) or private (0x80) opcode is not a record the scanner knows: the
    specification says skip it, and what follows is read as before."""
    from punctures.recorder.mcap_scan import scan_mcap

    data = _stock_file(tmp_path / "f.mcap", "")
    reference = scan_mcap(tmp_path / "f.mcap")
    at = _after_header(data)
    extra = other(0x00, b"\x01" * 12) + other(0x80, b"\x02" * 40)
    (tmp_path / "g.mcap").write_bytes(data[:at] + extra + data[at:])
    scan = scan_mcap(tmp_path / "g.mcap")
    assert scan.complete and scan.problems == []
    assert scan.channels == reference.channels and _same_messages(scan, reference)


def test_a_chunk_whose_records_are_cut_inside_is_named_not_raised(tmp_path) -> None:
    """Its CRC field 0 (unchecked), a Channel record inside it claiming more bytes than
    the chunk holds: the record walk fails, and the scan says so."""
    from punctures.recorder.kinds import ProblemKind
    from punctures.recorder.mcap_scan import scan_mcap

    data = bytearray(_stock_file(tmp_path / "f.mcap", ""))
    chunk = _after_header(bytes(data))
    assert data[chunk] == 0x06
    data[chunk + 9 + 24 : chunk + 9 + 28] = b"\x00" * 4  # uncompressed_crc: unchecked
    channel = data.index(b"\x02\x00\x00\x00/a") - (1 + 8 + 2 + 2)
    assert data[channel] == 0x04
    data[channel + 1 : channel + 9] = struct.pack("<Q", 10**6)
    (tmp_path / "g.mcap").write_bytes(bytes(data))
    scan = scan_mcap(tmp_path / "g.mcap")
    assert ProblemKind.CHUNK_RECORD_CUT in [p.kind for p in scan.problems]


def test_a_file_that_is_not_mcap_has_no_readable_bytes(tmp_path) -> None:
    from punctures.recorder.mcap_scan import scan_mcap

    (tmp_path / "x.mcap").write_bytes(b"PK\x03\x04" + b"\x00" * 60)
    scan = scan_mcap(tmp_path / "x.mcap")
    assert not scan.is_mcap and scan.readable_bytes == 0


def _message_index_offsets(data: bytes) -> list[int]:
    """File positions of the offset fields of the longest Message Index record."""
    pos, best = 8, []
    while pos + 9 <= len(data):
        op, length = struct.unpack_from("<BQ", data, pos)
        if op == 0x07:
            body = pos + 9
            (size,) = struct.unpack_from("<I", data, body + 2)  # after the channel id
            fields = [body + 2 + 4 + 16 * k + 8 for k in range(size // 16)]
            best = max(best, fields, key=len)
        pos += 9 + length
    return best


def test_a_damaged_message_index_is_not_trusted(tmp_path) -> None:
    """An index offset moved inside a record, onto another message, past its chunk or to
    the chunk's end: the chunk is read without it, to the same messages."""
    from punctures.recorder.mcap_scan import scan_mcap

    write_two_episode_session(tmp_path / "s.mcap")
    data = (tmp_path / "s.mcap").read_bytes()
    reference = scan_mcap(tmp_path / "s.mcap")
    fields = _message_index_offsets(data)
    assert len(fields) >= 3
    first, second = (struct.unpack_from("<Q", data, f)[0] for f in fields[:2])
    for name, at, value in (
        ("inside a record", fields[1], second + 1),
        ("onto the message before", fields[1], first),
        ("past its chunk", fields[-1], 1 << 40),
        ("at one byte before the next", fields[1], second - 1),
    ):
        damaged = bytearray(data)
        struct.pack_into("<Q", damaged, at, value)
        (tmp_path / "d.mcap").write_bytes(bytes(damaged))
        scan = scan_mcap(tmp_path / "d.mcap")
        assert scan.complete and _same_messages(scan, reference), name


def _hand_file(path, inner: list[bytes], listed: list[int]) -> None:
    """A file of one uncompressed, unchecked chunk holding the records `inner`, whose
    Message Index lists the ones at the positions `listed` (indexes into `inner`)."""
    starts, pos = [], 0
    for r in inner:
        starts.append(pos)
        pos += len(r)
    records = b"".join(inner)
    index = b"".join(struct.pack("<QQ", 100 + i, starts[i]) for i in listed)
    parts = [
        rec.MAGIC,
        rec.Header("", "hand").encode(),
        rec.Channel(1, 0, "/a", "json", {}).encode(),
        rec.Chunk(100, 200, len(records), 0, "", records).encode(),
        rec.MessageIndex(1, index).encode(),
        rec.DataEnd(0).encode(),
        rec.Footer(0, 0, 0).encode(),
        rec.MAGIC,
    ]
    path.write_bytes(b"".join(parts))


def test_an_index_listing_a_record_that_is_no_message_is_not_trusted(tmp_path) -> None:
    """An odd writer's index that lists a Channel (opcode below Message's) or a Metadata
    record (above it) inside the chunk: only the Messages are messages."""
    from punctures.recorder.mcap_scan import scan_mcap

    messages = [message(1, i, 100 + i, b"{}" * (i + 1)) for i in range(3)]
    for odd in (
        rec.Channel(2, 0, "/b", "json", {"x": "y" * 20}).encode(),
        rec.Metadata("inside", {"k": "v" * 20}).encode(),
    ):
        inner = [messages[0], odd, messages[1], messages[2]]
        _hand_file(tmp_path / "ok.mcap", inner, [0, 2, 3])
        _hand_file(tmp_path / "odd.mcap", inner, [0, 1, 2, 3])
        reference, scan = scan_mcap(tmp_path / "ok.mcap"), scan_mcap(tmp_path / "odd.mcap")
        assert reference.complete and reference.problems == []
        assert [len(m) for m in reference.messages.values()] == [3]
        assert scan.complete and _same_messages(scan, reference), odd[0]


def test_an_indexed_message_shorter_than_its_fields_is_damage(tmp_path) -> None:
    from punctures.recorder.kinds import ProblemKind
    from punctures.recorder.mcap_scan import scan_mcap

    short = struct.pack("<BQ", MESSAGE, HEAD - 10) + b"\x01" * (HEAD - 10)
    inner = [message(1, 0, 100, b"ab"), short, message(1, 2, 102, b"cd")]
    _hand_file(tmp_path / "s.mcap", inner, [0, 1, 2])
    scan = scan_mcap(tmp_path / "s.mcap")
    assert ProblemKind.CHUNK_RECORD_CUT in [p.kind for p in scan.problems]
    assert sum(len(m) for m in scan.messages.values()) == 0


def test_every_byte_is_hashed_when_the_walk_stops_early(tmp_path) -> None:
    """Not an MCAP, or cut: the walk stops, the rest of the file is still hashed."""
    import hashlib

    from punctures.recorder.mcap_scan import scan_mcap

    data = _stock_file(tmp_path / "f.mcap", "")
    for name, blob in (("not mcap", b"PK\x03\x04" + data[4:]), ("cut", data[: len(data) // 2])):
        (tmp_path / "x.mcap").write_bytes(blob)
        assert scan_mcap(tmp_path / "x.mcap").sha256 == hashlib.sha256(blob).hexdigest(), name


def test_an_unsupported_version_byte_is_shown_as_a_character_only_if_printable(tmp_path) -> None:
    from punctures.recorder.mcap_scan import scan_mcap

    data = _stock_file(tmp_path / "f.mcap", "")
    for byte, shown in (
        (0x20, "byte 0x20"),
        (0x21, "!"),
        (0x7E, "~"),
        (0x7F, "byte 0x7f"),
        (0x80, "byte 0x80"),
    ):
        (tmp_path / "v.mcap").write_bytes(data[:5] + bytes([byte]) + data[6:])
        (problem,) = scan_mcap(tmp_path / "v.mcap").problems
        assert f"MCAP version {shown} is not read" in problem.text, byte


def test_a_start_that_is_not_the_magic_either_way_is_not_mcap(tmp_path) -> None:
    from punctures.recorder.kinds import ProblemKind
    from punctures.recorder.mcap_scan import scan_mcap

    data = _stock_file(tmp_path / "f.mcap", "")
    for start in (
        b"\x00" * 8,
        b"\xff" * 8,
        rec.MAGIC[:6] + b"\x00\x00",
        rec.MAGIC[:6] + b"\xff\xff",
    ):
        (tmp_path / "x.mcap").write_bytes(start + data[8:])
        assert [p.kind for p in scan_mcap(tmp_path / "x.mcap").problems] == [ProblemKind.NOT_MCAP]
    for first in (b"\x00" * 5, b"\xff" * 5):  # the rest of the magic as it should be
        (tmp_path / "x.mcap").write_bytes(first + data[5:])
        assert [p.kind for p in scan_mcap(tmp_path / "x.mcap").problems] == [ProblemKind.NOT_MCAP]


def test_a_loose_message_shorter_than_its_fields_is_malformed(tmp_path) -> None:
    """Outside chunks (an unchunked writer), 21 bytes of fields refused, 22 accepted."""
    from punctures.recorder.kinds import ProblemKind
    from punctures.recorder.mcap_scan import scan_mcap

    for length, bad in ((HEAD - 10, True), (HEAD - 9, False)):
        loose = struct.pack("<BQ", MESSAGE, length) + b"\x01" * length
        parts = [rec.MAGIC, rec.Header("", "hand").encode(), loose]
        parts += [rec.DataEnd(0).encode(), rec.Footer(0, 0, 0).encode(), rec.MAGIC]
        (tmp_path / "l.mcap").write_bytes(b"".join(parts))
        kinds = [p.kind for p in scan_mcap(tmp_path / "l.mcap").problems]
        assert (ProblemKind.MALFORMED_RECORD in kinds) == bad, length
