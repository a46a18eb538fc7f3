"""The serial rig's host side: frames per second the parser handles, against what the
link carries at 1 kHz.

A synthetic device stream with the firmware's mix of telemetry (IMU at 1 kHz, pressure
at 500 Hz, tip force at 80 Hz, status at 10 Hz, valve events) is fed to the host in
serial-sized reads: first the frame parser alone (COBS + CRC), then the parser and the
link's filing of every frame (decoding and buffering, `Inbox.file`), which is what
the reader thread does. Target (issue 4): at least 20,000 frames per second.
"""

from __future__ import annotations

import os
import struct
import time

from punctures.recorder.serial import codec
from punctures.recorder.serial.inbox import Inbox

TARGET_FPS = 20_000.0
SECONDS = 20  # of device output
READ_BYTES = 512  # a pyserial read at 1 Mbaud returns a few hundred bytes


def device_stream(seconds: int) -> tuple[bytes, int]:
    """`seconds` of telemetry as the firmware sends it; (bytes, frames)."""
    frames: list[bytes] = []
    seq = p_seq = f_seq = 0

    def add(msg_type: int, body: bytes) -> None:
        nonlocal seq
        frames.append(codec.encode_frame(msg_type, seq, body))
        seq = (seq + 1) & 0xFFFF

    for ms in range(seconds * 1000):
        t_us = ms * 1000
        add(codec.TLM_IMU, struct.pack("<II6h", ms, t_us, 120, -40, 16384, 3, -2, 1))
        if ms % 2 == 0:
            add(codec.TLM_PRESSURE, struct.pack("<IIB7H", p_seq, t_us, 0x7F, *range(400, 407)))
            p_seq += 1
        if ms % 12 == 0:  # 80 Hz, about
            add(codec.TLM_FORCE, struct.pack("<IIi", f_seq, t_us, 8000 + ms % 50))
            f_seq += 1
        if ms % 100 == 0:
            add(codec.TLM_STATUS, struct.pack("<QHBBHHB", t_us, 0, 1, 0x09, 0, 0, 0))
        if ms % 500 == 0:
            add(codec.TLM_VALVE, struct.pack("<IBBBB", t_us, 3, 0, ms % 1000 == 0, 0))
    return b"".join(frames), len(frames)


def _rate(data: bytes, filing: bool) -> float:
    """Frames per second through the parser (and the inbox's filing, with `filing`)."""
    inbox = Inbox()  # the reader's code path, without a port
    start = time.perf_counter()
    n = 0
    for i in range(0, len(data), READ_BYTES):
        frames = inbox.parser.feed(data[i : i + READ_BYTES])
        n += len(frames)
        if filing:
            for f in frames:
                inbox.file(f)
    elapsed = time.perf_counter() - start
    assert inbox.parser.bad_frames == 0 and inbox.lost_frames == 0
    return n / elapsed


def main() -> bool:
    affinity = os.sched_getaffinity(0)
    os.sched_setaffinity(0, {min(affinity)})  # one core, whatever the machine has
    try:
        data, n_frames = device_stream(SECONDS)
        parse = max(_rate(data, filing=False) for _ in range(3))
        full = max(_rate(data, filing=True) for _ in range(3))
    finally:
        os.sched_setaffinity(0, affinity)
    w = codec.WIRE_BYTES
    link_bps = codec.BYTES_PER_SECOND
    imu_bps = 1000 * w["imu"]
    full_bps = imu_bps + 500 * w["pressure"] + 80 * w["force"] + 10 * w["status"]
    frames_per_s = 1000 + 500 + 80 + 10
    print(f"   link: {codec.BAUD:,} baud, 8N1 = {link_bps:,} bytes/s")
    print(
        f"   bytes per sample on the wire (COBS frame with CRC and delimiter): IMU {w['imu']}, "
        f"pressure (7 chambers) {w['pressure']}, force {w['force']}, status {w['status']}"
    )
    print(
        f"   at 1 kHz IMU alone: {imu_bps:,} bytes/s = {100 * imu_bps / link_bps:.0f} % of the "
        f"link (headroom {link_bps / imu_bps:.1f}x)"
    )
    print(
        f"   at 1 kHz IMU + 500 Hz pressure + 80 Hz force + status: {full_bps:,} bytes/s = "
        f"{100 * full_bps / link_bps:.0f} % of the link (headroom {link_bps / full_bps:.1f}x), "
        f"{frames_per_s:,} frames/s"
    )
    print(f"   stream: {n_frames:,} frames, {len(data):,} bytes, reads of {READ_BYTES} bytes")
    ok = min(parse, full) >= TARGET_FPS
    print(f"   host parser (COBS + CRC): {parse:,.0f} frames/s")
    print(
        f"   parser + filing (what the reader thread does): {full:,.0f} frames/s = "
        f"{full / frames_per_s:.0f}x the 1 kHz stream (target >= {TARGET_FPS:,.0f} frames/s): "
        f"{'ok' if ok else 'BELOW TARGET'}"
    )
    return ok


if __name__ == "__main__":
    main()
