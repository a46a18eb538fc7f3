"""The wire protocol: COBS, CRC, frames, and the parser's handling of damage."""

from __future__ import annotations

import random
import re
from pathlib import Path

import pytest

from punctures.recorder.serial import codec

PROTOCOL_H = Path(__file__).parent.parent / "recorder/src/firmware/softbot_firmware/src/protocol.h"


def test_crc_is_ccitt_false() -> None:
    assert codec.crc16(b"123456789") == 0x29B1


@pytest.mark.parametrize("n", [0, 1, 5, 253, 254, 255, 600])
def test_cobs_round_trip(n: int) -> None:
    rng = random.Random(n)
    for _ in range(20):
        data = bytes(rng.choice([0, 0, 1, 7, 255, rng.randrange(256)]) for _ in range(n))
        enc = codec.cobs_encode(data)
        assert b"\x00" not in enc
        assert codec.cobs_decode(enc) == data


def test_frame_round_trip_and_constants_match_firmware() -> None:
    frame = codec.encode_frame(codec.TLM_IMU, 513, bytes(range(20)))
    assert frame.endswith(b"\x00") and frame.count(0) == 1
    (parsed,) = codec.FrameParser().feed(frame)
    assert (parsed.type, parsed.seq, parsed.body) == (codec.TLM_IMU, 513, bytes(range(20)))
    header = PROTOCOL_H.read_text()
    for name, value in re.findall(r"#define ((?:CMD|TLM|CAP|FLAG)_\w+) (0x[0-9A-F]+)u", header):
        assert getattr(codec, name) == int(value, 16), name
    assert f"#define PROTO_VERSION {codec.PROTO_VERSION}u" in header
    assert f"#define FW_MAX_PULSE_MS {codec.FW_MAX_PULSE_MS}u" in header


def _stream(n: int) -> list[bytes]:
    return [codec.encode_frame(codec.TLM_IMU, i, i.to_bytes(4, "little") * 5) for i in range(n)]


def test_corrupted_dropped_and_noise_bytes_are_rejected_and_counted() -> None:
    frames = _stream(100)
    damaged = list(frames)
    damaged[10] = damaged[10][:5] + bytes([damaged[10][5] ^ 0x40]) + damaged[10][6:]  # flip
    damaged[20] = damaged[20][:7] + damaged[20][8:]  # one byte dropped
    damaged[30] = bytes(random.Random(1).randrange(256) for _ in range(300))  # noise burst
    parser = codec.FrameParser()
    got = []
    data = b"".join(damaged)
    for i in range(0, len(data), 37):  # arbitrary chunking, as a serial port delivers
        got += parser.feed(data[i : i + 37])
    seqs = [f.seq for f in got]
    assert 10 not in seqs and 20 not in seqs and 30 not in seqs
    # Noise without a delimiter at its end may take the next frame with it: at most one.
    assert 96 <= len(got) <= 97
    for f in got:  # no frame carries another's content
        assert f.body == f.seq.to_bytes(4, "little") * 5
    assert parser.bad_frames >= 3


def test_host_parser_throughput_smoke() -> None:
    data = b"".join(_stream(5000))
    parser = codec.FrameParser()
    assert len(parser.feed(data)) == 5000
