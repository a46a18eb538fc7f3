"""`--json` on every command that produces a result: one JSON object on stdout, errors
still one line on stderr."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import click
from recorder_helpers import run_cli, write_plan
from typer.main import get_command

from punctures.cli.main import app

PUNCTURES = [sys.executable, "-m", "punctures.cli.main"]


def _commands(command: click.Command, path: tuple[str, ...] = ()):
    subs = getattr(command, "commands", None)
    if not subs:
        yield " ".join(path), command
        return
    for name, sub in subs.items():
        yield from _commands(sub, (*path, name))


def test_every_command_has_json():
    commands = dict(_commands(get_command(app)))
    assert {"reproduce", "view", "rig emulate", "sim calibrate", "record"} <= set(commands)
    missing = [
        name
        for name, command in commands.items()
        if not any("--json" in p.opts for p in command.params)
    ]
    assert missing == []  # each produces a result a script may want


def test_view_json_says_what_was_saved(tmp_path, capsys):
    plan, folder, rrd = write_plan(tmp_path), tmp_path / "c", tmp_path / "v.rrd"
    code, _, err = run_cli(["record", str(plan), "--out", str(folder), "--limit", "4"], capsys)
    assert code == 0, err
    code, out, err = run_cli(["view", str(folder), "--save", str(rrd), "--json"], capsys)
    assert code == 0, err
    data = json.loads(out)
    assert data["saved"] == str(rrd) and rrd.stat().st_size > 0
    assert data["kind"] == "recording" and data["episodes"] == 4 and data["notes"] == []
    assert "logged 4/4 episodes" in err  # the progress, on stderr
    code, out, err = run_cli(
        ["view", str(tmp_path / "nothing"), "--save", str(rrd), "--json"], capsys
    )
    assert code == 2 and out == "" and err.startswith("error: ") and err.count("\n") == 1


def test_rig_emulate_json_is_one_line_while_it_serves(tmp_path):
    env = {**os.environ, "PUNCTURES_PROGRESS": "plain"}
    proc = subprocess.Popen(
        [*PUNCTURES, "rig", "emulate", "--json"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        stdin=subprocess.DEVNULL,
        text=True,
        cwd=tmp_path,
        env=env,
    )
    try:
        assert proc.stdout is not None
        first = json.loads(proc.stdout.readline())  # readable while the emulator still runs
        assert proc.poll() is None
        assert first["rig"] == f"serial:{first['port']}" and Path(first["port"]).exists()
        assert first["firmware"] == "firmware host build" and first["seed"] == 0
    finally:
        proc.send_signal(signal.SIGTERM)
        proc.communicate(timeout=60)
    assert proc.returncode == 0
