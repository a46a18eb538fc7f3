"""Shared helpers of the recorder tests: small plans and running the CLI in-process."""

from __future__ import annotations

import contextlib
import io
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from punctures.cli.main import main

SMALL_PLAN = """\
name: small
protocol: severity
blocks:
  - name: working
    condition: {punctures: {}, contact: false}
    chambers: [1, 2, 3]
    repetitions: 2
  - name: punctured
    condition: {punctures: {2: 1.3}, contact: true}
    chambers: [2, 3]
    repetitions: {2: 2, 3: 1}
    order: shuffled
"""


def write_plan(tmp_path: Path, text: str = SMALL_PLAN, name: str = "plan.yaml") -> Path:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


def run_cli(args: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    """Run `punctures ARGS` in this process; (exit code, stdout, stderr)."""
    try:
        main(args)
        code = 0
    except SystemExit as err:
        code = err.code if isinstance(err.code, int) else (0 if err.code is None else 1)
    out, errtext = capsys.readouterr()
    return code, out, errtext


def cli_output(args: list[str]) -> tuple[int, str, str]:
    """Run `punctures ARGS` in this process without capsys (fixtures of any scope can
    use it); (exit code, stdout, stderr)."""
    out, err = io.StringIO(), io.StringIO()
    code = 0
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            main(args)
        except SystemExit as e:
            code = e.code if isinstance(e.code, int) else (0 if e.code is None else 1)
    return code, out.getvalue(), err.getvalue()


def rerun_binary() -> str:
    exe = Path(sys.executable).parent / "rerun"
    return str(exe) if exe.exists() else (shutil.which("rerun") or "rerun")


def rerun_check(path: Path, *extra: str) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "RERUN_ANALYTICS": "off"}
    return subprocess.run(
        [rerun_binary(), "mcap", "check", *extra, str(path)],
        capture_output=True,
        text=True,
        env=env,
        timeout=120,
        check=False,
    )
