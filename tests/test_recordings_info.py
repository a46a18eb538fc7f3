"""`punctures recordings info`: what `mcap info` shows, counted by the one scanner, for
whole and cut files and campaign folders."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from recorder_helpers import chunk_spans, cli_output

from punctures.recorder.plans import parse_plan
from punctures.recorder.runner import record_campaign


@pytest.fixture(scope="module")
def campaign(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("rec") / "info"
    plan = parse_plan(
        {"name": "info", "protocol": "severity", "blocks": [{"chambers": [2, 5], "repetitions": 1}]}
    )
    record_campaign(plan, out, progress=None)
    return out


def test_info_agrees_with_the_mcap_library(campaign: Path) -> None:
    from mcap.reader import make_reader

    path = campaign / "session-0001.mcap"
    code, out, err = cli_output(["recordings", "info", str(path), "--json"])
    assert code == 0, err
    (f,) = json.loads(out)["files"]
    with open(path, "rb") as fh:
        summary = make_reader(fh).get_summary()
    assert summary is not None and summary.statistics is not None
    stats = summary.statistics
    by_topic = {
        c.topic: stats.channel_message_counts.get(cid, 0) for cid, c in summary.channels.items()
    }
    assert {t["topic"]: t["messages"] for t in f["topics"]} == by_topic
    assert f["messages"] == stats.message_count and f["chunks"] == stats.chunk_count
    offset = f["log_time_offset_ns"]  # start and end are on the rig clock, log times not
    assert offset > 0 and (f["start_ns"] + offset, f["end_ns"] + offset) == (
        stats.message_start_time,
        stats.message_end_time,
    )
    assert f["duration_s"] == pytest.approx(
        (stats.message_end_time - stats.message_start_time) * 1e-9
    )
    assert f["compression"] == {"zstd": stats.chunk_count} and f["bytes"] == path.stat().st_size
    assert f["whole"] and f["statistics_agree"] is True and f["problems"] == []
    assert (f["episodes_complete"], f["episodes_incomplete"], f["episode_ids"]) == (2, 0, "0-1")
    assert f["attachments"] == ["plan.yaml", "rig.json"] and f["format_version"] == "2"
    assert {"/imu", "/pressure", "/valves", "/episodes"} <= set(by_topic)
    code, text, _ = cli_output(["recordings", "info", str(path)])
    assert code == 0
    assert "duration:    " in text and "/imu" in text and "episodes:    2 complete" in text
    assert f"{by_topic['/imu']:,} msgs" in text


def test_info_on_a_cut_file_and_a_folder(campaign: Path, tmp_path: Path) -> None:
    data = (campaign / "session-0001.mcap").read_bytes()
    start, end = chunk_spans(data)[-1]
    cut = tmp_path / "cut" / "session-0001.mcap"
    cut.parent.mkdir()
    cut.write_bytes(data[: (start + end) // 2])  # inside the last chunk
    code, out, err = cli_output(["recordings", "info", str(cut), "--json"])
    assert code == 0, err
    (f,) = json.loads(out)["files"]
    assert not f["whole"] and f["statistics_agree"] is None
    # fast mode writes an episode as one chunk: the cut one is gone whole
    assert (f["episodes_complete"], f["episodes_incomplete"], f["episode_ids"]) == (1, 0, "0")
    assert f["problems"] and "cut off" in f["problems"][0]
    code, out, _ = cli_output(["recordings", "info", str(campaign), "--json"])
    info = json.loads(out)
    assert code == 0 and len(info["files"]) == 1 and info["total"]["episodes_complete"] == 2


def test_info_refuses_what_is_not_a_recording(tmp_path: Path) -> None:
    bad = tmp_path / "x.mcap"
    bad.write_bytes(b"not an mcap file at all")
    code, _, err = cli_output(["recordings", "info", str(bad)])
    assert code == 2 and "not an MCAP file" in err and "Traceback" not in err
    code, _, err = cli_output(["recordings", "info", str(tmp_path / "missing")])
    assert code == 2 and "does not exist" in err
    (tmp_path / "empty").mkdir()
    code, _, err = cli_output(["recordings", "info", str(tmp_path / "empty")])
    assert code == 2 and "holds no recordings" in err
