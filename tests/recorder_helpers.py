"""Shared helpers of the recorder tests: small plans and running the CLI in-process."""

from __future__ import annotations

import contextlib
import io
import os
import struct
import subprocess
from collections.abc import Callable
from pathlib import Path
from typing import Any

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


def build_args(
    recipe: str | Path,
    source: str | Path,
    catalog: str | Path,
    version: str = "1.0.0",
    *,
    name: str | None = None,
    as_json: bool = False,
) -> list[str]:
    """The arguments of `punctures datasets build RECIPE --from SOURCE --version VERSION
    --catalog CATALOG [--name NAME] [--json]`."""
    args = ["datasets", "build", str(recipe)]
    if name is not None:
        args += ["--name", name]
    args += ["--from", str(source), "--version", version, "--catalog", str(catalog)]
    return args + (["--json"] if as_json else [])


def rerun_binary() -> str:
    """The rerun binary the viewer starts (not the wheel's launcher script, whose child
    would outlive a kill)."""
    from punctures.viewer.view import rerun_executable

    return rerun_executable() or "rerun"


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


def chunk_spans(data: bytes) -> list[tuple[int, int]]:
    """(start, end) of every top-level Chunk record of an MCAP file."""
    out, pos = [], 8
    while pos + 9 <= len(data):
        op, ln = struct.unpack_from("<BQ", data, pos)
        if op == 0x06:
            out.append((pos, pos + 9 + ln))
        pos += 9 + ln
    return out


def inside_a_chunk(data: bytes, fraction: float) -> int:
    """The middle byte of the chunk nearest `fraction` of the way into the file: a byte
    to damage that surely lies in a chunk (Message Index records follow each chunk, so
    a fixed fraction of the file may fall among them)."""
    target = fraction * len(data)
    start, end = min(chunk_spans(data), key=lambda c: abs((c[0] + c[1]) / 2 - target))
    return (start + end) // 2


def crc_only_damage(data: bytes, fraction: float, patch: bytes) -> int:
    """Where in the chunk nearest `fraction` of the file writing `patch` keeps the
    compressed data decodable but changes it, so only the chunk's CRC notices."""
    import zstandard

    target = fraction * len(data)
    start, end = min(chunk_spans(data), key=lambda c: abs((c[0] + c[1]) / 2 - target))
    data_at = start + 9 + 28 + 4 + 4 + 8  # times, size, crc, "zstd", compressed size
    usize, _ = struct.unpack_from("<QI", data, start + 9 + 16)
    original = zstandard.ZstdDecompressor().decompress(data[data_at:end], max_output_size=usize)
    for at in range((start + end) // 2, end - len(patch)):
        chunk = data[data_at:at] + patch + data[at + len(patch) : end]
        try:
            out = zstandard.ZstdDecompressor().decompress(chunk, max_output_size=usize)
        except zstandard.ZstdError:
            continue
        if out != original:
            return at
    raise AssertionError("no decodable damage found in the chunk")


def write_two_episode_session(path: Path, tamper: Callable[[Any], Any] | None = None) -> None:
    """A two-episode session of this toolkit's writer on the simulated rig (seed 1):
    Schema and Channel records at the top level, chunks of Messages each followed by
    their Message Indexes. `tamper` changes the second episode's stream before writing."""
    from punctures.recorder.plans import parse_plan
    from punctures.recorder.rig import EpisodeRequest
    from punctures.recorder.session import SessionInfo, SessionWriter
    from punctures.recorder.sim import SimulatedRig

    plan = parse_plan({"name": "t", "blocks": [{"chambers": [1, 2], "repetitions": 1}]})
    rig = SimulatedRig(seed=1)
    eps = plan.episodes()
    info = SessionInfo("t", "id", plan.sha256(), plan.to_yaml(), 1, 0, 2, 1, "sim", False, "test")
    w = SessionWriter(path, info, rig.describe(), with_pressure=False, with_force=False)
    streams = rig.run_many([EpisodeRequest(e.protocol, e.chamber, e.condition) for e in eps])
    for ep, stream in zip(eps, streams, strict=True):
        w.write_episode(tamper(stream) if tamper and ep.episode_id == 1 else stream, ep)
    w.close()
