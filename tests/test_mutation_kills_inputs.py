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

from punctures.errors import InvalidInput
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
        with (
            pytest.raises(Locked, match="in use by another process") as e2,
            exclusive(lock, wait=False),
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


# -- the bounded YAML loader --------------------------------------------------------------


def _refusal(text: str | bytes, *, aliases: bool = True) -> str:
    from punctures.yamlio import _parse, parse_yaml

    with pytest.raises(InvalidInput) as e:
        if aliases:
            _parse(text, "f.yaml", aliases=True)  # type: ignore[arg-type]
        else:
            parse_yaml(text, "f.yaml")
    assert e.value.field == "f.yaml"
    return e.value.message


def test_depth_counts_every_node_on_the_path_up_to_64() -> None:
    from punctures.yamlio import MAX_DEPTH, parse_yaml

    assert MAX_DEPTH == 64
    for depth, text in [
        (64, "[" * 64 + "]" * 64),  # 64 lists
        (64, "[" * 63 + "1" + "]" * 63),  # 63 lists and a scalar
        (64, "- " * 63 + "x\n"),
        (33, "{a: " * 32 + "1" + "}" * 32),
    ]:
        assert parse_yaml(text, "f.yaml") is not None, depth
    for text in ["[" * 65 + "]" * 65, "[" * 64 + "1" + "]" * 64, "- " * 64 + "x\n"]:
        assert _refusal(text) == "nested more than 64 levels deep, at line 1"
    deep = "a:\n" + "".join("  " * i + "- \n" for i in range(1, 70))
    assert _refusal(deep).startswith("nested more than 64 levels deep, at line ")
    assert _refusal("x: 1\n" + "[" * 80 + "]" * 80) == "nested more than 64 levels deep, at line 2"


def test_siblings_do_not_add_to_the_depth() -> None:
    from punctures.yamlio import parse_yaml

    deep = "[" * 60 + "]" * 60
    text = "[" + ", ".join([deep] * 20) + "]"
    assert len(parse_yaml(text, "f.yaml")) == 20
    block = "".join(f"k{i}: {deep}\n" for i in range(10))
    assert len(parse_yaml(block, "f.yaml")) == 10


def _expanding(r: int) -> str:
    """A document of exactly 999,006 + r values once aliases are expanded: the root
    mapping and its three keys (4), list a (1 + 999 scalars), list b (1) of 998 aliases
    of a (1000 values each), list c (1) of r scalars."""
    a = "a: &a [" + ", ".join(["x"] * 999) + "]\n"
    b = "b: [" + ", ".join(["*a"] * 998) + "]\n"
    c = "c: [" + ", ".join(["y"] * r) + "]\n"
    return a + b + c


def test_the_expansion_bound_is_exactly_a_million_values() -> None:
    from punctures.yamlio import MAX_VALUES, _parse

    assert MAX_VALUES == 1_000_000
    data = _parse(_expanding(994), "f.yaml", aliases=True)  # 1,000,000 values: loads
    assert len(data["b"]) == 998 and len(data["c"]) == 994 and data["b"][0] == ["x"] * 999
    message = _refusal(_expanding(995))
    assert message == "expands to more than 1,000,000 values (YAML aliases), at line 3"


def test_an_alias_counts_the_values_under_its_anchor() -> None:
    # an alias of a mapping of 2 keys and 2 values counts 5, of a scalar 1
    from punctures.yamlio import _parse

    m = "m: &m {p: 1, q: 2}\n"
    s = "s: &s z\n"
    data = _parse(m + s + "l: [*m, *s, *m]\n", "f.yaml", aliases=True)
    assert data["l"] == [{"p": 1, "q": 2}, "z", {"p": 1, "q": 2}]


def test_a_self_naming_alias_and_aliases_where_refused() -> None:
    assert _refusal("a: &a [1, *a]\n") == "a YAML alias names the value that holds it, at line 1"
    assert _refusal("x: 1\na: &a {b: [*a]}\n").endswith("at line 2")
    assert _refusal("a: &x 1\nb: *x\n", aliases=False) == (
        "YAML aliases (*name) are not allowed, at line 2"
    )


def test_parse_yaml_reads_text_and_utf8_bytes_and_refuses_others() -> None:
    from punctures.yamlio import MAX_BYTES, parse_yaml

    assert parse_yaml("a: [1, 2]\n", "f.yaml") == {"a": [1, 2]}
    assert parse_yaml("é: ü\n".encode(), "f.yaml") == {"é": "ü"}
    assert parse_yaml("", "f.yaml") is None
    assert _refusal(b"a: \xff\n", aliases=False) == "not a UTF-8 text file; give a YAML file"
    assert MAX_BYTES == 8 * 2**20
    big = b"#" * (MAX_BYTES + 1)
    assert _refusal(big, aliases=False) == "8.0 MiB is larger than the 8 MiB a YAML file may be"
    assert _refusal("#" * (MAX_BYTES + 1)).startswith("8.0 MiB is larger than the 8 MiB")


def test_a_syntax_error_names_line_and_column() -> None:
    assert _refusal("a: b\n  c: d\n") == "mapping values are not allowed here at line 2, column 4"
    assert _refusal("a: [1, 2\n").startswith("expected ',' or ']'")
    assert _refusal("a: '\x07'\n").startswith("special characters are not allowed")


def test_load_yaml_names_the_file_for_every_failure(tmp_path: Path) -> None:
    from punctures.yamlio import MAX_BYTES, load_yaml

    f = tmp_path / "p.yaml"
    for setup, message in [
        (lambda: None, "file not found"),
        (lambda: f.write_bytes(b"\xff\xfe"), "not a UTF-8 text file; give a YAML file"),
        (lambda: f.write_text("a: *nothing\n"), "found undefined alias"),
    ]:
        f.unlink(missing_ok=True)
        setup()
        with pytest.raises(InvalidInput) as e:
            load_yaml(f)
        assert e.value.field == str(f) and e.value.message.startswith(message), e.value.message
    f.unlink()
    f.mkdir()
    with pytest.raises(InvalidInput, match="is a folder; give a YAML file"):
        load_yaml(f)
    f.rmdir()
    with f.open("wb") as fh:
        fh.truncate(MAX_BYTES + 2**19)
    with pytest.raises(InvalidInput) as e:
        load_yaml(f)
    assert e.value.message == "8.5 MiB is larger than the 8 MiB a YAML file may be"
    f.write_text("a: &x 1\nb: *x\n")
    assert load_yaml(str(f)) == {"a": 1, "b": 1}
    f.chmod(0)
    try:
        if os.geteuid() != 0:
            with pytest.raises(InvalidInput, match="cannot read: Permission denied"):
                load_yaml(f)
    finally:
        f.chmod(0o644)


def test_dump_yaml_keeps_the_key_order_and_unicode() -> None:
    from punctures.yamlio import dump_yaml

    assert dump_yaml({"z": 1, "a": "é"}) == "z: 1\na: é\n"


# -- validate -----------------------------------------------------------------------------


def test_path_inside_keeps_relative_paths_below_the_root(tmp_path: Path) -> None:
    from punctures.validate import path_inside

    assert path_inside(tmp_path, "a/b.txt", "w", "models folder", "fix") == tmp_path / "a" / "b.txt"
    assert path_inside(tmp_path, "./a", "w", "models folder", "fix") == tmp_path / "a"
    assert path_inside(tmp_path, "a..b", "w", "f", "x") == tmp_path / "a..b"
    assert path_inside(tmp_path, ".", "w", "f", "x") == tmp_path
    (tmp_path / "in").mkdir()
    (tmp_path / "link").symlink_to(tmp_path / "in")
    assert path_inside(tmp_path, "link/x", "w", "f", "x") == tmp_path / "link" / "x"


@pytest.mark.parametrize("rel", ["/etc/passwd", "../x", "a/../../x", "a/..", "a\\b", "", 7, None])
def test_path_inside_refuses_what_could_leave(tmp_path: Path, rel: object) -> None:
    from punctures.errors import DamagedData
    from punctures.validate import path_inside

    with pytest.raises(DamagedData) as e:
        path_inside(tmp_path, rel, "m.json: card", "models folder", "retrain the models")
    text = str(e.value)
    assert text.startswith(
        f"m.json: card: path {rel!r} points outside the models folder {tmp_path}"
    )
    assert text.endswith("it may only name files below its own folder (retrain the models)")


def test_path_inside_refuses_a_link_out(tmp_path: Path) -> None:
    from punctures.errors import DamagedData
    from punctures.validate import path_inside

    root = tmp_path / "root"
    root.mkdir()
    (tmp_path / "out").mkdir()
    (root / "l").symlink_to(tmp_path / "out")
    (root / "up").symlink_to(tmp_path)
    for rel in ["l", "l/x", "up"]:
        with pytest.raises(DamagedData) as e:
            path_inside(root, rel, "w", "catalog folder", "restore it")
        assert f"resolves to {(root / rel).resolve()}, outside the catalog folder {root}" in str(
            e.value
        )
        assert "(a symbolic link?)" in str(e.value) and str(e.value).endswith("(restore it)")
    sibling = tmp_path / "rootx"
    sibling.mkdir()
    (root / "s").symlink_to(sibling)  # a folder whose name starts like the root's
    with pytest.raises(DamagedData):
        path_inside(root, "s", "w", "f", "x")


def test_check_range_bounds_and_messages() -> None:
    from punctures.validate import check_range

    assert check_range("f", 0, 0, 1) == 0.0 and check_range("f", 1, 0, 1) == 1.0
    assert isinstance(check_range("f", 1, 0, 2), float)
    assert check_range("f", "0.5", 0, 1) == 0.5
    assert check_range("f", 0.1, 0, 1, low_inclusive=False) == 0.1
    with pytest.raises(InvalidInput, match=r"-0\.5 is outside the allowed range \(0, 1\]"):
        check_range("f", -0.5, 0, 1, low_inclusive=False)
    cases = [
        (
            dict(value=0, low=0, high=1, low_inclusive=False),
            "0 is outside the allowed range (0, 1]",
        ),
        (dict(value=-0.5, low=0, high=1), "-0.5 is outside the allowed range [0, 1]"),
        (dict(value=1.5, low=0, high=1, unit="ms"), "1.5 is outside the allowed range [0, 1] ms"),
        (dict(value=float("nan"), low=0, high=1), "nan is outside the allowed range [0, 1]"),
        (dict(value=float("inf"), low=0, high=float("inf")), "inf is outside the allowed range"),
        (dict(value=True, low=0, high=1), "expected a number, got True"),
        (dict(value="abc", low=0, high=1), "expected a number, got 'abc'"),
        (dict(value=None, low=0, high=1), "expected a number, got None"),
    ]
    for kw, message in cases:
        with pytest.raises(InvalidInput) as e:
            check_range("p.q", **kw)  # type: ignore[arg-type]
        assert e.value.field == "p.q" and e.value.message.startswith(message), e.value.message


def test_check_int_bounds_and_messages() -> None:
    from punctures.validate import check_int

    assert check_int("f", 3, 3, 5) == 3 and check_int("f", 5, 3, 5) == 5
    assert check_int("f", 4.0, 3, 5) == 4 and isinstance(check_int("f", 4.0, 3, 5), int)
    for value, message in [
        (2, "2 is outside the allowed range [3, 5]"),
        (6, "6 is outside the allowed range [3, 5]"),
        (4.5, "expected a whole number in [3, 5], got 4.5"),
        (-2.5, "expected a whole number in [3, 5], got -2.5"),
        (True, "expected a whole number in [3, 5], got True"),
        ("4", "expected a whole number in [3, 5], got '4'"),
    ]:
        with pytest.raises(InvalidInput) as e:
            check_int("n", value, 3, 5)
        assert e.value.field == "n" and e.value.message == message


def test_from_mapping_refuses_unknown_fields_and_prefixes_errors() -> None:
    import dataclasses

    from punctures.validate import check_int, from_mapping

    @dataclasses.dataclass
    class Inner:
        n: int = 1
        derived: int = dataclasses.field(init=False, default=0)

        def __post_init__(self) -> None:
            check_int("n", self.n, 0, 9)

    assert from_mapping(Inner, {"n": 4}, "proto") == Inner(4)
    assert from_mapping(Inner, {}, "proto") == Inner()
    with pytest.raises(InvalidInput) as e:
        from_mapping(Inner, {"n": 1, "nn": 2}, "proto")
    assert e.value.field == "proto.nn" and e.value.message == "unknown field; known fields: n"
    with pytest.raises(InvalidInput) as e:
        from_mapping(Inner, {"derived": 2}, "proto")
    assert e.value.field == "proto.derived"
    with pytest.raises(InvalidInput) as e:
        from_mapping(Inner, {"n": 10}, "proto")
    assert e.value.field == "proto.n" and "[0, 9]" in e.value.message
    with pytest.raises(InvalidInput) as e:
        from_mapping(Inner, [1], "proto")
    assert e.value.field == "proto" and e.value.message == "expected a mapping of fields, got list"

    @dataclasses.dataclass
    class Outer:
        inner: dict

        def __post_init__(self) -> None:
            from_mapping(Inner, self.inner, "outer.inner")

    with pytest.raises(InvalidInput) as e:
        from_mapping(Outer, {"inner": {"n": 11}}, "outer")
    assert e.value.field == "outer.inner.n"  # already prefixed: not prefixed twice


def test_check_output_dir_takes_new_or_empty_writable_folders(tmp_path: Path) -> None:
    from punctures.validate import check_output_dir

    assert check_output_dir("--out", tmp_path / "new" / "deeper") == tmp_path / "new" / "deeper"
    assert not (tmp_path / "new").exists()  # nothing created
    (tmp_path / "empty").mkdir()
    assert check_output_dir("--out", tmp_path / "empty") == tmp_path / "empty"
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "x").write_text("")
    (tmp_path / "file").write_text("")
    for path, message in [
        (tmp_path / "full", "is not empty; give a new or empty folder"),
        (tmp_path / "file", "is a file; give a new or empty folder"),
        (
            tmp_path / "file" / "sub",
            f"cannot create {tmp_path / 'file' / 'sub'}: {tmp_path / 'file'} is a file",
        ),
    ]:
        with pytest.raises(InvalidInput) as e:
            check_output_dir("--out", path)
        assert e.value.field == "--out" and message in e.value.message, e.value.message
    if os.geteuid() != 0:
        ro = tmp_path / "ro"
        ro.mkdir()
        ro.chmod(0o500)
        try:
            with pytest.raises(InvalidInput, match="is not writable"):
                check_output_dir("--out", ro / "x")
        finally:
            ro.chmod(0o700)


def test_folder_in_place_lands_whole_or_not_at_all(tmp_path: Path) -> None:
    from punctures.validate import folder_in_place

    out = tmp_path / "a" / "report"
    with folder_in_place(out, "report") as tmp:
        assert tmp.parent == out.parent and tmp.name == f".report.report-{os.getpid()}"
        assert tmp.is_dir() and not any(tmp.iterdir()) and not out.exists()
        (tmp / "x").write_text("1")
    assert (out / "x").read_text() == "1"
    assert sorted(p.name for p in out.parent.iterdir()) == ["report"]
    out2 = tmp_path / "b"
    out2.mkdir()  # empty: replaced
    stale = tmp_path / f".b.t-{os.getpid()}"
    stale.mkdir()
    (stale / "old").write_text("")  # a leftover of a killed run: cleared first
    with folder_in_place(out2, "t") as tmp:
        assert not any(tmp.iterdir())
        (tmp / "y").write_text("2")
    assert [p.name for p in out2.iterdir()] == ["y"]
    with pytest.raises(RuntimeError), folder_in_place(tmp_path / "c", "t") as tmp:
        (tmp / "z").write_text("")
        raise RuntimeError("midway")
    assert not (tmp_path / "c").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a", "b"]


def test_task_folder_lands_once_and_drops_later_copies(tmp_path: Path) -> None:
    from punctures.validate import PARTIAL, task_folder

    assert PARTIAL == ".partial"
    with task_folder(tmp_path, "t1", "done.json") as part:
        assert part.parent == tmp_path / ".partial" and part.name.startswith("t1.")
        part.mkdir()
        (part / "done.json").write_text("{}")
        (part / "first").write_text("")
    assert (tmp_path / "t1" / "first").exists()
    with task_folder(tmp_path, "t1", "done.json") as part:
        part.mkdir()
        (part / "done.json").write_text("{}")
        (part / "second").write_text("")
    assert sorted(p.name for p in (tmp_path / "t1").iterdir()) == ["done.json", "first"]
    assert not any((tmp_path / ".partial").iterdir())
    (tmp_path / "t2").mkdir()
    (tmp_path / "t2" / "junk").write_text("")  # a folder without the marker: an error
    with pytest.raises(OSError), task_folder(tmp_path, "t2", "done.json") as part:
        part.mkdir()
        (part / "done.json").write_text("{}")
    assert not any((tmp_path / ".partial").iterdir())
    with pytest.raises(KeyError), task_folder(tmp_path, "t3", "done.json") as part:
        part.mkdir()
        (part / "x").write_text("")
        raise KeyError("midway")
    assert not (tmp_path / "t3").exists() and not any((tmp_path / ".partial").iterdir())
    # a task that fails before it made its folder: its own error, not the cleanup's
    with pytest.raises(KeyError, match="before"), task_folder(tmp_path, "t4", "done.json"):
        raise KeyError("before")


def test_a_process_of_another_user_counts_as_alive(monkeypatch: pytest.MonkeyPatch) -> None:
    # as root every process can be signalled; another user's answers EPERM
    def kill(pid: int, sig: int) -> None:
        assert sig == 0
        raise PermissionError(1, "Operation not permitted")

    monkeypatch.setattr(os, "kill", kill)
    assert pid_alive(1) is True
