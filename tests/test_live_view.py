"""`record --view` / `diagnose --view`: the campaign streamed to rerun while it records,
as `punctures view` shows the folder afterwards, and recording never waiting on it."""

from __future__ import annotations

import json
import threading

import numpy as np
import pytest
import rerun as rr
from recorder_helpers import run_cli, write_plan
from test_diagnosis import train_small_models

from punctures.recorder.plans import load_plan
from punctures.recorder.runner import record_campaign
from punctures.recorder.session_reader import read_session
from punctures.viewer.live import LiveView
from punctures.viewer.readback import read_rrd


def _episodes(rrd) -> set[str]:
    """The episode roots a saved view holds (`/episodes/<campaign>/<session>/<id>`)."""
    return {path.split("/imu/")[0] for path in read_rrd(rrd) if "/imu/" in path}


def test_record_view_streams_every_episode_as_view_shows_the_folder(tmp_path, capsys):
    plan, out, live = write_plan(tmp_path), tmp_path / "c", tmp_path / "live.rrd"
    args = ["record", str(plan), "--out", str(out), "--limit", "6", "--view-to", str(live)]
    code, stdout, err = run_cli([*args, "--json"], capsys)
    assert code == 0, err
    assert json.loads(stdout)["live_view"] == {"offered": 6, "shown": 6, "dropped": 0}
    code, _, err = run_cli(["view", str(out), "--save", str(tmp_path / "after.rrd")], capsys)
    assert code == 0, err
    streamed, after = read_rrd(live), read_rrd(tmp_path / "after.rrd")
    assert _episodes(live) == _episodes(tmp_path / "after.rrd") and len(_episodes(live)) == 6
    for path, data in after.items():  # same entities, same samples, same times
        if "/imu/" in path:
            assert np.array_equal(streamed[path].scalars(), data.scalars()), path
            assert np.array_equal(streamed[path].time("episode_time"), data.time("episode_time")), (
                path
            )


def test_a_blocked_viewer_does_not_hold_up_recording(tmp_path):
    """The viewer takes nothing while the campaign records: every episode is on disk, the
    live view shows at most what its queue held, and the rest is counted as dropped."""
    release, entered = threading.Event(), threading.Event()

    def stuck_viewer(rec, ep):
        entered.set()
        release.wait()

    rec = rr.RecordingStream("test-live")
    memory = rec.memory_recording()  # noqa: F841 - kept: the sink lives as long as it
    live = LiveView(rec, "small", capacity=2, log=stuck_viewer)
    plan = load_plan(str(write_plan(tmp_path)))
    result = record_campaign(plan, tmp_path / "c", limit=8, observer=live.offer)
    assert entered.is_set() and live.stats.shown == 0  # the viewer is still stuck ...
    assert result.recorded == 8  # ... and the campaign is recorded all the same
    assert sum(e.complete for e in read_session(tmp_path / "c" / "session-0001.mcap").episodes) == 8
    assert live.stats.offered == 8 and live.stats.dropped >= 8 - 3  # 2 queued, 1 in the viewer
    release.set()
    stats = live.close()
    assert stats.shown + stats.dropped == stats.offered == 8 and 1 <= stats.shown <= 3


def test_closing_gives_up_on_a_viewer_that_never_returns(tmp_path):
    release = threading.Event()
    rec = rr.RecordingStream("test-live")
    memory = rec.memory_recording()  # noqa: F841 - kept: the sink lives as long as it
    live = LiveView(rec, "small", capacity=4, log=lambda rec, ep: release.wait())
    record_campaign(load_plan(str(write_plan(tmp_path))), tmp_path / "c", observer=live.offer)
    stats = live.close(wait_s=0.2)
    assert stats.offered == 9 and stats.shown == 0 and stats.dropped == 9
    release.set()


def test_a_viewer_that_fails_ends_the_live_view_not_the_recording(tmp_path):
    def gone(rec, ep):
        raise ConnectionError("viewer went away")

    rec = rr.RecordingStream("test-live")
    memory = rec.memory_recording()  # noqa: F841 - kept: the sink lives as long as it
    live = LiveView(rec, "small", log=gone)
    result = record_campaign(
        load_plan(str(write_plan(tmp_path))), tmp_path / "c", observer=live.offer
    )
    stats = live.close()
    assert result.complete and isinstance(live.error, ConnectionError)
    assert stats.shown == 0 and stats.dropped == stats.offered == 9


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--view-to", "live.txt"], "--view-to: live.txt is neither FILE.rrd nor"),
        (["--view-to", "no/such/live.rrd"], "--view-to: folder no/such does not exist"),
        (["--view", "--view-to", "live.rrd"], "--view: give --view or --view-to, not both"),
    ],
)
def test_bad_view_options_are_one_line_before_recording(
    tmp_path, capsys, monkeypatch, extra, message
):
    monkeypatch.chdir(tmp_path)
    plan = write_plan(tmp_path)
    code, out, err = run_cli(["record", str(plan), "--out", "c", *extra], capsys)
    assert code == 2 and out == "" and err.startswith(f"error: {message}"), err
    assert len(err.strip().splitlines()) == 1 and not (tmp_path / "c").exists()


def test_diagnose_view_shows_the_sweep_as_view_shows_its_recording(tmp_path, capsys):
    models = train_small_models(tmp_path / "models")
    live, sweep = tmp_path / "live.rrd", tmp_path / "sweep"
    code, out, err = run_cli(
        ["diagnose", "--models", str(models), "--puncture", "4:1.5", "--out", str(sweep),
         "--view-to", str(live), "--json"],
        capsys,
    )  # fmt: skip
    assert code == 0, err
    data = json.loads(out)
    assert data["punctured"] == [4] and data["live_view"]["shown"] == 7
    code, _, err = run_cli(["view", str(sweep), "--save", str(tmp_path / "after.rrd")], capsys)
    assert code == 0, err
    assert _episodes(live) == _episodes(tmp_path / "after.rrd") and len(_episodes(live)) == 7
