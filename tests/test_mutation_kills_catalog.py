"""Fast unit tests of `punctures.datasets.catalog` for `make mutation`: the catalog is
written and read here through its public functions with hand-made entries and split files,
so a mutant costs an interpreter start, not a recorded campaign and a build (the slow
end-to-end tests in test_datasets.py and test_sentinels.py cover the same code through
the CLI). References are independent: hashlib on the file's bytes, the YAML text itself.
"""

from __future__ import annotations

import dataclasses
import hashlib
import os
import threading
from pathlib import Path

import pytest
import yaml

from punctures import __version__
from punctures.datasets import catalog as cat
from punctures.errors import DamagedData, InvalidInput
from punctures.locks import holder


def _split(root: Path, name: str, data: bytes) -> cat.SplitEntry:
    (root / "data").mkdir(exist_ok=True)
    path = root / "data" / f"{name}.parquet"
    path.write_bytes(data)
    return cat.SplitEntry(
        name=name,
        path=f"data/{name}.parquet",
        rows=len(data),
        bytes=len(data),
        sha256=hashlib.sha256(data).hexdigest(),
        classes={"working": len(data) - 1, "punctured": 1},
    )


def _entry(root: Path, version: str = "1.0.0", name: str = "dataset1") -> cat.DatasetEntry:
    source = cat.SourceFile(
        file="camp/session-0001.mcap",
        sha256=hashlib.sha256(b"recording").hexdigest(),
        bytes=9,
        campaign="camp",
        campaign_id="c-1",
        episodes=3,
        rig_profile="paper",
        rig_profile_sha256="ab" * 32,
    )
    return cat.DatasetEntry(
        name=name,
        version=version,
        created_utc="2026-01-01T12:00:00Z",
        code_version="softbot-punctures 0.1.0",
        recipe_sha256="cd" * 32,
        recipe={"name": name, "seed": 0},
        sources=(source,),
        splits=(_split(root, "train", b"0123456789"), _split(root, "test", b"abcde")),
        left_out={"count": 1, "episodes": [{"episode_id": 7, "source": "x", "reason": "cut"}]},
    )


def _saved(tmp_path: Path, *entries: cat.DatasetEntry) -> Path:
    path = tmp_path / "catalog.yaml"
    cat.save_catalog(cat.Catalog(path, list(entries)))
    return path


def _yaml(path: Path) -> dict:
    return yaml.safe_load(path.read_text())


def _rewrite(path: Path, data: dict) -> None:
    path.write_text(yaml.safe_dump(data, sort_keys=False))


# -- versions and references --------------------------------------------------------------


@pytest.mark.parametrize("name", ["dataset1\n", "Dataset1", "-x"])
def test_a_dataset_name_with_a_trailing_newline_or_capitals_is_refused(name: str) -> None:
    from punctures.datasets.recipes import check_name

    with pytest.raises(InvalidInput):
        check_name("name", name)


@pytest.mark.parametrize("good", ["0.0.0", "1.0.0", "10.20.30"])
def test_semantic_versions_are_accepted(good: str) -> None:
    assert cat.check_version(good) == good
    assert cat.parse_ref(f"dataset1@{good}") == ("dataset1", good)


@pytest.mark.parametrize("bad", ["1.0", "01.0.0", "1.0.0-rc1", "v1.0.0", "", "1.0.0\n", 1])
def test_other_versions_are_refused(bad: object) -> None:
    with pytest.raises(InvalidInput, match="semantic version") as e:
        cat.check_version(bad)  # type: ignore[arg-type]
    assert e.value.field == "--version"
    if isinstance(bad, str):
        with pytest.raises(InvalidInput, match=r"is not a version X\.Y\.Z") as e:
            cat.parse_ref(f"dataset1@{bad}")
        assert e.value.field == "NAME@VERSION"


def test_a_reference_needs_a_version_and_a_valid_name() -> None:
    with pytest.raises(InvalidInput, match="has no @VERSION") as e:
        cat.parse_ref("dataset1")
    assert e.value.field == "NAME@VERSION"
    with pytest.raises(InvalidInput, match="not a dataset name"):
        cat.parse_ref("Bad Name@1.0.0")
    assert cat.parse_split_ref("dataset1@1.0.0:train") == ("dataset1@1.0.0", "train")
    assert cat.parse_split_ref("dataset1@1.0.0") == ("dataset1@1.0.0", "test")
    assert cat.parse_split_ref("dataset1@1.0.0", "val") == ("dataset1@1.0.0", "val")
    assert cat.parse_split_ref("dataset1@1.0.0:") == ("dataset1@1.0.0", "")


# -- the entry model ----------------------------------------------------------------------


def test_an_entry_names_itself_counts_its_rows_and_says_what_makes_it_the_same(
    tmp_path: Path,
) -> None:
    e = _entry(tmp_path)
    assert e.ref == "dataset1@1.0.0"
    assert e.rows == 15
    assert e.content() == {
        "recipe_sha256": "cd" * 32,
        "sources": [(hashlib.sha256(b"recording").hexdigest(), 3)],
        "splits": [
            ("train", 10, hashlib.sha256(b"0123456789").hexdigest()),
            ("test", 5, hashlib.sha256(b"abcde").hexdigest()),
        ],
    }
    d = e.to_dict()
    assert d["sources"][0]["campaign_id"] == "c-1" and d["sources"][0]["rig_profile"] == "paper"
    assert [s["name"] for s in d["splits"]] == ["train", "test"]
    assert d["left_out"]["count"] == 1
    fresh = cat.DatasetEntry(**{**e.__dict__, "left_out": cat.DatasetEntry.__dataclass_fields__["left_out"].default_factory()})  # type: ignore[misc]  # fmt: skip
    assert fresh.left_out == {"count": 0, "episodes": []}


def test_content_sorts_sources_but_keeps_the_split_order(tmp_path: Path) -> None:
    e = _entry(tmp_path)
    other = cat.SourceFile("camp/session-0002.mcap", "00" * 32, 1, "camp", "c-1", 2)
    two = cat.DatasetEntry(**{**e.__dict__, "sources": (e.sources[0], other)})
    swapped = cat.DatasetEntry(**{**e.__dict__, "sources": (other, e.sources[0])})
    assert two.content() == swapped.content()
    reordered = cat.DatasetEntry(**{**e.__dict__, "splits": e.splits[::-1]})
    assert reordered.content() != e.content()


# -- writing and reading ------------------------------------------------------------------


def test_a_saved_catalog_reads_back_equal(tmp_path: Path) -> None:
    a, b = _entry(tmp_path), _entry(tmp_path, "1.1.0")
    path = _saved(tmp_path, a, b)
    text = path.read_text()
    assert text.startswith(cat.HEADER)
    assert _yaml(path)["format"] == cat.FORMAT == "punctures-catalog/1"
    back = cat.load_catalog(path)
    assert back.path == path and back.root == tmp_path
    assert back.entries == [a, b]
    assert not [p for p in tmp_path.iterdir() if p.name.endswith(".tmp")]


def test_a_missing_catalog_is_refused_or_empty(tmp_path: Path) -> None:
    path = tmp_path / "catalog.yaml"
    with pytest.raises(InvalidInput, match="no catalog here") as e:
        cat.load_catalog(path)
    assert e.value.field == str(path)
    empty = cat.load_catalog(path, must_exist=False)
    assert empty.entries == [] and empty.path == path
    path.write_text("")
    assert cat.load_catalog(path).entries == []
    path.write_text("format: punctures-catalog/1\ndatasets: []\n")
    assert cat.load_catalog(path).entries == []
    path.write_text("datasets: []\n")  # the format line may be missing: the current one
    assert cat.load_catalog(path).entries == []


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("- a\n- b\n", "not a dataset catalog"),
        ("datasets: {a: 1}\n", "not a dataset catalog"),
        ("format: punctures-catalog/2\ndatasets: []\n", "catalog format 'punctures-catalog/2'"),
    ],
)
def test_what_is_not_a_catalog_is_damaged(tmp_path: Path, text: str, match: str) -> None:
    path = tmp_path / "catalog.yaml"
    path.write_text(text)
    with pytest.raises(DamagedData, match=match):
        cat.load_catalog(path)


def test_a_version_listed_twice_is_damage(tmp_path: Path) -> None:
    path = _saved(tmp_path, _entry(tmp_path), _entry(tmp_path))
    with pytest.raises(DamagedData, match=r"dataset1@1\.0\.0 is listed twice"):
        cat.load_catalog(path)
    # the same version of another name is another dataset
    path = _saved(tmp_path, _entry(tmp_path), _entry(tmp_path, name="dataset2"))
    assert len(cat.load_catalog(path).entries) == 2


@pytest.mark.parametrize(
    ("part", "key", "value"),
    [
        (None, "name", 3),
        (None, "version", 100),
        (None, "created_utc", None),
        (None, "code_version", 1),
        (None, "recipe_sha256", []),
        (None, "recipe", "seed: 0"),
        (None, "sources", {}),
        (None, "splits", "data/train.parquet"),
        ("sources", "file", 1),
        ("sources", "sha256", 1),
        ("sources", "bytes", "9"),
        ("sources", "campaign", 1),
        ("sources", "campaign_id", 1),
        ("sources", "episodes", "3"),
        ("sources", "rig_profile", 1),
        ("sources", "rig_profile_sha256", 1),
        ("splits", "name", 1),
        ("splits", "path", 1),
        ("splits", "rows", "10"),
        ("splits", "bytes", 1.5),
        ("splits", "sha256", 1),
        ("splits", "classes", [1]),
    ],
)
def test_each_field_of_the_wrong_type_is_named(
    tmp_path: Path, part: str | None, key: str, value: object
) -> None:
    path = _saved(tmp_path, _entry(tmp_path))
    for drop in (False, True):
        data = _yaml(path)
        d = data["datasets"][0] if part is None else data["datasets"][0][part][0]
        if drop:
            del d[key]
        else:
            d[key] = value
        broken = tmp_path / "broken.yaml"
        _rewrite(broken, data)
        if drop and key.startswith("rig_profile"):  # optional: older catalogs lack them
            assert getattr(cat.load_catalog(broken).entries[0].sources[0], key) == ""
            continue
        at = "" if part is None else rf"\.{part}\[0\]"
        with pytest.raises(DamagedData, match=rf"broken\.yaml: datasets\[0\]{at}\.{key}: missing"):
            cat.load_catalog(broken)


def test_a_second_entry_is_named_by_its_index(tmp_path: Path) -> None:
    path = _saved(tmp_path, _entry(tmp_path), _entry(tmp_path, "2.0.0"))
    data = _yaml(path)
    data["datasets"][1]["splits"][1]["rows"] = "many"
    _rewrite(path, data)
    with pytest.raises(DamagedData, match=r"datasets\[1\]\.splits\[1\]\.rows: missing"):
        cat.load_catalog(path)


def test_an_entry_not_a_mapping_and_unknown_fields_are_damage(tmp_path: Path) -> None:
    path = _saved(tmp_path, _entry(tmp_path))
    data = _yaml(path)
    data["datasets"][0]["splits"][0]["extra"] = 1
    _rewrite(path, data)
    cat.load_catalog(path)  # fields the model does not know are not read
    data["datasets"][0]["sources"][0] = "camp/session-0001.mcap"
    _rewrite(path, data)
    with pytest.raises(DamagedData, match=r"sources\[0\]\.file: missing"):
        cat.load_catalog(path)
    data = _yaml(_saved(tmp_path, _entry(tmp_path)))
    data["datasets"][0] = ["not", "a", "mapping"]
    _rewrite(path, data)
    with pytest.raises(DamagedData, match=r"datasets\[0\]\.sources: missing"):
        cat.load_catalog(path)


def test_a_version_edited_to_something_else_is_damage(tmp_path: Path) -> None:
    path = _saved(tmp_path, _entry(tmp_path))
    data = _yaml(path)
    data["datasets"][0]["version"] = "1.0"
    _rewrite(path, data)
    with pytest.raises(DamagedData, match=r"datasets\[0\]\.version: '1.0' is not X.Y.Z"):
        cat.load_catalog(path)


def test_a_missing_left_out_is_none_left_out(tmp_path: Path) -> None:
    path = _saved(tmp_path, _entry(tmp_path))
    data = _yaml(path)
    del data["datasets"][0]["left_out"]
    _rewrite(path, data)
    assert cat.load_catalog(path).entries[0].left_out == {"count": 0, "episodes": []}
    data["datasets"][0]["left_out"] = None
    _rewrite(path, data)
    assert cat.load_catalog(path).entries[0].left_out == {"count": 0, "episodes": []}


@pytest.mark.parametrize("bad", ["/etc/passwd", "../outside.parquet", "data/../../x", "a\\b", ""])
def test_a_split_path_that_leaves_the_folder_is_damage(tmp_path: Path, bad: str) -> None:
    path = _saved(tmp_path, _entry(tmp_path))
    data = _yaml(path)
    data["datasets"][0]["splits"][1]["path"] = bad
    _rewrite(path, data)
    with pytest.raises(DamagedData, match=r"datasets\[0\]\.splits\[1\]\.path: path .* outside"):
        cat.load_catalog(path)


def test_a_split_through_a_symlink_out_is_damage(tmp_path: Path) -> None:
    inside = tmp_path / "cat"
    inside.mkdir()
    (tmp_path / "elsewhere").mkdir()
    (inside / "data").symlink_to(tmp_path / "elsewhere")
    path = inside / "catalog.yaml"
    path.write_text(yaml.safe_dump({"datasets": [_entry(tmp_path).to_dict()]}, sort_keys=False))
    with pytest.raises(DamagedData, match="a symbolic link"):
        cat.load_catalog(path)


# -- finding versions ---------------------------------------------------------------------


def test_get_finds_a_version_or_names_the_ones_there_are(tmp_path: Path) -> None:
    c = cat.load_catalog(_saved(tmp_path, _entry(tmp_path), _entry(tmp_path, "1.2.0")))
    assert c.get("dataset1@1.2.0").version == "1.2.0"
    assert c.find("dataset1", "1.0.0") is c.entries[0]
    assert c.find("dataset1", "9.9.9") is None and c.find("dataset2", "1.0.0") is None
    with pytest.raises(InvalidInput, match=r"versions of dataset1: 1\.0\.0, 1\.2\.0") as e:
        c.get("dataset1@3.0.0")
    assert e.value.field == "dataset1@3.0.0" and "no such dataset version in" in e.value.message
    with pytest.raises(InvalidInput, match="see `punctures datasets list`"):
        c.get("other@1.0.0")


# -- verifying ----------------------------------------------------------------------------


def test_verify_names_each_changed_or_missing_split(tmp_path: Path) -> None:
    c = cat.load_catalog(_saved(tmp_path, _entry(tmp_path)))
    entry = c.entries[0]
    ok = cat.verify_entry(c, entry)
    assert ok.ok and ok.problems == [] and ok.ref == "dataset1@1.0.0"
    assert ok.to_dict() == {"dataset": "dataset1@1.0.0", "ok": True, "problems": []}
    (tmp_path / "data" / "train.parquet").write_bytes(b"0123456788")
    (tmp_path / "data" / "test.parquet").unlink()
    bad = cat.verify_entry(c, entry)
    assert not bad.ok
    assert bad.problems[0].startswith("data/train.parquet changed: sha256 ")
    digest = hashlib.sha256(b"0123456788").hexdigest()
    assert (
        f"sha256 {digest[:16]}..., catalog says {entry.splits[0].sha256[:16]}..." in bad.problems[0]
    )
    assert "(10 bytes, catalog says 10)" in bad.problems[0]
    assert bad.problems[1] == "data/test.parquet is missing (split test)"
    assert len(bad.problems) == 2


def test_verify_with_sources_hashes_the_recordings(tmp_path: Path) -> None:
    c = cat.load_catalog(_saved(tmp_path, _entry(tmp_path)))
    entry = c.entries[0]
    sources = tmp_path / "recordings"
    with_folder = cat.verify_entry(c, entry, sources)
    assert with_folder.problems == [f"source camp/session-0001.mcap is missing under {sources}"]
    (sources / "camp").mkdir(parents=True)
    (sources / "camp" / "session-0001.mcap").write_bytes(b"recording")
    assert cat.verify_entry(c, entry, sources).ok
    # given the campaign folder itself
    assert cat.verify_entry(c, entry, sources / "camp").ok
    (sources / "camp" / "session-0001.mcap").write_bytes(b"recordinG")
    problems = cat.verify_entry(c, entry, sources / "camp").problems
    assert problems == [
        f"source {sources / 'camp' / 'session-0001.mcap'} changed since the build (sha256 differs)"
    ]
    # a folder of another name is not the campaign folder
    other = tmp_path / "other"
    other.mkdir()
    (other / "session-0001.mcap").write_bytes(b"recording")
    assert "is missing under" in cat.verify_entry(c, entry, other).problems[0]


def test_a_verified_split_is_found_and_a_changed_one_refused(tmp_path: Path) -> None:
    path = _saved(tmp_path, _entry(tmp_path))
    got, entry, split = cat.verified_split_path("dataset1@1.0.0:train", path)
    assert got == tmp_path / "data" / "train.parquet" and split == "train"
    assert entry.ref == "dataset1@1.0.0"
    got, _, split = cat.verified_split_path("dataset1@1.0.0", path)
    assert split == "test" and got.name == "test.parquet"
    got, _, split = cat.verified_split_path("dataset1@1.0.0", path, default_split="train")
    assert split == "train"
    with pytest.raises(
        InvalidInput, match=r"dataset1@1\.0\.0 has no split 'val'; it has train, test"
    ):
        cat.verified_split_path("dataset1@1.0.0:val", path)
    (tmp_path / "data" / "test.parquet").write_bytes(b"abcdf")
    with pytest.raises(DamagedData, match="changed since it was built"):
        cat.verified_split_path("dataset1@1.0.0:test", path)
    (tmp_path / "data" / "test.parquet").unlink()
    with pytest.raises(DamagedData, match="split file missing"):
        cat.verified_split_path("dataset1@1.0.0:test", path)


def test_the_default_catalog_is_the_one_in_the_current_folder(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)
    (tmp_path / "catalog.yaml").write_text("datasets: []\n")
    assert cat.default_catalog_path() == tmp_path / "catalog.yaml"
    (tmp_path / "catalog.yaml").unlink()
    assert cat.default_catalog_path().name == "catalog.yaml"
    _saved(tmp_path, _entry(tmp_path))
    got, _, _ = cat.verified_split_path("dataset1@1.0.0:train")  # found by default
    assert got == tmp_path / "data" / "train.parquet"


# -- files --------------------------------------------------------------------------------


def test_sha256_of_a_file_of_several_blocks(tmp_path: Path) -> None:
    data = os.urandom(3 * (1 << 20) + 12345)
    (tmp_path / "f").write_bytes(data)
    assert cat.sha256_file(tmp_path / "f") == hashlib.sha256(data).hexdigest()
    (tmp_path / "e").write_bytes(b"")
    assert cat.sha256_file(tmp_path / "e") == hashlib.sha256(b"").hexdigest()


def test_an_atomic_write_replaces_whole_and_leaves_no_temporary(tmp_path: Path) -> None:
    target = tmp_path / "catalog.yaml"
    target.write_bytes(b"old")
    cat.write_atomic(target, b"new content")
    assert target.read_bytes() == b"new content"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["catalog.yaml"]
    with pytest.raises(OSError):
        cat.write_atomic(tmp_path / "missing-folder" / "x", b"data")
    assert target.read_bytes() == b"new content"


def test_the_lock_sits_beside_the_catalog_while_held(tmp_path: Path) -> None:
    path = tmp_path / "catalog.yaml"
    lock = tmp_path / "catalog.yaml.lock"
    with cat.locked(path):
        assert holder(lock) == os.getpid()
    assert not lock.exists()


def test_the_code_version_names_the_package() -> None:
    text = cat.code_version()
    assert text.startswith(f"softbot-punctures {__version__}")
    rest = text.removeprefix(f"softbot-punctures {__version__}")
    assert rest == "" or (rest.startswith(" (git ") and rest.endswith(")") and len(rest) > 8)


def test_find_matches_name_and_version_exactly(tmp_path: Path) -> None:
    entries = [_entry(tmp_path, "1.2.0", "dataset2"), _entry(tmp_path, "1.2.0"), _entry(tmp_path)]
    c = cat.Catalog(tmp_path / "catalog.yaml", entries)
    assert c.find("dataset1", "1.0.0") is entries[2]
    assert c.find("dataset1", "1.2.0") is entries[1]
    assert c.find("dataset2", "1.0.0") is None and c.find("dataset1", "1.1.0") is None


def test_a_folder_named_otherwise_is_not_the_campaign_folder(tmp_path: Path) -> None:
    c = cat.load_catalog(_saved(tmp_path, _entry(tmp_path)))
    for name in ("aaa", "camp0", "zzz"):  # before, after and beside "camp"
        other = tmp_path / name
        other.mkdir()
        (other / "session-0001.mcap").write_bytes(b"recording")
        assert cat.verify_entry(c, c.entries[0], other).problems == [
            f"source camp/session-0001.mcap is missing under {other}"
        ]


def test_the_code_version_adds_the_commit_of_a_checkout(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import subprocess

    repo = tmp_path / "checkout"
    repo.mkdir()
    monkeypatch.setattr(cat, "_checkout_root", lambda: repo)
    assert cat.code_version() == f"softbot-punctures {__version__}"  # not a checkout
    env = {**os.environ, "GIT_AUTHOR_NAME": "t", "GIT_AUTHOR_EMAIL": "t@t", "GIT_COMMITTER_NAME": "t", "GIT_COMMITTER_EMAIL": "t@t"}  # fmt: skip
    for args in (["init", "-q"], ["commit", "-q", "--allow-empty", "-m", "x"]):
        subprocess.run(["git", "-C", str(repo), *args], check=True, env=env)
    head = subprocess.run(
        ["git", "-C", str(repo), "rev-parse", "--short=12", "HEAD"],
        capture_output=True, text=True, check=True,
    ).stdout.strip()  # fmt: skip
    assert cat.code_version() == f"softbot-punctures {__version__} (git {head})"


# -- the survivors of the whole-module run ------------------------------------------------


def test_entries_are_frozen(tmp_path: Path) -> None:
    """A catalog entry read once is the entry: nothing that holds it can change it."""
    entry = _entry(tmp_path)
    for value, name in (
        (entry, "version"),
        (entry.splits[0], "sha256"),
        (entry.sources[0], "file"),
    ):
        with pytest.raises(dataclasses.FrozenInstanceError):
            setattr(value, name, "changed")


def test_a_second_catalog_writer_waits_for_the_first(tmp_path: Path) -> None:
    """The catalog's lock waits (a build takes a moment), it does not refuse."""
    path = tmp_path / "catalog.yaml"
    held, release = threading.Event(), threading.Event()

    def first() -> None:
        with cat.locked(path):
            held.set()
            release.wait(10)

    thread = threading.Thread(target=first)
    thread.start()
    assert held.wait(10)
    threading.Timer(0.2, release.set).start()
    with cat.locked(path):  # blocks until the first lets go; raising would fail the test
        assert release.is_set()
    thread.join(10)


def test_verify_goes_on_after_a_missing_split(tmp_path: Path) -> None:
    c = cat.load_catalog(_saved(tmp_path, _entry(tmp_path)))
    (tmp_path / "data" / "train.parquet").unlink()
    (tmp_path / "data" / "test.parquet").write_bytes(b"abcdf")
    problems = cat.verify_entry(c, c.entries[0]).problems
    assert problems[0] == "data/train.parquet is missing (split train)"
    assert problems[1].startswith("data/test.parquet changed: sha256 ")
    assert len(problems) == 2


@pytest.mark.parametrize("recorded", ["0" * 64, "f" * 64])
def test_a_split_is_changed_whichever_way_its_digest_sorts(tmp_path: Path, recorded: str) -> None:
    entry = _entry(tmp_path)
    train = dataclasses.replace(entry.splits[0], sha256=recorded)
    c = cat.load_catalog(
        _saved(tmp_path, dataclasses.replace(entry, splits=(train, entry.splits[1])))
    )
    problems = cat.verify_entry(c, c.entries[0]).problems
    assert len(problems) == 1 and problems[0].startswith("data/train.parquet changed: sha256 ")


def test_without_one_here_the_default_catalog_is_the_checkouts(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    here, repo = tmp_path / "here", tmp_path / "repo"
    here.mkdir()
    repo.mkdir()
    monkeypatch.chdir(here)
    monkeypatch.setattr(cat, "_checkout_root", lambda: repo)
    assert cat.default_catalog_path() == here / "catalog.yaml"  # neither has one
    (repo / "catalog.yaml").write_text("datasets: []\n")
    assert cat.default_catalog_path() == repo / "catalog.yaml"
    (here / "catalog.yaml").write_text("datasets: []\n")
    assert cat.default_catalog_path() == here / "catalog.yaml"


def test_a_missing_version_is_named_with_the_versions_of_that_name_only(tmp_path: Path) -> None:
    c = cat.load_catalog(
        _saved(tmp_path, _entry(tmp_path), _entry(tmp_path, version="2.0.0", name="dataset2"))
    )
    with pytest.raises(InvalidInput, match=r"versions of dataset1: 1\.0\.0$"):
        c.get("dataset1@9.9.9")


def test_a_catalog_of_an_earlier_format_is_damaged(tmp_path: Path) -> None:
    path = _saved(tmp_path, _entry(tmp_path))
    data = _yaml(path)
    for other in ("punctures-catalog/0", "punctures-catalog/2"):
        _rewrite(path, {**data, "format": other})
        with pytest.raises(DamagedData, match=f"catalog format '{other}'"):
            cat.load_catalog(path)


@pytest.mark.parametrize("recorded", ["0" * 64, "f" * 64])
def test_a_changed_source_or_split_is_found_whichever_way_its_digest_sorts(
    tmp_path: Path, recorded: str
) -> None:
    entry = _entry(tmp_path)
    source = dataclasses.replace(entry.sources[0], sha256=recorded)
    test = dataclasses.replace(entry.splits[1], sha256=recorded)
    changed = dataclasses.replace(entry, sources=(source,), splits=(entry.splits[0], test))
    path = _saved(tmp_path, changed)
    sources = tmp_path / "recordings"
    (sources / "camp").mkdir(parents=True)
    (sources / "camp" / "session-0001.mcap").write_bytes(b"recording")
    c = cat.load_catalog(path)
    problems = cat.verify_entry(c, c.entries[0], sources).problems
    assert [p.split(" ")[0] for p in problems] == ["source", "data/test.parquet"]
    with pytest.raises(DamagedData, match="changed since it was built"):
        cat.verified_split_path("dataset1@1.0.0:test", path)


def test_the_code_version_without_git_is_the_package_alone(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A checkout on a machine without git (or whose git hangs) still has a version."""
    import subprocess

    repo = tmp_path / "checkout"
    (repo / ".git").mkdir(parents=True)
    monkeypatch.setattr(cat, "_checkout_root", lambda: repo)
    for error in (FileNotFoundError("git"), subprocess.TimeoutExpired("git", 5)):

        def fail(*args: object, error: Exception = error, **kwargs: object) -> None:
            raise error

        monkeypatch.setattr(subprocess, "run", fail)
        assert cat.code_version() == f"softbot-punctures {__version__}"
