"""Fast unit tests of the modules `make mutation` mutates (.ci/mutation/config.toml), written
to kill the mutants the rest of the suite let live, each against an independent reference.

They run in well under a second each, so a mutant costs an interpreter start, not a
recording: the slow end-to-end tests elsewhere cover the same code through the CLI.
"""

from __future__ import annotations

import dataclasses
import json
import re
import struct
from pathlib import Path

import numpy as np
import pytest

from punctures.datasets.splits import assign, stratum_counts
from punctures.errors import InvalidInput
from punctures.pipeline.features import FEATURES, FeatureConventions, extract
from punctures.pipeline.selection import (
    Selection,
    SelectionMethod,
    ttest_ranking,
    working_only_selection,
)
from punctures.pipeline.thresholds import (
    DEFAULT_PAPER_THRESH,
    Rule,
    batch_relative_threshold,
    deployable_threshold,
)
from punctures.recorder.serial import codec

# -- thresholds ----------------------------------------------------------------------------


def test_the_papers_rule_is_thresh_times_the_batch_mean() -> None:
    scores = np.array([0.1, 0.2, 0.3, 5.0])  # mean 1.4, median 0.25
    assert batch_relative_threshold(scores, 0.4) == pytest.approx(0.4 * 1.4, rel=1e-12)
    assert batch_relative_threshold(scores, 1.6) == pytest.approx(1.6 * 1.4, rel=1e-12)
    assert isinstance(batch_relative_threshold(scores, 0.4), float)


def test_the_deployable_threshold_is_the_quantile_of_working_scores() -> None:
    scores = np.array([4.0, 1.0, 3.0, 2.0, 10.0])  # sorted 1, 2, 3, 4, 10
    # linear interpolation between order statistics at (n - 1) * q
    assert deployable_threshold(scores, 0.5) == 3.0
    assert deployable_threshold(scores, 0.9) == pytest.approx(4.0 + 0.6 * 6.0, rel=1e-12)
    assert deployable_threshold(scores, 1.0) == 10.0
    assert isinstance(deployable_threshold(scores, 0.5), float)


def test_rule_names_are_the_ones_in_results() -> None:
    assert DEFAULT_PAPER_THRESH == 0.4
    assert [r.value for r in Rule] == ["paper", "deployable", "paper-0.4"]


# -- splits -------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("n", "ratios", "want"),
    [
        (10, {"train": 0.7, "test": 0.3}, [7, 3]),
        (5, {"train": 0.7, "test": 0.3}, [4, 1]),  # 3.5 / 1.5: the remainders tie, first wins
        (5, {"train": 0.3, "test": 0.7}, [2, 3]),  # 1.5 / 3.5: the first again
        (7, {"a": 0.5, "b": 0.25, "c": 0.25}, [3, 2, 2]),  # 3.5 / 1.75 / 1.75
        (1, {"a": 0.5, "b": 0.25, "c": 0.25}, [1, 0, 0]),
        (3, {"a": 0.2, "b": 0.3, "c": 0.5}, [1, 1, 1]),  # 0.6 / 0.9 / 1.5
        (0, {"train": 0.7, "test": 0.3}, [0, 0]),
        (9, {"test": 1.0}, [9]),
    ],
)
def test_stratum_counts_follow_the_largest_remainder_rule(n, ratios, want) -> None:
    assert stratum_counts(n, ratios) == want


def _reference_assign(keys, ratios, seed):
    """The documented assignment written out: strata in sorted order (of their JSON
    form), one generator drawn stratum after stratum, each permutation cut in counts."""
    rng = np.random.default_rng(seed)
    strata: dict[str, list[int]] = {}
    for i, key in enumerate(keys):
        strata.setdefault(json.dumps(list(key)), []).append(i)
    out = [""] * len(keys)
    for name in sorted(strata):
        members = strata[name]
        perm = list(rng.permutation(len(members)))
        for split, count in zip(ratios, stratum_counts(len(members), ratios), strict=True):
            for j in perm[:count]:
                out[members[j]] = split
            perm = perm[count:]
    return out


def test_assign_is_the_documented_seeded_stratified_permutation() -> None:
    rng = np.random.default_rng(3)
    keys = [
        (int(c), str(lab))
        for c, lab in zip(rng.integers(1, 4, 60), rng.choice(["w", "p"], 60), strict=True)
    ]
    ratios = {"train": 0.6, "val": 0.2, "test": 0.2}
    for seed in (0, 1, 7):
        got = assign(keys, ratios, seed)
        assert got == _reference_assign(keys, ratios, seed)
        for key in set(keys):  # every stratum in the recipe's proportions
            members = [g for g, k in zip(got, keys, strict=True) if k == key]
            want = stratum_counts(len(members), ratios)
            assert [members.count(s) for s in ratios] == want
    assert assign(keys, ratios, 1) != assign(keys, ratios, 2)
    assert assign([], ratios, 0) == []


# -- selection ----------------------------------------------------------------------------


def test_selection_round_trips_and_refuses_foreign_names() -> None:
    sel = Selection(SelectionMethod.WORKING_ONLY, (4, 0, 59), (3.0, 2.0, 1.0))
    data = sel.to_dict()
    assert data == {
        "method": "working-only",
        "features": ["ax_kurtosis", "ax_mean", "gz_peak"],
        "indices": [4, 0, 59],
        "scores": [3.0, 2.0, 1.0],
    }
    assert Selection.from_dict(data) == sel
    with pytest.raises(InvalidInput, match="unknown selection 'lasso'"):
        Selection.from_dict({**data, "method": "lasso"})
    with pytest.raises(InvalidInput, match="another feature set"):
        Selection.from_dict({**data, "features": ["ax_mean", "ax_entropy"]})


@pytest.mark.filterwarnings("ignore:Precision loss occurred")  # the constant feature
def test_ttest_ranking_needs_both_classes_and_takes_k() -> None:
    rng = np.random.default_rng(2)
    x = rng.normal(size=(30, 60))
    x[15:, 7] += 3.0  # feature 7 separates the groups, then 11 a little
    x[15:, 11] += 1.5
    y = np.r_[np.zeros(15, bool), np.ones(15, bool)]
    sel = ttest_ranking(x, y, k=2)
    assert sel.indices == (7, 11) and sel.method == SelectionMethod.TTEST
    assert sel.scores[0] > sel.scores[1] > 0
    assert len(ttest_ranking(x, y).indices) == 20
    x[:, 3] = 1.0  # a constant feature: t is NaN, ranked last with score 0
    full = ttest_ranking(x, y, k=60)
    assert full.indices[-1] == 3 and full.scores[-1] == 0.0
    for only in (np.zeros(30, bool), np.ones(30, bool)):
        with pytest.raises(InvalidInput, match="both working and punctured"):
            ttest_ranking(x, only)


def test_working_only_selection_scores_median_over_scaled_mad() -> None:
    rng = np.random.default_rng(4)
    x = np.column_stack(
        [
            5.0 + rng.normal(size=101),  # consistent
            rng.normal(size=101),  # median near 0: inconsistent
            np.full(101, 2.0),  # no spread at all: MAD 0, never chosen
            -8.0 + 0.5 * rng.normal(size=101),  # negative, very consistent: |median|
        ]
    )
    sel = working_only_selection(x, k=4)
    med = np.median(x, axis=0)
    mad = 1.4826 * np.median(np.abs(x - med), axis=0)
    assert sel.indices == (3, 0, 1)  # MAD 0 is left out, not ranked first
    np.testing.assert_allclose(sel.scores, np.abs(med[[3, 0, 1]]) / mad[[3, 0, 1]], rtol=1e-12)
    assert working_only_selection(x, k=1).indices == (3,)
    # a copy within |r| <= max_corr is kept, beyond it dropped
    copy = np.column_stack([x[:, 3], 2 * x[:, 3] + 1e-3 * rng.normal(size=101)])
    assert len(working_only_selection(copy, k=2, max_corr=0.95).indices) == 1
    assert len(working_only_selection(copy, k=2, max_corr=1.0).indices) == 2


# -- features: bad segments ---------------------------------------------------------------


def test_extract_refuses_short_or_gapped_segments() -> None:
    seg = np.random.default_rng(0).normal(size=(2, 6, 10))
    mask = np.ones((2, 10), bool)
    mask[1, 4:] = False  # 4 valid samples: the least kurtosis and skewness allow
    assert extract(seg, mask).shape == (2, 60)
    mask[1, 3] = False
    with pytest.raises(InvalidInput, match="fewer than 4 samples"):
        extract(seg, mask)
    gapped = np.ones((2, 10), bool)
    gapped[0, 2] = False  # a gap before valid samples
    with pytest.raises(InvalidInput, match="valid samples must come first"):
        extract(seg, gapped)
    with pytest.raises(InvalidInput, match="std_ddof"):
        FeatureConventions(std_ddof=2)


def test_every_feature_column_against_its_formula() -> None:
    rng = np.random.default_rng(8)
    n = 700  # more than two of the kernel's summation blocks, not a multiple of one
    seg = rng.gamma(2.0, 1.0, size=(1, 6, n)) - 0.5
    got = extract(seg, np.ones((1, n), bool)).reshape(6, len(FEATURES))
    for a in range(6):
        x = seg[0, a]
        rms = np.sqrt(np.mean(x**2))
        peak = np.max(np.abs(x))
        mabs = np.mean(np.abs(x))
        want = {
            "mean": np.mean(x),
            "rms": rms,
            "shape_factor": rms / mabs,
            "crest_factor": peak / rms,
            "impulse_factor": peak / mabs,
            "clearance_factor": peak / np.mean(np.sqrt(np.abs(x))) ** 2,
            "peak": peak,
        }
        for name, value in want.items():
            assert got[a, FEATURES.index(name)] == pytest.approx(value, rel=1e-9), name
    # a constant axis: zero spread gives 0, not NaN or inf, in every ratio
    flat = extract(np.zeros((1, 6, 50)), np.ones((1, 50), bool))
    assert np.all(np.isfinite(flat)) and np.all(flat == 0.0)


# -- the serial codec -----------------------------------------------------------------------

PROTOCOL_H = Path(__file__).parent.parent / "recorder/src/firmware/softbot_firmware/src/protocol.h"


def _defines() -> dict[str, int]:
    text = PROTOCOL_H.read_text()
    return {k: int(v) for k, v in re.findall(r"#define (\w+) (\d+)(?:u|UL)\b", text)}


def test_every_shared_constant_equals_the_firmwares() -> None:
    d = _defines()
    for name in (
        "PROTO_VERSION",
        "FRAME_MAX_PAYLOAD",
        "FW_MAX_PULSE_MS",
        "FW_MAX_INFLATE_MS",
        "FW_MIN_HEARTBEAT_MS",
        "FW_MAX_HEARTBEAT_MS",
        "EPISODE_START",
        "EPISODE_END",
        "EPISODE_ABORTED",
    ):
        assert getattr(codec, name) == d[name], name
    assert d["PROTO_BAUD"] == codec.BAUD and d["N_CHAMBERS"] == codec.N_CHAMBERS
    assert (d["FRAME_HEADER"], d["FRAME_CRC"]) == (codec.HEADER, codec.CRC_BYTES)
    assert sorted(codec.ERRORS) == sorted(v for k, v in d.items() if k.startswith("ERR_"))
    assert codec.ERRORS[d["ERR_TRIPPED"]].startswith("safety watchdog tripped")
    assert d["FAULT_HEARTBEAT"] == codec.FAULT_HEARTBEAT_LOST
    assert sorted(codec.FAULTS) == sorted(v for k, v in d.items() if k.startswith("FAULT_"))
    causes = {k: v for k, v in d.items() if k.startswith("CAUSE_")}
    assert [codec.CAUSES.index(k.removeprefix("CAUSE_").lower()) for k in causes] == list(
        causes.values()
    )
    # 8N1: ten bits a byte; an IMU frame is header, 20-byte body, CRC, COBS code, 0x00
    assert codec.BYTES_PER_SECOND == 100_000
    assert codec.WIRE_BYTES == {"imu": 27, "pressure": 30, "force": 19, "status": 24}


@pytest.mark.parametrize(
    ("raw", "encoded"),
    [
        (b"", b"\x01"),
        (b"\x00", b"\x01\x01"),
        (b"\x00\x00", b"\x01\x01\x01"),
        (b"\x11\x22\x00\x33", b"\x03\x11\x22\x02\x33"),
        (b"\x11\x22\x33\x44", b"\x05\x11\x22\x33\x44"),
        (b"\x11\x00\x00\x00", b"\x02\x11\x01\x01\x01"),
        (bytes(range(1, 255)), b"\xff" + bytes(range(1, 255)) + b"\x01"),
        (bytes(range(1, 256)), b"\xff" + bytes(range(1, 255)) + b"\x02\xff"),
        (b"\x00" + bytes(range(1, 255)), b"\x01\xff" + bytes(range(1, 255)) + b"\x01"),
    ],
)
def test_cobs_against_the_published_examples(raw: bytes, encoded: bytes) -> None:
    assert codec.cobs_encode(raw) == encoded
    assert codec.cobs_decode(encoded) == raw


def test_cobs_decode_refuses_what_is_not_cobs() -> None:
    assert codec.cobs_decode(b"\xff" + bytes(range(1, 255))) == bytes(range(1, 255))  # short form
    assert codec.cobs_decode(b"\x00\x11") is None  # a code byte of 0
    assert codec.cobs_decode(b"\x05\x11\x22") is None  # the code runs past the end
    assert codec.cobs_decode(b"") == b""


def test_frames_wrap_the_sequence_and_refuse_oversize_bodies() -> None:
    frame = codec.encode_frame(codec.TLM_ACK, 65536 + 7, b"\x01\x02")
    (parsed,) = codec.FrameParser().feed(frame)
    assert (parsed.type, parsed.seq, parsed.body) == (codec.TLM_ACK, 7, b"\x01\x02")
    body = bytes(range(1, codec.FRAME_MAX_PAYLOAD - codec.HEADER - codec.CRC_BYTES + 1))
    assert codec.parse_frame(codec.encode_frame(codec.TLM_IMU, 1, body)[:-1]) is not None
    with pytest.raises(ValueError, match="too long"):
        codec.encode_frame(codec.TLM_IMU, 1, body + b"\x01")
    # the CRC covers the header: a changed type or sequence number is rejected
    raw = codec.cobs_decode(frame[:-1])
    assert raw is not None
    for at in range(len(raw)):
        bad = bytearray(raw)
        bad[at] ^= 0x01
        assert codec.parse_frame(codec.cobs_encode(bytes(bad))) is None, at
    assert codec.parse_frame(codec.cobs_encode(raw[:4])) is None  # shorter than header + CRC
    assert codec.parse_frame(b"\x01" * (codec.FRAME_MAX_PAYLOAD + 3)) is None


def test_a_long_run_without_delimiter_is_dropped_and_the_stream_recovers() -> None:
    parser = codec.FrameParser()
    noise = bytes(range(1, 256)) * 2  # 510 bytes, no 0x00: beyond 4 frames' worth
    assert parser.feed(noise) == [] and parser.bad_frames == 1
    good = codec.encode_frame(codec.TLM_IMU, 9, bytes(20))
    got = parser.feed(b"\x00" + good)  # the noise's tail ends as one bad frame
    assert [f.seq for f in got] == [9]
    assert parser.bad_frames == 2 and parser.frames == 1
    assert parser.feed(good[:5]) == [] and [f.seq for f in parser.feed(good[5:])] == [9]
    assert parser.bad_frames == 2  # a frame arriving in pieces is not noise


def test_an_empty_body_parses_and_a_well_formed_oversize_frame_does_not() -> None:
    (empty,) = codec.FrameParser().feed(codec.encode_frame(codec.TLM_ACK, 3))
    assert (empty.type, empty.seq, empty.body) == (codec.TLM_ACK, 3, b"")
    # one byte longer than the firmware ever sends, with a valid CRC: refused by length
    raw = bytes([codec.TLM_IMU, 1, 0]) + bytes(range(1, codec.FRAME_MAX_PAYLOAD))
    raw += struct.pack("<H", codec.crc16(raw))
    encoded = codec.cobs_encode(raw)
    assert len(encoded) > codec.FRAME_MAX_PAYLOAD + 2
    assert codec.parse_frame(encoded) is None


def test_cobs_round_trips_zero_free_runs_about_one_block_long() -> None:
    for n in (252, 253, 254, 255, 508):
        data = bytes((i % 255) + 1 for i in range(n))
        assert codec.cobs_decode(codec.cobs_encode(data)) == data, n
        assert codec.cobs_decode(codec.cobs_encode(data + b"\x00" + data)) == data + b"\x00" + data


def test_frames_two_bytes_longer_than_the_longest_and_shorter_than_a_header_are_refused() -> None:
    for size in (codec.FRAME_MAX_PAYLOAD + 2, codec.FRAME_MAX_PAYLOAD + 3):
        raw = bytes([codec.TLM_IMU]) + bytes(range(1, size - 2))
        raw += struct.pack("<H", codec.crc16(raw))
        assert len(raw) == size and codec.parse_frame(codec.cobs_encode(raw)) is None, size
    for head in (bytes([codec.TLM_ACK]), bytes([codec.TLM_ACK, 1])):  # shorter than a header
        raw = head + struct.pack("<H", codec.crc16(head))  # with a valid CRC
        assert codec.parse_frame(codec.cobs_encode(raw)) is None, raw


def test_a_hello_of_four_bytes_is_an_older_firmwares() -> None:
    hello = codec.decode_hello(struct.pack("<HH", 7, codec.PROTO_VERSION + 1))
    assert (hello.cmd_seq, hello.version, hello.n_chambers) == (7, codec.PROTO_VERSION + 1, 0)
    with pytest.raises(ValueError, match="too short"):
        codec.decode_hello(b"\x07\x00\x01")


def test_a_hello_reads_its_name_alone_and_a_short_current_one_reads_nothing_more() -> None:
    head = struct.pack("<HHBBHHHHQB", 4, codec.PROTO_VERSION, 7, 3, 1000, 5000, 50, 2000, 123, 5)
    assert codec.decode_hello(head + b"1.0.0" + b"tail").firmware == "1.0.0"
    nameless = head[:-1] + b"\x00"  # exactly the fixed fields, an empty name
    h = codec.decode_hello(nameless)
    assert (h.n_chambers, h.max_heartbeat_ms, h.firmware) == (7, 2000, "")
    assert codec.decode_hello(head[:10]) == codec.Hello(
        4, codec.PROTO_VERSION, 0, 0, 0, 0, 0, 0, 0, ""
    )


def test_a_noise_run_keeps_one_frames_tail_and_is_counted_per_four_frames_more() -> None:
    """Past four frames' worth without a delimiter the run is counted and cut to its last
    FRAME_MAX_PAYLOAD + 2 bytes, so the next count comes 4 x 64 - 66 + 1 bytes later."""
    parser = codec.FrameParser()
    kept = codec.FRAME_MAX_PAYLOAD + 2
    limit = 4 * codec.FRAME_MAX_PAYLOAD
    assert parser.feed(b"\x01" * 300) == [] and parser.bad_frames == 1
    assert parser.feed(b"\x01" * (limit - kept)) == [] and parser.bad_frames == 1
    assert parser.feed(b"\x01") == [] and parser.bad_frames == 2
    good = codec.encode_frame(codec.TLM_IMU, 5, bytes(8))
    assert [f.seq for f in parser.feed(b"\x00" + good)] == [5] and parser.bad_frames == 3


def test_empty_chunks_between_delimiters_are_skipped_not_the_end() -> None:
    parser = codec.FrameParser()
    frames = [codec.encode_frame(codec.TLM_IMU, seq, bytes(4)) for seq in (1, 2)]
    got = parser.feed(b"\x00\x00" + frames[0] + b"\x00" + frames[1])
    assert [f.seq for f in got] == [1, 2] and parser.bad_frames == 0


def test_commands_and_telemetry_have_the_firmwares_layout() -> None:
    kind, body = codec.configure(1, 2, 3, 0, 0b101, 4, True, 500, 100, 2000, 900)
    assert kind == codec.CMD_CONFIGURE and len(body) == 15  # cmd_configure's length check
    assert body == bytes([1, 2, 3, 0, 5, 4, 1]) + struct.pack("<HHHH", 500, 100, 2000, 900)
    assert codec.condition({3: 1.06, 1: 0.5}, True) == (
        codec.CMD_CONDITION,
        bytes([1, 2]) + struct.pack("<BHBH", 1, 500, 3, 1060),
    )
    assert codec.pulse(2, 1, 10**6, 20_000) == (
        codec.CMD_PULSE,
        struct.pack("<BBQI", 2, 1, 10**6, 20_000),
    )
    assert codec.hello() == (codec.CMD_HELLO, struct.pack("<H", codec.PROTO_VERSION))
    name = b"1.0.0"
    reply = struct.pack("<HHBBHHHHQB", 4, 1, 7, 3, 1000, 5000, 50, 2000, 123, len(name)) + name
    h = codec.decode_hello(reply)
    assert (h.cmd_seq, h.n_chambers, h.max_heartbeat_ms, h.t_us, h.firmware) == (
        4,
        7,
        2000,
        123,
        "1.0.0",
    )
    # another version: its seq and version, nothing read beyond them
    assert codec.decode_hello(struct.pack("<HH", 4, 2) + reply[4:]) == codec.Hello(
        4, 2, 0, 0, 0, 0, 0, 0, 0, ""
    )
    with pytest.raises(ValueError, match="too short"):
        codec.decode_hello(b"\x04\x00\x01")
    imu = struct.pack("<II6h", 5, 6, 1, -2, 3, -4, 5, -6)
    assert codec.decode_imu(imu) == (5, 6, (1, -2, 3, -4, 5, -6))


def test_working_only_selection_defaults_keep_20_and_drop_copies_above_0_95() -> None:
    rng = np.random.default_rng(6)
    x = 10.0 + rng.normal(size=(200, 60))  # sixty independent, consistent features
    assert len(working_only_selection(x).indices) == 20
    base = 10.0 + rng.normal(size=200)
    noise = rng.normal(size=200)
    pairs = {}
    for r in (0.9, 0.97):  # a second feature correlated r with the first
        other = 10.0 + r * (base - 10.0) + np.sqrt(1 - r**2) * noise
        pairs[r] = np.column_stack([base, other])
    assert len(working_only_selection(pairs[0.9]).indices) == 2  # |r| 0.9 <= 0.95: kept
    assert len(working_only_selection(pairs[0.97]).indices) == 1  # above 0.95: dropped


def test_a_selection_is_frozen_and_an_exact_copy_is_kept_at_max_corr_1() -> None:
    sel = Selection(SelectionMethod.TTEST, (1,), (2.0,))
    with pytest.raises(AttributeError):
        sel.indices = (2,)  # type: ignore[misc]
    x = 3.0 + np.random.default_rng(9).normal(size=(50, 1))
    twins = np.hstack([x, x])  # |r| exactly 1: "above max_corr" is what drops a copy
    assert working_only_selection(twins, k=2, max_corr=1.0).indices == (0, 1)
    assert working_only_selection(twins, k=2, max_corr=0.999).indices == (0,)


def test_unbiased_skewness_is_the_adjusted_fisher_pearson_estimator() -> None:
    rng = np.random.default_rng(12)
    n = 40
    seg = rng.gamma(1.5, 1.0, size=(1, 6, n))
    got = extract(seg, np.ones((1, n), bool), FeatureConventions(bias=False))
    k = FEATURES.index("skewness")
    for a in range(6):
        d = seg[0, a] - seg[0, a].mean()
        g1 = np.mean(d**3) / np.mean(d**2) ** 1.5
        want = g1 * np.sqrt(n * (n - 1)) / (n - 2)  # MATLAB's skewness(x, 0)
        assert got[0, a * len(FEATURES) + k] == pytest.approx(want, rel=1e-9)


def test_the_kurtosis_conventions_of_a_light_tailed_signal() -> None:
    """A sine's kurtosis is 1.5, under the normal's 3: the excess and the adjusted
    estimator subtract 3 from it (a test on a heavy-tailed signal alone cannot tell a
    subtraction from a remainder there)."""
    n = 400
    x = np.sin(2 * np.pi * 7 * np.arange(n) / n)
    seg = np.broadcast_to(x, (1, 6, n)).copy()
    mask = np.ones((1, n), bool)
    k = FEATURES.index("kurtosis")
    d = x - x.mean()
    pearson = np.mean(d**4) / np.mean(d**2) ** 2
    assert pearson == pytest.approx(1.5, rel=1e-6)
    fisher = extract(seg, mask, FeatureConventions(kurtosis="fisher"))[0, k]
    assert fisher == pytest.approx(pearson - 3, rel=1e-9)
    adjusted = ((n + 1) * (pearson - 3) + 6) * (n - 1) / ((n - 2) * (n - 3)) + 3
    got = extract(seg, mask, FeatureConventions(bias=False))[0, k]
    assert got == pytest.approx(adjusted, rel=1e-9) and got < 3


def test_the_peak_of_small_values_is_their_largest_magnitude() -> None:
    x = np.array([0.001, -0.004, 0.002, 0.0005])
    seg = np.broadcast_to(x, (1, 6, 4)).copy()
    got = extract(seg, np.ones((1, 4), bool))[0, FEATURES.index("peak")]
    assert got == pytest.approx(0.004, rel=1e-12)


def test_feature_conventions_are_frozen() -> None:
    conv = FeatureConventions()
    with pytest.raises(dataclasses.FrozenInstanceError):
        conv.kurtosis = "fisher"  # type: ignore[misc]


def test_a_feature_that_overflows_is_0_never_inf() -> None:
    x = np.ones((1, 6, 50))
    x[0, 0] = 1e200  # x^2 overflows to +inf: the RMS (and what divides by it) is +inf
    x[0, 1] = -1e307  # the sum overflows to -inf: the mean is -inf
    got = extract(x, np.ones((1, 50), bool)).reshape(6, len(FEATURES))
    assert np.all(np.isfinite(got))
    assert got[0, FEATURES.index("rms")] == 0.0 and got[0, FEATURES.index("peak")] == 1e200
    assert got[1, FEATURES.index("mean")] == 0.0


def test_a_run_without_delimiter_is_noise_only_beyond_four_frames() -> None:
    parser = codec.FrameParser()
    assert parser.feed(bytes(range(1, 201))) == [] and parser.bad_frames == 0  # 200: pending
    parser.feed(bytes(range(1, 101)))  # 300 > 4 * 64: noise, cut to its tail
    assert parser.bad_frames == 1


def test_hello_of_another_version_is_not_read_and_a_hello_is_frozen() -> None:
    name = b"1.0.0"
    tail = struct.pack("<BBHHHHQB", 7, 3, 1000, 5000, 50, 2000, 123, len(name)) + name
    for version in (0, 2):
        h = codec.decode_hello(struct.pack("<HH", 4, version) + tail)
        assert h == codec.Hello(4, version, 0, 0, 0, 0, 0, 0, 0, "")
    h = codec.decode_hello(struct.pack("<HH", 4, codec.PROTO_VERSION) + tail)
    assert h.n_chambers == 7
    with pytest.raises(AttributeError):
        h.version = 2  # type: ignore[misc]
