"""The execution layer (`punctures.cluster`) and `punctures sweep` in one process and on
local clusters: ordered results, resume, and the bad input that must stop a sweep before
anything is written (one error line, exit 2)."""

from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import textwrap

import pytest
from cluster_helpers import BIN, EPOCH, SWEEP_PLAN, poll, tree_bytes
from recorder_helpers import cli_output, write_plan

from punctures.cluster import ClusterSpec, Engine, code_identity, local_cores, open_engine
from punctures.errors import InvalidInput

SMALL = SWEEP_PLAN.replace("repetitions: 2", "repetitions: 1")


def _sweep(plan, out, *extra: str) -> tuple[int, str, str]:
    return cli_output(["sweep", str(plan), "--seeds", "0-2", "--out", str(out), *extra])


def _one_error_line(err: str, *words: str) -> None:
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), err
    for w in words:
        assert w in lines[0], (w, lines[0])


@pytest.fixture
def plan(tmp_path, monkeypatch):
    monkeypatch.setenv("SOURCE_DATE_EPOCH", EPOCH)
    return write_plan(tmp_path, SMALL)


def test_the_in_process_engine_maps_in_order():
    spec = ClusterSpec(workers=1)
    assert spec.in_process
    with open_engine(spec) as engine:
        assert type(engine) is Engine
        assert list(engine.map(abs, [-3, 1, -2])) == [3, 1, 2]


def test_cluster_spec_refuses_zero_workers_and_two_places():
    with pytest.raises(InvalidInput, match="--workers"):
        ClusterSpec(workers=0)
    with pytest.raises(InvalidInput, match="--cluster"):
        ClusterSpec(workers=2, address="tcp://127.0.0.1:8786")
    assert not ClusterSpec().in_process or local_cores() == 1


def test_sweep_on_one_and_two_workers_writes_the_same_bytes(tmp_path, plan):
    one, two = tmp_path / "one", tmp_path / "two"
    assert _sweep(plan, one, "--workers", "1")[0] == 0
    code, out, err = _sweep(plan, two, "--workers", "2", "--json")
    assert code == 0, err
    assert '"complete": 3' in out and '"workers": 2' in out  # stdout: the JSON alone
    assert "local Dask cluster: 2 workers on 127.0.0.1, dashboard http://127.0.0.1:" in err
    assert tree_bytes(one) == tree_bytes(two)
    assert not (one / ".partial").exists()


def test_a_stopped_sweep_resumes_to_the_same_bytes(tmp_path, plan):
    whole, stopped = tmp_path / "whole", tmp_path / "stopped"
    assert _sweep(plan, whole, "--workers", "1")[0] == 0
    assert _sweep(plan, stopped, "--workers", "1")[0] == 0
    # what a sweep stopped in its second campaign leaves: one campaign missing, a partial one
    shutil.rmtree(stopped / "sweepy-seed0001")
    (stopped / ".partial" / "sweepy-seed0001.host.1.abc").mkdir(parents=True)
    (stopped / ".partial" / "sweepy-seed0001.host.1.abc" / "session-0001.mcap").write_bytes(b"x")
    code, _, err = _sweep(plan, stopped, "--workers", "1")
    _one_error_line(err, "--resume")
    assert code == 2
    code, _out, err = _sweep(plan, stopped, "--workers", "1", "--resume")
    assert code == 0, err
    assert "2 of 3 campaigns already complete" in err
    assert tree_bytes(stopped) == tree_bytes(whole)


def test_resume_refuses_another_sweep(tmp_path, plan):
    out = tmp_path / "s"
    assert _sweep(plan, out, "--workers", "1")[0] == 0
    before = tree_bytes(out)
    code, _, err = cli_output(
        ["sweep", str(plan), "--seeds", "0-3", "--out", str(out), "--workers", "1", "--resume"]
    )
    assert code == 2
    _one_error_line(err, "another sweep", "seeds")
    assert tree_bytes(out) == before


@pytest.mark.parametrize(
    ("args", "words"),
    [
        (["--workers", "0"], ["--workers", "give 1 or more"]),
        (["--workers", "2", "--cluster", "tcp://127.0.0.1:1"], ["--cluster", "give one of"]),
        (["--scheduler-file", "no-such.json"], ["--scheduler-file", "does not exist"]),
        (["--seeds", "5-1"], ["--seeds"]),
        (["--seeds", "1,1"], ["--seeds", "twice"]),
        (["--seeds", "x"], ["--seeds", "not a seed"]),
        (["--rig", "nonsense"], ["--rig"]),
    ],
)
def test_bad_options_write_nothing(tmp_path, plan, args, words):
    out = tmp_path / "never"
    base = ["sweep", str(plan), "--out", str(out)]
    code, _, err = cli_output(base + (args if "--seeds" in args else ["--seeds", "0-1", *args]))
    assert code == 2
    _one_error_line(err, *words)
    assert not out.exists()


def test_an_unreachable_scheduler_is_one_line_and_writes_nothing(tmp_path, plan):
    with socket.socket() as s:  # a port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    out = tmp_path / "never"
    code, _, err = _sweep(plan, out, "--cluster", f"tcp://127.0.0.1:{port}")
    assert code == 2
    _one_error_line(err, "--cluster", "no Dask scheduler answers")
    assert not out.exists()


LACKING = "import sys\nsys.modules['punctures'] = None  # this worker cannot import punctures\n"
OTHER = "import punctures\npunctures.__version__ = '0.0.1'  # a worker running another release\n"


@pytest.mark.parametrize(
    ("preload", "words"),
    [(LACKING, ["cannot run punctures tasks", "install"]), (OTHER, ["another version", "0.0.1"])],
)
def test_workers_without_this_punctures_are_refused(tmp_path, plan, preload, words):
    from distributed import LocalCluster

    script = tmp_path / "worker_env.py"
    script.write_text(textwrap.dedent(preload), encoding="utf-8")
    out = tmp_path / "never"
    with LocalCluster(
        n_workers=1,
        threads_per_worker=1,
        host="127.0.0.1",
        dashboard_address=None,
        preload=[str(script)],
    ) as cluster:
        code, _, err = _sweep(plan, out, "--cluster", cluster.scheduler_address)
    assert code == 2
    _one_error_line(err, "--cluster", *words)
    assert not out.exists()


def test_code_identity_is_the_version_and_a_source_hash():
    from punctures import __version__

    version, digest = code_identity()
    assert version == __version__ and len(digest) == 64


def test_ctrl_c_leaves_whole_campaigns_only_and_resumes(tmp_path, plan):
    out = tmp_path / "stopped"
    env = os.environ | {"SOURCE_DATE_EPOCH": EPOCH}
    args = [str(BIN / "punctures"), "sweep", str(plan), "--seeds", "0-5", "--out", str(out)]
    proc = subprocess.Popen(
        [*args, "--workers", "1"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env
    )
    try:
        poll("the first campaign", lambda: next(out.glob("sweepy-seed*"), None), timeout_s=120)
        proc.send_signal(signal.SIGINT)
        stdout, stderr = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 130, stderr.decode()
    assert b"continue with --resume" in stdout
    assert not (out / ".partial").exists()
    landed = sorted(p.name for p in out.glob("sweepy-seed*"))
    assert 1 <= len(landed) < 6
    code, _, err = cli_output(
        ["sweep", str(plan), "--seeds", "0-5", "--out", str(out), "--workers", "1", "--resume"]
    )
    assert code == 0, err
    whole = tmp_path / "whole"
    assert (
        cli_output(["sweep", str(plan), "--seeds", "0-5", "--out", str(whole), "--workers", "1"])[0]
        == 0
    )
    assert tree_bytes(out) == tree_bytes(whole)


def test_local_workers_keep_the_adaptive_allocator_and_remote_ones_are_named(monkeypatch):
    """Dask's nanny sets MALLOC_TRIM_THRESHOLD_, which costs every large array a fresh mmap
    (punctures/cluster.py): the local cluster's workers run without it, like this process;
    a running cluster's workers that have it are named in one line."""
    from distributed import LocalCluster

    from punctures.cluster import _worker_malloc_trim

    monkeypatch.delenv("MALLOC_MMAP_THRESHOLD_", raising=False)
    monkeypatch.delenv("MALLOC_TRIM_THRESHOLD_", raising=False)  # a nanny sets it here too
    with open_engine(ClusterSpec(workers=2)) as engine:
        assert list(engine.client.run(_worker_malloc_trim).values()) == [None, None]
    said: list[str] = []
    with LocalCluster(
        n_workers=1, threads_per_worker=1, host="127.0.0.1", dashboard_address=None
    ) as cluster:
        open_engine(ClusterSpec(address=cluster.scheduler_address), said.append).close()
    assert len(said) == 2 and "MALLOC_TRIM_THRESHOLD_=65536" in said[1], said
    assert "pre-spawn-environ" in said[1]
