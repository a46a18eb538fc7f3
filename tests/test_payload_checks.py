"""Payloads that cannot be decoded, episodes recorded twice, format versions not read:
`recordings check` names them, the datasets build, the viewer and the readers leave the
episodes out or refuse, with the reason, never a traceback (issue 13 item 2, issue 14)."""

from __future__ import annotations

import json
import shutil
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from recorder_helpers import build_args, cli_output

from punctures.recorder import mcap_format as fmt
from punctures.recorder.plans import parse_plan
from punctures.recorder.runner import record_campaign

RECIPE = "name: small\nsplits: {ratios: {test: 1.0}}\nrequire: {min_episodes: 1}\n"


@pytest.fixture(autouse=True)
def _cwd(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)


@pytest.fixture(scope="module")
def campaign(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("rec") / "small"
    plan = parse_plan({"name": "small", "blocks": [{"chambers": [1, 2, 3], "repetitions": 1}]})
    record_campaign(plan, out, progress=None)
    return out


def _rewrite(
    src: Path,
    dst: Path,
    change: Callable[[str, int, bytes], bytes],
    metadata: Callable[[str, dict[str, str]], dict[str, str]] = lambda _n, m: m,
) -> None:
    """`src` written again by the stock `mcap` writer, each payload through `change`
    (topic, log time, payload) and each metadata record through `metadata`."""
    from mcap.reader import make_reader
    from mcap.writer import Writer

    with open(src, "rb") as fh, open(dst, "wb") as out:
        reader = make_reader(fh)
        summary = reader.get_summary()
        assert summary is not None
        w = Writer(out)
        w.start(profile="", library="test")
        schema_ids = {
            sid: w.register_schema(s.name, s.encoding, s.data) for sid, s in summary.schemas.items()
        }
        channel_ids = {
            cid: w.register_channel(
                c.topic, c.message_encoding, schema_ids[c.schema_id], c.metadata
            )
            for cid, c in summary.channels.items()
        }
        for m in reader.iter_metadata():
            w.add_metadata(m.name, metadata(m.name, dict(m.metadata)))
        for _, channel, message in reader.iter_messages(log_time_order=False):
            w.add_message(
                channel_ids[channel.id],
                message.log_time,
                change(channel.topic, message.log_time, message.data),
                message.publish_time,
                message.sequence,
            )
        w.finish()


def _random_imu(window: tuple[int, int] | None = None) -> Callable[[str, int, bytes], bytes]:
    """Random bytes of the right size for every `/imu` payload (inside `window`)."""
    rng = np.random.default_rng(0)

    def change(topic: str, t: int, data: bytes) -> bytes:
        if topic != fmt.TOPIC_IMU or (window is not None and not window[0] <= t <= window[1]):
            return data
        return rng.integers(0, 256, len(data), dtype=np.uint8).tobytes()

    return change


def _episode_window(path: Path, episode: int) -> tuple[int, int]:
    from punctures.recorder.session_reader import read_session

    read = read_session(path)
    labels, offset = read.episodes[episode].labels, read.scan.clock_offset_ns
    return int(labels["start_ns"]) + offset, int(labels["end_ns"]) + offset  # as log times


def _copy(campaign: Path, tmp_path: Path) -> Path:
    dst = tmp_path / "rec" / campaign.name
    shutil.copytree(campaign, dst)
    return dst


def test_random_imu_payloads_fail_the_check_per_episode(campaign: Path, tmp_path: Path) -> None:
    bad = tmp_path / "random.mcap"
    _rewrite(campaign / "session-0001.mcap", bad, _random_imu())
    code, out, err = cli_output(["recordings", "check", str(bad)])
    assert code == 1, out
    damaged = out.split("DAMAGED:")[1]
    for episode in range(3):
        assert f"episode {episode} is damaged:" in damaged
    assert "/imu messages cannot be decoded" in damaged and "Traceback" not in err
    code, out, _ = cli_output(["recordings", "check", str(bad), "--json", "--episodes"])
    report = json.loads(out)
    assert code == 1 and report["ok"] is False
    reasons = report["files"][0]["episodes_incomplete"]
    assert sorted(reasons) == ["0", "1", "2"]
    assert all("/imu messages cannot be decoded" in r for r in reasons.values())


def test_one_damaged_episode_is_left_out_by_every_reader(campaign: Path, tmp_path: Path) -> None:
    from punctures.datasets.reader import ReadReport, read_folders
    from punctures.viewer.read_mcap import read_recordings

    camp = _copy(campaign, tmp_path)
    session = camp / "session-0001.mcap"
    window = _episode_window(session, 1)
    _rewrite(campaign / "session-0001.mcap", session, _random_imu(window))
    code, out, _ = cli_output(["recordings", "check", str(camp)])
    assert code == 1 and "episode 1 is damaged" in out and "episode 0 is damaged" not in out
    # the datasets reader: episodes 0 and 2, episode 1 left out with the reason
    report = ReadReport()
    assert [e.index for e in read_folders([camp], report)] == [0, 2]
    assert [(lo.index, "cannot be decoded" in lo.reason) for lo in report.left_out] == [(1, True)]
    # a build: the same, no traceback
    cat = tmp_path / "cat" / "catalog.yaml"
    (tmp_path / "small.yaml").write_text(RECIPE)
    code, out, err = cli_output(build_args(tmp_path / "small.yaml", camp, cat, as_json=True))
    assert code == 0, err
    result = json.loads(out)
    assert result["rows"] == 2 and "cannot be decoded" in result["left_out"][0]["reason"]
    # the viewer: episode 1 not shown, and why
    episodes, notes = read_recordings([session])
    assert [e.key.rsplit("/", 1)[1] for e in episodes] == ["0", "2"]
    assert any("episode 1 not shown" in n and "cannot be decoded" in n for n in notes)


def test_random_payloads_on_every_topic_never_raise(campaign: Path, tmp_path: Path) -> None:
    """Every payload random (boundaries too): readers report, nothing raises."""
    from punctures.datasets.reader import ReadReport, read_folders
    from punctures.viewer.read_mcap import read_recordings

    rng = np.random.default_rng(1)
    camp = tmp_path / "rec" / "small"
    camp.mkdir(parents=True)
    _rewrite(
        campaign / "session-0001.mcap",
        camp / "session-0001.mcap",
        lambda _topic, _t, data: rng.integers(0, 256, len(data), dtype=np.uint8).tobytes(),
    )
    code, _, err = cli_output(["recordings", "check", str(camp / "session-0001.mcap")])
    assert code == 1 and "Traceback" not in err
    assert list(read_folders([camp], ReadReport())) == []
    episodes, _ = read_recordings([camp / "session-0001.mcap"])
    assert episodes == []
    code, _, err = cli_output(build_args("dataset1", camp, tmp_path / "c" / "catalog.yaml"))
    assert code in (1, 2) and "Traceback" not in err and "DecodeError" not in err


def test_an_episode_recorded_twice_is_refused_unless_told_which_to_keep(
    campaign: Path, tmp_path: Path
) -> None:
    from punctures.viewer.read_mcap import read_recordings

    camp = _copy(campaign, tmp_path)
    shutil.copy(camp / "session-0001.mcap", camp / "session-0002.mcap")
    (tmp_path / "small.yaml").write_text(RECIPE)
    cat = tmp_path / "cat" / "catalog.yaml"
    code, _, err = cli_output(build_args(tmp_path / "small.yaml", camp, cat))
    assert code == 1 and "3 episodes are complete in more than one file" in err
    assert "small: episode 0 in session-0001.mcap, session-0002.mcap" in err
    assert "--duplicates first" in err and not cat.exists()
    for keep, dropped in (("last", "session-0001.mcap"), ("first", "session-0002.mcap")):
        args = build_args(tmp_path / "small.yaml", camp, cat, f"1.0.{keep == 'first':d}")
        code, out, err = cli_output([*args, "--duplicates", keep, "--json"])
        assert code == 0, err
        result = json.loads(out)
        assert result["rows"] == 3
        left = result["left_out"]
        assert len(left) == 3 and all(lo["source"].endswith(dropped) for lo in left)
        assert all(f"--duplicates {keep}" in lo["reason"] for lo in left)
    code, _, err = cli_output([*build_args("small.yaml", camp, cat, "1.0.2"), "--duplicates", "x"])
    assert code == 2 and "--duplicates" in err and "refuse, first, last" in err
    episodes, notes = read_recordings(sorted(camp.glob("session-*.mcap")))
    assert episodes == [] and sum("complete in 2 files" in n for n in notes) == 3


def test_format_versions_not_read_are_named(campaign: Path, tmp_path: Path) -> None:
    from punctures.datasets.reader import ReadReport, read_folders

    camp = tmp_path / "rec" / "small"
    camp.mkdir(parents=True)
    session = camp / "session-0001.mcap"

    def version_9(name: str, values: dict[str, str]) -> dict[str, str]:
        return {**values, "format_version": "9"} if name == fmt.METADATA_SESSION else values

    _rewrite(campaign / "session-0001.mcap", session, lambda _t, _l, d: d, version_9)
    code, out, _ = cli_output(["recordings", "check", str(session)])
    assert code == 1 and "recording format version '9' is not one this toolkit reads" in out
    report = ReadReport()
    assert list(read_folders([camp], report)) == []
    assert any("version '9'" in p for p in report.files[0].problems)
    code, _, err = cli_output(["view", str(session), "--save", str(tmp_path / "v.rrd")])
    assert code == 2 and "version '9'" in err
    # another MCAP major version in the magic
    data = bytearray(session.read_bytes())
    data[5] = ord("1")
    session.write_bytes(bytes(data))
    code, out, _ = cli_output(["recordings", "check", str(session)])
    assert code == 1 and "MCAP version 1 is not read by this toolkit" in out
