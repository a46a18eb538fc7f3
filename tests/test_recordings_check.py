"""`punctures recordings check` finds dropped and duplicated samples, gaps, relabelling."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
from recorder_helpers import (
    chunk_spans,
    crc_only_damage,
    inside_a_chunk,
    run_cli,
    write_two_episode_session,
)

from punctures.recorder.streams import EpisodeStream, ImuSamples


def _drop(stream: EpisodeStream, keep: np.ndarray) -> EpisodeStream:
    imu = stream.imu
    new = ImuSamples(
        imu.t_ns[keep],
        imu.seq[keep],
        imu.accel_counts[keep],
        imu.gyro_counts[keep],
        imu.accel_scale,
        imu.gyro_scale,
    )
    return dataclasses.replace(stream, imu=new)


def test_clean_file_is_ok(tmp_path, capsys) -> None:
    write_two_episode_session(tmp_path / "s.mcap", lambda s: s)
    code, out, _ = run_cli(["recordings", "check", str(tmp_path / "s.mcap")], capsys)
    assert code == 0 and "2 complete, 0 incomplete" in out and "ok: nothing damaged" in out


def test_dropped_samples_and_gaps(tmp_path, capsys) -> None:
    def tamper(s: EpisodeStream) -> EpisodeStream:
        keep = np.ones(len(s.imu), bool)
        keep[100:103] = False
        return _drop(s, keep)

    write_two_episode_session(tmp_path / "s.mcap", tamper)
    code, out, _ = run_cli(["recordings", "check", str(tmp_path / "s.mcap"), "--json"], capsys)
    report = json.loads(out)
    assert code == 1
    f = report["files"][0]
    assert f["channels"]["/imu"]["dropped"] == 3 and f["imu_gaps"] == 1
    assert f["imu_rate_hz"] == pytest.approx(1000.0)


def test_duplicated_samples(tmp_path, capsys) -> None:
    def tamper(s: EpisodeStream) -> EpisodeStream:
        idx = np.arange(len(s.imu))
        return _drop(s, np.concatenate([idx[:50], idx[49:50], idx[50:-1]]))

    write_two_episode_session(tmp_path / "s.mcap", tamper)
    code, out, _ = run_cli(["recordings", "check", str(tmp_path / "s.mcap")], capsys)
    assert code == 1 and "duplicated or out of order" in out


def test_not_an_mcap_and_missing_path(tmp_path, capsys) -> None:
    bad = tmp_path / "x.mcap"
    bad.write_bytes(b"hello world")
    code, out, _ = run_cli(["recordings", "check", str(bad)], capsys)
    assert code == 1 and "not an MCAP file" in out
    code, _, err = run_cli(["recordings", "check", str(tmp_path / "nope")], capsys)
    assert code == 2 and err.startswith("error: PATH")


def test_bit_flip_in_a_chunk_is_damage(tmp_path, capsys) -> None:
    path = tmp_path / "s.mcap"
    write_two_episode_session(path, lambda s: s)
    data = bytearray(path.read_bytes())
    data[inside_a_chunk(data, 0.5)] ^= 0xFF
    path.write_bytes(bytes(data))
    code, out, _ = run_cli(["recordings", "check", str(path)], capsys)
    assert code == 1 and "DAMAGED" in out


def test_sequence_jump_between_episodes_is_not_a_drop(tmp_path, capsys) -> None:
    # A serial device streams between episodes; only each window is recorded.
    def tamper(s: EpisodeStream) -> EpisodeStream:
        imu = dataclasses.replace(s.imu, seq=s.imu.seq + 1000)
        return dataclasses.replace(s, imu=imu)

    write_two_episode_session(tmp_path / "s.mcap", tamper)
    code, out, _ = run_cli(["recordings", "check", str(tmp_path / "s.mcap"), "--json"], capsys)
    assert code == 0, out
    assert json.loads(out)["files"][0]["channels"]["/imu"]["dropped"] == 0


def test_flagged_episode_is_reported(tmp_path, capsys) -> None:
    quality = {"bad_frames": 2, "lost_frames": 2, "imu_dropped": 2, "flagged": True}

    write_two_episode_session(
        tmp_path / "s.mcap", lambda s: dataclasses.replace(s, quality=quality)
    )
    code, out, _ = run_cli(["recordings", "check", str(tmp_path / "s.mcap"), "--json"], capsys)
    f = json.loads(out)["files"][0]
    assert code == 1 and f["episodes_flagged"] == {
        "1": "2 damaged frames, 2 frames lost, 2 IMU samples missing"
    }
    code, out, _ = run_cli(["recordings", "check", str(tmp_path / "s.mcap")], capsys)
    assert code == 1 and "episode 1 flagged by the rig: 2 damaged frames" in out


def test_a_damaged_chunk_mid_campaign_says_what_to_do(tmp_path, capsys) -> None:
    from recorder_helpers import write_plan

    plan = write_plan(tmp_path)
    out = tmp_path / "camp"
    assert run_cli(["record", str(plan), "--out", str(out)], capsys)[0] == 0
    session = out / "session-0001.mcap"
    data = bytearray(session.read_bytes())
    at = crc_only_damage(data, 0.25, b"ZZZZ")
    data[at : at + 4] = b"ZZZZ"  # inside an early episode's chunk
    session.write_bytes(bytes(data))
    code, report, _ = run_cli(["recordings", "check", str(out)], capsys)
    assert code == 1 and "fails its CRC" in report
    assert "whole, with damage" in report and "resume with --resume" not in report
    assert "missing between complete episodes" in report
    code, _, err = run_cli(["record", str(plan), "--out", str(out), "--resume"], capsys)
    assert code == 1 and "record it again into a new folder" in err


def _variants(tmp_path: Path) -> dict[str, Path]:
    """One recording cut three ways: inside its last chunk (truncated), just after it
    (cut at a record boundary), and just after it with that chunk's data damaged."""
    whole = tmp_path / "whole.mcap"
    write_two_episode_session(whole, lambda s: s)
    data = whole.read_bytes()
    start, end = chunk_spans(data)[-1]
    flipped = bytearray(data[:end])
    flipped[start + 100] ^= 0xFF
    out = {
        "truncated": data[: (start + end) // 2],
        "cut": data[:end],
        "corrupt": bytes(flipped),
    }
    for name, content in out.items():
        (tmp_path / f"{name}.mcap").write_bytes(content)
    return {name: tmp_path / f"{name}.mcap" for name in out}


def test_the_scanner_reports_the_kind_of_problem(tmp_path) -> None:
    from punctures.recorder.kinds import ProblemKind
    from punctures.recorder.mcap_scan import McapStream, scan_mcap

    files = _variants(tmp_path)
    expect = {
        "truncated": [ProblemKind.TRUNCATED],
        "cut": [ProblemKind.CUT],
        "corrupt": [ProblemKind.CORRUPT_CHUNK, ProblemKind.CUT],  # in file order
    }
    for name, path in files.items():
        scan = scan_mcap(path)
        assert [p.kind for p in scan.problems] == expect[name], name
        assert not scan.complete and scan.is_mcap
        stream = McapStream(path)
        for _ in stream:
            pass
        assert stream.scan.problems == scan.problems, name
        # damage is all but the cut itself
        assert [p.kind for p in scan.damage()] == [
            k for k in expect[name] if k is ProblemKind.CORRUPT_CHUNK
        ]
    bad = tmp_path / "x.mcap"
    bad.write_bytes(b"hello world")
    scan = scan_mcap(bad)
    assert [p.kind for p in scan.problems] == [ProblemKind.NOT_MCAP]
    assert not scan.is_mcap


def test_a_cut_file_is_not_damage_a_corrupt_one_is(tmp_path, capsys) -> None:
    from punctures.recorder.check import check_file
    from punctures.recorder.kinds import ProblemKind

    files = _variants(tmp_path)
    for name in ("truncated", "cut"):
        report, s = check_file(files[name])
        assert not report.whole and report.note == s.scan.problems[0].text
        assert report.problems == [], name  # the cut alone is no damage
    report, s = check_file(files["corrupt"])
    corrupt = s.scan.problems[0]
    assert corrupt.kind is ProblemKind.CORRUPT_CHUNK
    assert not report.whole and report.problems == [corrupt.text]
    code, out, _ = run_cli(["recordings", "check", str(files["corrupt"])], capsys)
    assert code == 1 and corrupt.text in out.split("DAMAGED:")[1]
