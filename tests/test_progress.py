"""Progress of long commands (`punctures.progress`): bars on a terminal, plain lines off
one, prompts never sharing a line with a bar, stdout left to the result."""

from __future__ import annotations

import io
import json

import pytest
from recorder_helpers import run_cli, write_plan
from test_record_operator import OperatorRig

from punctures.errors import InvalidInput
from punctures.progress import (
    BarProgress,
    Mode,
    Progress,
    as_progress,
    mode_from_env,
    open_progress,
)
from punctures.recorder import runner
from punctures.recorder.plans import load_plan

ESC = "\x1b["


def test_plain_lines_give_count_rate_and_time_left():
    lines: list[str] = []
    shown = Progress(lines.append, interval=0.0)
    with shown.task("recorded", 4, "episodes") as bar:
        bar.advance()
        bar.advance(2)
        assert lines[-1].startswith("recorded 3/4 episodes, ")
        assert "episodes/s" in lines[-1] and lines[-1].endswith("s left")
    assert lines[-1].startswith("recorded 3/4 episodes")  # the closing line, once
    assert len(lines) == 3
    shown.say("a status line")
    assert lines[-1] == "a status line"


def test_plain_lines_are_rationed_off_a_terminal():
    lines: list[str] = []
    shown = Progress(lines.append, interval=3600.0)
    bar = shown.task("read", 1000, "files")
    for _ in range(1000):
        bar.advance()
    assert lines == []  # nothing within the interval ...
    bar.close()
    bar.close()
    assert len(lines) == 1 and lines[0].startswith("read 1000/1000 files")  # ... but the end


def test_a_task_without_total_and_a_resumed_start():
    lines: list[str] = []
    shown = Progress(lines.append, interval=0.0)
    shown.task("seen", None, "chunks").update(7)
    assert lines[-1].startswith("seen 7 chunks, ") and "left" not in lines[-1]
    resumed = shown.task("recorded", 10, "episodes", done=6)
    assert resumed.rate() == 0.0  # the six recorded before do not count as this run's
    resumed.update(6)
    assert "time left unknown" in lines[-1]


def test_off_a_terminal_open_progress_writes_plain_lines():
    stream = io.StringIO()
    with open_progress(stream) as shown:
        assert not isinstance(shown, BarProgress)
        shown.say("hello")
        shown.task("trained", 2, "detectors").close()
    text = stream.getvalue()
    assert text.startswith("hello\ntrained 0/2 detectors") and ESC not in text


def test_on_a_terminal_a_bar_with_count_and_unit():
    stream = io.StringIO()
    with open_progress(stream, Mode.BAR) as shown:
        assert isinstance(shown, BarProgress) and shown.showing
        with shown.task("recorded", 10, "episodes") as bar:
            bar.update(3)
        shown.say("block 2/3 'punctured': set the puncture")
    assert not shown.showing
    text = stream.getvalue()
    assert "recorded" in text and "3/10" in text and "episodes" in text
    assert "block 2/3 'punctured'" in text and ESC in text


def test_paused_hides_the_bars_while_a_prompt_waits():
    shown = BarProgress(io.StringIO(), force_terminal=True)
    with shown.paused():
        assert not shown.showing
        with shown.paused():  # nested: still hidden, shown again only at the outer end
            pass
        assert not shown.showing
    assert shown.showing
    shown.close()


def test_operator_prompts_never_meet_a_running_bar(tmp_path, monkeypatch):
    monkeypatch.setattr(
        runner,
        "open_rig",
        lambda spec, *, seed, first_episode, last_end_ns=None, realtime=False: OperatorRig(
            seed=seed, first_episode=first_episode
        ),
    )
    plan = load_plan(str(write_plan(tmp_path)))
    stream = io.StringIO()
    shown = BarProgress(stream, force_terminal=True)
    seen: list[bool] = []

    def confirm(text: str) -> None:
        seen.append(shown.showing)
        stream.write(text + " ")  # what `input` would print

    result = runner.record_campaign(plan, tmp_path / "c", progress=shown, confirm=confirm)
    shown.close()
    assert result.complete and len(seen) == len(plan.blocks)
    assert seen == [False] * len(plan.blocks)  # the bar was stopped at every prompt
    assert f"{plan.count}/{plan.count}" in stream.getvalue()


def test_as_progress_takes_what_callers_give():
    lines: list[str] = []
    assert isinstance(as_progress(None), Progress)
    as_progress(None).say("nowhere")  # nothing happens
    as_progress(lines.append).say("through a callable")
    stream = io.StringIO()
    as_progress(stream).say("onto a stream")
    shown = Progress(lines.append)
    assert as_progress(shown) is shown
    assert lines == ["through a callable"] and stream.getvalue() == "onto a stream\n"


def test_the_environment_chooses_or_is_refused(monkeypatch):
    monkeypatch.setenv("PUNCTURES_PROGRESS", "off")
    stream = io.StringIO()
    open_progress(stream).say("silent")
    assert stream.getvalue() == ""
    monkeypatch.setenv("PUNCTURES_PROGRESS", "plain")
    assert mode_from_env() == Mode.PLAIN
    monkeypatch.setenv("PUNCTURES_PROGRESS", "sparkles")
    with pytest.raises(InvalidInput, match=r"PUNCTURES_PROGRESS.*sparkles.*bar, plain"):
        open_progress(io.StringIO())


def test_record_json_stays_alone_on_stdout(tmp_path, capsys):
    plan = write_plan(tmp_path)
    code, out, err = run_cli(["record", str(plan), "--out", str(tmp_path / "c"), "--json"], capsys)
    assert code == 0, err
    assert json.loads(out)["complete"] == 9  # stdout is the JSON object and nothing else
    assert "recorded 9/9 episodes" in err and ESC not in err  # plain lines off a terminal


def test_a_bad_progress_setting_is_one_line_exit_2(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("PUNCTURES_PROGRESS", "loud")
    plan = write_plan(tmp_path)
    code, out, err = run_cli(["record", str(plan), "--out", str(tmp_path / "c")], capsys)
    assert code == 2 and out == ""
    assert err.startswith("error: PUNCTURES_PROGRESS") and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "c").exists()


def test_operator_prompts_go_to_stderr_and_json_stays_whole(tmp_path, capsys, monkeypatch):
    """A rig that needs an operator: each block's prompt on stderr, Enter read from stdin,
    and stdout still the one JSON object."""
    monkeypatch.setattr(
        runner,
        "open_rig",
        lambda spec, *, seed, first_episode, last_end_ns=None, realtime=False: OperatorRig(
            seed=seed, first_episode=first_episode
        ),
    )
    monkeypatch.setattr("sys.stdin", io.StringIO("\n\n"))  # Enter, once per block
    plan = write_plan(tmp_path)
    code, out, err = run_cli(["record", str(plan), "--out", str(tmp_path / "c"), "--json"], capsys)
    assert code == 0, err
    assert json.loads(out)["complete"] == 9
    lines = err.splitlines()
    assert [line.split(":")[0] for line in lines if "press Enter" in line] == [
        "block 1/2 'working'",
        "block 2/2 'punctured'",
    ]  # each prompt a line of its own, the progress lines after them
    assert lines[-1].startswith("recorded 9/9 episodes")
    monkeypatch.setattr("sys.stdin", io.StringIO(""))  # closed: one line, resumable
    code, out, err = run_cli(["record", str(plan), "--out", str(tmp_path / "d")], capsys)
    assert code == 2 and "standard input closed while waiting for the operator" in err
