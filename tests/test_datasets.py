"""Datasets from the built-in plans' recordings: the paper's counts, determinism,
verify and publish (bad input: test_datasets_bad_input.py).

The four built-in plans are recorded once per test session on the simulated rig
(`recordings`, tests/conftest.py); tests that damage files work on copies.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import duckdb
import pyarrow.parquet as pq
import pytest
from recorder_helpers import build_args, cli_output

from punctures.datasets.catalog import load_catalog


@pytest.fixture(autouse=True)
def _cwd(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)  # never the repository root


def _split(cat: Path, name: str, split: str) -> Path:
    return cat.parent / name / "1.0.0" / f"{split}.parquet"


def _q(sql: str) -> list[tuple]:
    return duckdb.sql(sql).fetchall()


def test_dataset1_has_the_papers_counts(built: Path) -> None:
    train, test = _split(built, "dataset1", "train"), _split(built, "dataset1", "test")
    rows = _q(
        f"SELECT label, count(*) FROM read_parquet(['{train}', '{test}']) GROUP BY label ORDER BY label"
    )
    assert rows == [("punctured", 706), ("working", 682)]
    per = _q(
        f"SELECT chamber, label, count(*) FROM read_parquet(['{train}', '{test}']) GROUP BY ALL"
    )
    assert len(per) == 14 and all(97 <= n <= 101 for _, _, n in per)
    # stratified 70/30 in every chamber and case
    for chamber, label, n in per:
        (k,) = _q(f"SELECT count(*) FROM '{train}' WHERE chamber={chamber} AND label='{label}'")[0]
        assert abs(k - round(0.7 * n)) <= 1
    assert _q(f"SELECT DISTINCT n_samples FROM '{train}'") == [(1000,)]
    assert _q(
        f"SELECT count(*) FROM '{train}' WHERE len(accel_x) != n_samples OR len(t_s) != n_samples"
    ) == [(0,)]
    assert _q(f"SELECT DISTINCT contact, len(failed_chambers) <= 1 FROM '{test}'") == [
        (False, True)
    ]


def test_datasets_2_3_and_severity_counts(built: Path) -> None:
    d2 = _split(built, "dataset2", "test")
    assert _q(f"SELECT label, count(*) FROM '{d2}' GROUP BY label ORDER BY label") == [
        ("punctured", 50),
        ("working", 49),
    ]
    assert _q(f"SELECT DISTINCT chamber FROM '{d2}'") == [(4,)]
    d3 = _split(built, "dataset3", "test")
    assert _q(f"SELECT label, count(*) FROM '{d3}' GROUP BY label ORDER BY label") == [
        ("punctured", 50),
        ("working", 53),
    ]
    assert _q(f"SELECT DISTINCT chamber, contact FROM '{d3}'") == [(3, True)]
    cat = load_catalog(built)
    assert [s.name for s in cat.get("dataset2@1.0.0").splits] == ["test"]
    assert [s.name for s in cat.get("dataset3@1.0.0").splits] == ["test"]
    sev = [_split(built, "severity", s) for s in ("train", "test")]
    files = ", ".join(f"'{p}'" for p in sev)
    rows = _q(
        f"SELECT round(diameter_mm::DOUBLE, 2), count(*) FROM read_parquet([{files}]) GROUP BY ALL ORDER BY 1"
    )
    assert rows == [(0.0, 50), (0.51, 50), (1.06, 50), (1.3, 50), (2.0, 50)]
    assert _q(f"SELECT count(*) FROM '{sev[0]}' WHERE pressure_kpa IS NULL") == [(0,)]
    assert _q(f"SELECT DISTINCT len(pressure_kpa[1]) FROM '{sev[0]}'") == [(7,)]
    meta = pq.read_schema(sev[0]).metadata
    assert json.loads(meta[b"punctures.units"])["accel_x"] == "m/s^2"
    assert meta[b"punctures.dataset"] == b"severity@1.0.0"


def test_rebuild_gives_identical_bytes_and_is_accepted(
    built: Path, recordings: Path, tmp_path: Path
) -> None:
    other = tmp_path / "other" / "catalog.yaml"
    code, _, err = cli_output(build_args("dataset2", str(recordings / "paper-dataset2"), other))
    assert code == 0, err
    assert (
        _split(other, "dataset2", "test").read_bytes()
        == _split(built, "dataset2", "test").read_bytes()
    )
    before = other.read_bytes()
    code, out, _ = cli_output(build_args("dataset2", str(recordings / "paper-dataset2"), other))
    assert code == 0 and "identical" in out
    assert other.read_bytes() == before
    # a seeded, stratified 70/30 split comes out the same: same rows in each split, same bytes
    code, _, err = cli_output(build_args("severity", str(recordings / "paper-severity"), other))
    assert code == 0, err
    for split in ("train", "test"):
        mine, theirs = _split(other, "severity", split), _split(built, "severity", split)
        assert mine.read_bytes() == theirs.read_bytes(), split


def test_verify_names_a_changed_or_missing_file(built: Path, tmp_path: Path) -> None:
    cat = tmp_path / "c" / "catalog.yaml"
    shutil.copytree(built.parent, cat.parent)
    code, out, _ = cli_output(["datasets", "verify", "--catalog", str(cat)])
    assert code == 0 and out.count("ok ") == 4
    victim = _split(cat, "dataset3", "test")
    data = bytearray(victim.read_bytes())
    data[len(data) // 2] ^= 0x01
    victim.write_bytes(bytes(data))
    code, out, err = cli_output(["datasets", "verify", "--catalog", str(cat), "--json"])
    assert code == 1
    report = json.loads(out)
    bad = [d for d in report["datasets"] if not d["ok"]]
    assert [d["dataset"] for d in bad] == ["dataset3@1.0.0"]
    assert "dataset3/1.0.0/test.parquet changed" in bad[0]["problems"][0]
    _split(cat, "dataset2", "test").unlink()
    code, _, err = cli_output(["datasets", "verify", "dataset2@1.0.0", "--catalog", str(cat)])
    assert code == 1 and "dataset2/1.0.0/test.parquet is missing" in err
    code, _, err = cli_output(
        [
            "datasets",
            "publish",
            "dataset3@1.0.0",
            "--out",
            str(tmp_path / "pub"),
            "--catalog",
            str(cat),
        ]
    )
    assert code == 1 and "test.parquet changed" in err and not (tmp_path / "pub").exists()


def test_verify_sources_rehashes_the_recordings(
    built: Path, recordings: Path, tmp_path: Path
) -> None:
    cat = str(built)
    code, out, err = cli_output(
        ["datasets", "verify", "dataset2@1.0.0", "--catalog", cat, "--sources", str(recordings)]
    )
    assert code == 0 and "ok dataset2@1.0.0" in out, err
    copy = tmp_path / "paper-dataset2"  # the campaign folder itself also works
    shutil.copytree(recordings / "paper-dataset2", copy)
    session = copy / "session-0001.mcap"
    data = bytearray(session.read_bytes())
    data[len(data) // 2] ^= 0x01
    session.write_bytes(bytes(data))
    code, _, err = cli_output(
        ["datasets", "verify", "dataset2@1.0.0", "--catalog", cat, "--sources", str(copy)]
    )
    assert code == 1 and "session-0001.mcap changed since the build" in err
    code, _, err = cli_output(
        ["datasets", "verify", "dataset2@1.0.0", "--catalog", cat, "--sources", str(tmp_path)]
    )
    assert code == 1 and "changed since the build" in err  # tmp_path/paper-dataset2/...
    session.unlink()
    code, _, err = cli_output(
        ["datasets", "verify", "dataset2@1.0.0", "--catalog", cat, "--sources", str(copy)]
    )
    assert code == 1 and "is missing under" in err


def test_published_folder_loads_with_hf_datasets_and_duckdb(
    built: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("HF_DATASETS_OFFLINE", "1")
    monkeypatch.setenv("HF_HUB_OFFLINE", "1")
    monkeypatch.setenv("HF_HOME", str(tmp_path / "hf"))
    out = tmp_path / "published"
    code, _, err = cli_output(
        ["datasets", "publish", "severity@1.0.0", "--out", str(out), "--catalog", str(built)]
    )
    assert code == 0, err
    card = (out / "README.md").read_text()
    assert (
        card.startswith("---\nlicense: cc-by-4.0")
        and "configs:" in card
        and "| train | 175 |" in card
    )
    import pandas as pd

    import datasets as hf

    frame = pd.read_parquet(out / "data" / "train.parquet")
    assert len(frame) == 175 and len(frame["accel_x"].iloc[0]) == frame["n_samples"].iloc[0]
    ds = hf.load_dataset(str(out), cache_dir=str(tmp_path / "hf-cache"))
    assert {k: len(v) for k, v in ds.items()} == {"train": 175, "test": 75}
    for split in ("train", "test"):
        rows = _q(f"SELECT episode_id, n_samples FROM '{out}/data/{split}.parquet'")
        assert [
            (r["episode_id"], r["n_samples"])
            for r in ds[split].select_columns(["episode_id", "n_samples"])
        ] == rows
    assert (
        abs(
            sum(ds["test"][0]["accel_z"])
            - _q(f"SELECT list_sum(accel_z) FROM '{out}/data/test.parquet' LIMIT 1")[0][0]
        )
        < 1e-2
    )
    # list / show
    code, out_json, _ = cli_output(["datasets", "list", "--json", "--catalog", str(built)])
    assert code == 0 and {d["dataset"] for d in json.loads(out_json)} == {
        "dataset1@1.0.0",
        "dataset2@1.0.0",
        "dataset3@1.0.0",
        "severity@1.0.0",
    }
    code, show, _ = cli_output(
        ["datasets", "show", "dataset1@1.0.0", "--json", "--catalog", str(built)]
    )
    entry = json.loads(show)
    assert [(s["name"], s["rows"], s["classes"]) for s in entry["splits"]] == [
        ("train", 975, {"working": 479, "punctured": 496}),
        ("test", 413, {"working": 203, "punctured": 210}),
    ]
    assert all(len(s["sha256"]) == 64 for s in entry["sources"] + entry["splits"])
