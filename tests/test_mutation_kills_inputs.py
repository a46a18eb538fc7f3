"""Fast unit tests of the input guards `make mutation` mutates (.ci/mutation/config.toml):
the locks, the bounded YAML loader, `validate.path_inside`. Each asserts behaviour
through the public functions against an independent reference (the kernel's view of a
process and a file, the text written), in well under a second, so a mutant costs an
interpreter start; the end-to-end refusals through the CLI are in test_campaign_lock.py
and test_input_bounds.py."""

from __future__ import annotations

import os
import stat
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from punctures.locks import Locked, exclusive, holder, pid_alive

# -- locks --------------------------------------------------------------------------------


def test_pid_alive_tells_a_live_process_from_a_dead_one_and_never_signals_it() -> None:
    child = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        assert pid_alive(child.pid)
        time.sleep(0.2)
        assert child.poll() is None  # asked, not signalled (SIGHUP would end it)
    finally:
        child.kill()
        child.wait()
    assert not pid_alive(child.pid)  # reaped: no such process
    assert pid_alive(os.getpid())


def test_holder_reads_a_pid_or_nothing(tmp_path: Path) -> None:
    lock = tmp_path / "x.lock"
    assert holder(lock) is None
    lock.write_text("")
    assert holder(lock) is None
    lock.write_text("12x\n")
    assert holder(lock) is None
    lock.write_text(" 4242\n")
    assert holder(lock) == 4242
    lock.write_bytes(b"\xff\xfe")
    assert holder(lock) is None


def test_the_lock_file_is_private_to_writers_and_holds_only_the_pid(tmp_path: Path) -> None:
    lock = tmp_path / "x.lock"
    lock.write_text("999999999 from a dead writer, longer than a pid\n")
    umask = os.umask(0)
    os.umask(umask)
    with exclusive(lock, wait=False):
        assert lock.read_text() == f"{os.getpid()}\n"
    fresh = tmp_path / "y.lock"
    with exclusive(fresh, wait=False):
        assert stat.S_IMODE(fresh.stat().st_mode) == 0o644 & ~umask
    assert not lock.exists() and not fresh.exists()


def test_a_waiting_writer_gets_the_lock_when_the_holder_lets_go(tmp_path: Path) -> None:
    lock = tmp_path / "x.lock"
    order: list[str] = []
    got = threading.Event()

    def second() -> None:
        with exclusive(lock, wait=True):
            order.append("second")
            got.set()

    with exclusive(lock, wait=True):
        t = threading.Thread(target=second)
        t.start()
        time.sleep(0.3)
        assert not got.is_set()  # it waits
        order.append("first done")
    t.join(10)
    assert order == ["first done", "second"]
    assert not lock.exists()


def test_a_busy_lock_is_refused_at_once_without_touching_it(tmp_path: Path) -> None:
    lock = tmp_path / "x.lock"
    with exclusive(lock, wait=False, what="campaign folder c", field="--out"):
        before = lock.stat().st_ino
        start = time.monotonic()
        with pytest.raises(Locked) as e, exclusive(lock, wait=False):
            pass
        assert time.monotonic() - start < 5
        assert e.value.pid == os.getpid() and e.value.field == str(lock)
        assert f"{lock} is in use by process {os.getpid()} (lock {lock})" in e.value.message
        assert e.value.message.endswith("then run the command again")
        assert lock.stat().st_ino == before and holder(lock) == os.getpid()
    # a holder whose file names nobody yet
    with exclusive(lock, wait=False):
        lock.write_text("")
        with pytest.raises(Locked, match="in use by another process") as e2, exclusive(
            lock, wait=False
        ):
            pass
        assert e2.value.pid is None


def test_a_lock_file_replaced_while_held_is_not_removed_by_the_old_holder(
    tmp_path: Path,
) -> None:
    lock = tmp_path / "x.lock"
    with exclusive(lock, wait=False):
        lock.unlink()
        lock.write_text("another writer's\n")  # a new file at the path, not ours
    assert lock.read_text() == "another writer's\n"


def test_a_lock_on_an_unwritable_place_is_an_os_error(tmp_path: Path) -> None:
    with pytest.raises(OSError), exclusive(tmp_path / "no-folder" / "x.lock", wait=False):
        pass
