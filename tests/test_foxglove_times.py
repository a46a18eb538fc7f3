"""Wall-clock log times (recording format 2), the rig clock kept beside them, and old
recordings (format 1: log times on the rig clock) read as before.

A session's first message is logged at its `created_utc` (here `SOURCE_DATE_EPOCH`), later
ones advanced by the rig clock; the `punctures.clock` metadata holds the offset, and every
reader of the toolkit works on the rig clock whichever version it reads.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from recorder_helpers import cli_output, write_plan

from punctures.recorder import mcap_format as fmt
from punctures.recorder.check import check_file
from punctures.recorder.info import format_info, recording_info
from punctures.recorder.kinds import ProblemKind
from punctures.recorder.mcap_scan import scan_mcap
from punctures.recorder.session_reader import read_session

EPOCH_S = 1_767_268_800  # 2026-01-01T12:00:00Z


@pytest.fixture(scope="module")
def session(tmp_path_factory: pytest.TempPathFactory) -> Path:
    tmp = tmp_path_factory.mktemp("times")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("SOURCE_DATE_EPOCH", str(EPOCH_S))
        code, _, err = cli_output(["record", str(write_plan(tmp)), "--out", str(tmp / "rec")])
    assert code == 0, err
    return tmp / "rec" / "session-0001.mcap"


def _stock(path: Path) -> tuple[dict[str, list[int]], dict[str, dict[str, str]], object]:
    """Log times per topic, metadata and summary statistics through the `mcap` package."""
    from mcap.reader import make_reader

    times: dict[str, list[int]] = {}
    with path.open("rb") as fh:
        reader = make_reader(fh)
        for _, channel, message in reader.iter_messages(log_time_order=False):
            assert message.publish_time == message.log_time
            times.setdefault(channel.topic, []).append(message.log_time)
        metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
        stats = reader.get_summary().statistics  # type: ignore[union-attr]
    return times, metadata, stats


def test_log_times_are_utc_from_the_session_start(session: Path) -> None:
    times, metadata, stats = _stock(session)
    offset = int(metadata[fmt.METADATA_CLOCK][fmt.CLOCK_OFFSET_KEY])
    assert metadata[fmt.METADATA_SESSION]["format_version"] == "2"
    assert metadata[fmt.METADATA_SESSION]["created_utc"] == "2026-01-01T12:00:00Z"
    first = min(min(t) for t in times.values())
    assert first == EPOCH_S * 1_000_000_000 == stats.message_start_time  # type: ignore[attr-defined]
    # the rig clock beside them: log time - offset is the rig's time, as the boundaries say
    read = read_session(session)
    assert read.scan.clock_offset_ns == offset > 0
    ep = read.episodes[0]
    assert first - offset == ep.labels["start_ns"]
    imu = read.channel("/imu")
    assert imu is not None
    assert np.array_equal(imu.log_time + offset, np.array(times["/imu"], np.int64))
    assert np.all(np.diff(imu.log_time) > 0)  # monotonic, one clock
    ends = [e.end["end_ns"] for e in read.episodes if e.end is not None]  # type: ignore[index]
    assert max(max(t) for t in times.values()) - offset == max(ends)
    text = format_info(recording_info(session))
    assert "(rig clock) = 2026-01-01T12:00:00.000000Z (log time)" in text


def test_same_epoch_same_bytes(session: Path, tmp_path: Path, monkeypatch) -> None:
    """The offset comes from the fixed creation time: same seed, same file, byte for byte."""
    monkeypatch.setenv("SOURCE_DATE_EPOCH", str(EPOCH_S))
    code, _, err = cli_output(["record", str(write_plan(tmp_path)), "--out", str(tmp_path / "r")])
    assert code == 0, err
    assert (tmp_path / "r" / "session-0001.mcap").read_bytes() == session.read_bytes()


def _as_format_1(src: Path, dst: Path) -> None:
    """`src` rewritten as a format-1 recording: rig-clock log times, no clock record."""
    from mcap.reader import make_reader
    from mcap.writer import Writer

    with src.open("rb") as fh:
        reader = make_reader(fh)
        summary = reader.get_summary()
        assert summary is not None
        metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
        offset = int(metadata.pop(fmt.METADATA_CLOCK)[fmt.CLOCK_OFFSET_KEY])
        metadata[fmt.METADATA_SESSION]["format_version"] = "1"
        attachments = list(reader.iter_attachments())
        messages = list(reader.iter_messages(log_time_order=False))
    with dst.open("wb") as out:
        w = Writer(out)
        w.start(profile="", library="softbot-punctures format-1 fixture")
        ids = {}
        for sid, schema in summary.schemas.items():
            ids[sid] = w.register_schema(schema.name, schema.encoding, schema.data)
        chans = {}
        for cid, ch in summary.channels.items():
            chans[cid] = w.register_channel(
                ch.topic, ch.message_encoding, ids[ch.schema_id], dict(ch.metadata)
            )
        for name, values in metadata.items():
            w.add_metadata(name, values)
        for a in attachments:
            w.add_attachment(a.create_time, a.log_time, a.name, a.media_type, a.data)
        for _, ch, m in messages:
            t = m.log_time - offset
            w.add_message(chans[ch.id], t, m.data, t, m.sequence)
        w.finish()


def test_format_1_recordings_read_as_before(session: Path, tmp_path: Path) -> None:
    old = tmp_path / "session-0001.mcap"
    _as_format_1(session, old)
    new_read, old_read = read_session(session), read_session(old)
    assert old_read.scan.clock_offset_ns == 0 and old_read.version is None
    assert [e.labels for e in old_read.episodes] == [e.labels for e in new_read.episodes]
    assert [e.found for e in old_read.episodes] == [e.found for e in new_read.episodes]
    for topic in ("/imu", "/valves", "/pressure", "/tip_force", "/episodes"):
        a, b = new_read.channel(topic), old_read.channel(topic)
        assert a is not None and b is not None
        assert np.array_equal(np.sort(a.log_time), np.sort(b.log_time)), topic
    new_report, _ = check_file(session)
    old_report, _ = check_file(old)
    assert old_report.problems == new_report.problems == []
    assert old_report.episodes_complete == new_report.episodes_complete != []
    old_info, new_info = recording_info(old).files[0], recording_info(session).files[0]
    assert (old_info.start_ns, old_info.end_ns) == (new_info.start_ns, new_info.end_ns)
    assert old_info.log_time_offset_ns == 0 and "(log time)" not in format_info(recording_info(old))


def test_a_bad_clock_record_is_named(session: Path, tmp_path: Path) -> None:
    """A clock offset that is no number is damage of that record, said in one line."""
    data = session.read_bytes()
    key = fmt.CLOCK_OFFSET_KEY.encode()
    at = data.index(key) + len(key)
    value_len = int.from_bytes(data[at : at + 4], "little")
    digits = data[at + 4 : at + 4 + value_len]
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(data[: at + 4] + b"x" * len(digits) + data[at + 4 + len(digits) :])
    scan = scan_mcap(bad)
    kinds = [p.kind for p in scan.problems]
    assert kinds == [ProblemKind.MALFORMED_RECORD]
    assert "log_time_offset_ns 'xxxx" in scan.problems[0].text
