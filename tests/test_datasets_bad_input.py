"""Datasets: every bad input (damaged, unlabelled or foreign recordings, bad recipes,
immutable versions, catalog paths), each one error line with nothing written.

Uses the session's recordings of the four built-in plans (`recordings`, `built`:
tests/conftest.py) and works on copies of them.
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import pytest
from recorder_helpers import build_args, cli_output, inside_a_chunk

from punctures.datasets.catalog import load_catalog


@pytest.fixture(autouse=True)
def _cwd(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)  # never the repository root


def _copy_campaign(recordings: Path, plan: str, tmp_path: Path) -> Path:
    dst = tmp_path / "rec" / plan
    shutil.copytree(recordings / plan, dst)
    return dst


def _snapshot(folder: Path) -> dict[str, bytes]:
    return {
        str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()
    }


def test_truncated_recording_reports_left_out_and_fails_the_built_in_recipe(
    recordings: Path, tmp_path: Path
) -> None:
    camp = _copy_campaign(recordings, "paper-dataset2", tmp_path)
    session = camp / "session-0001.mcap"
    os.truncate(session, session.stat().st_size * 2 // 3)
    cat = tmp_path / "cat" / "catalog.yaml"
    code, _, err = cli_output(build_args("dataset2", camp, cat))
    assert code == 1
    assert "needs at least 99 episodes" in err and "left out" in err
    assert not cat.exists()
    # a recipe that asks for less is satisfied: exit 0, the cut episode reported
    recipe = tmp_path / "small.yaml"
    recipe.write_text(
        "name: small\nselect: {chambers: [4]}\nsplits: {ratios: {test: 1.0}}\nrequire: {min_episodes: 10}\n"
    )
    code, out, err = cli_output(build_args(recipe, camp, cat, as_json=True))
    assert code == 0, err
    result = json.loads(out)
    assert 10 <= result["rows"] < 99
    reasons = [lo["reason"] for lo in result["left_out"]]
    assert any(
        "lost in the cut or damaged part of paper-dataset2/session-0001.mcap" in r for r in reasons
    )
    assert "recording was cut" in err or "truncated" in err


def test_corrupt_chunk_is_reported(recordings: Path, tmp_path: Path) -> None:
    camp = _copy_campaign(recordings, "paper-dataset3", tmp_path)
    session = camp / "session-0001.mcap"
    data = bytearray(session.read_bytes())
    at = inside_a_chunk(data, 0.5)
    for k in range(200):
        data[at + k] ^= 0xFF
    session.write_bytes(bytes(data))
    cat = tmp_path / "cat" / "catalog.yaml"
    code, _, err = cli_output(build_args("dataset3", camp, cat))
    assert code == 1 and "needs at least" in err
    assert "chunk at byte" in err
    assert "Traceback" not in err and not cat.exists()


def test_recording_without_labels_is_refused(tmp_path: Path) -> None:
    import numpy as np

    from punctures.recorder import messages as msg
    from punctures.recorder.mcap_writer import McapWriter, encode_messages

    camp = tmp_path / "nolabels"
    camp.mkdir()
    w = McapWriter(camp / "session-0001.mcap")
    sid = w.add_schema(msg.IMU.full_name, "protobuf", msg.schema_data())
    cid = w.add_channel("/imu", sid, "protobuf", {"rate_hz": "1000"})
    p = msg.IMU.empty(100)
    p["seq"] = np.arange(100)
    t = np.arange(100, dtype=np.int64) * 1_000_000
    rec = encode_messages(cid, t, p["seq"], p.view(np.uint8).reshape(100, -1))
    w.write_chunk(rec.tobytes(), t, np.full(100, cid), np.arange(100) * rec.shape[1])
    w.close()
    cat = tmp_path / "cat" / "catalog.yaml"
    code, _, err = cli_output(build_args("dataset1", camp, cat))
    assert code == 2
    assert "no labelled episodes" in err and "carries no labels" in err
    assert len(err.strip().splitlines()) == 1 or err.count("error:") == 1


def test_unknown_recipe_field_and_bad_names(recordings: Path, tmp_path: Path) -> None:
    recipe = tmp_path / "r.yaml"
    recipe.write_text("name: r\nselect: {chamberz: [1]}\n")
    cat = tmp_path / "cat" / "catalog.yaml"
    code, _, err = cli_output(build_args(recipe, recordings, cat))
    assert code == 2 and "chamberz: unknown field; known fields: protocols, chambers" in err
    recipe.write_text("name: r\nwindwo: {}\n")
    code, _, err = cli_output(build_args(recipe, recordings, cat))
    assert code == 2 and "windwo: unknown field" in err
    code, _, err = cli_output(build_args("dataset2", recordings, cat, version="1.0"))
    assert code == 2 and "semantic version" in err
    code, _, err = cli_output(build_args("dataset2", recordings, cat, name="../evil"))
    assert code == 2 and "not a dataset name" in err
    code, _, err = cli_output(build_args("nosuch", recordings, cat))
    assert code == 2 and "neither a built-in recipe" in err
    assert not cat.exists()


def test_existing_version_with_other_content_is_refused(recordings: Path, tmp_path: Path) -> None:
    cat = tmp_path / "cat" / "catalog.yaml"
    src = str(recordings / "paper-dataset2")
    assert cli_output(build_args("dataset2", src, cat))[0] == 0
    before = _snapshot(cat.parent)
    changed = tmp_path / "d2.yaml"
    changed.write_text(
        "name: dataset2\nselect: {chambers: [4], other_failed: [3, 5]}\n"
        "window: {length_ms: 900}\nsplits: {ratios: {test: 1.0}}\n"
    )
    code, _, err = cli_output(build_args(changed, src, cat))
    assert code == 2
    assert (
        "dataset2@1.0.0" in err
        and "other content" in err
        and "the recipe differs" in err
        and "1.0.1" in err
    )
    assert _snapshot(cat.parent) == before
    code, _, _ = cli_output(build_args(changed, src, cat, version="1.0.1"))
    assert code == 0
    assert [e.ref for e in load_catalog(cat).entries] == ["dataset2@1.0.0", "dataset2@1.0.1"]


def test_catalog_path_escaping_its_root_is_refused(built: Path, tmp_path: Path) -> None:
    cat = tmp_path / "c" / "catalog.yaml"
    shutil.copytree(built.parent, cat.parent)
    text = cat.read_text().replace("path: dataset2/1.0.0/test.parquet", "path: ../../etc/passwd")
    cat.write_text(text)
    for args in (["list"], ["verify"], ["show", "dataset1@1.0.0"]):
        code, _, err = cli_output(["datasets", *args, "--catalog", str(cat)])
        assert code == 1, args
        assert "points outside the catalog folder" in err
    code, _, err = cli_output(build_args("dataset2", tmp_path, cat, version="9.0.0"))
    assert code == 1 and cat.read_text() == text
    cat.write_text(
        built.read_text().replace("path: dataset2/1.0.0/test.parquet", "path: /etc/passwd")
    )
    assert cli_output(["datasets", "verify", "--catalog", str(cat)])[0] == 1


def test_subprocess_error_is_one_line_without_traceback(tmp_path: Path) -> None:
    import subprocess
    import sys

    res = subprocess.run(
        [sys.executable, "-m", "punctures.cli.main", "datasets", "show", "nope@1.0.0", "--catalog", str(tmp_path / "none.yaml")],
        capture_output=True, text=True, cwd=tmp_path, check=False,
    )  # fmt: skip
    assert res.returncode == 2
    assert res.stderr.startswith("error: ") and len(res.stderr.strip().splitlines()) == 1


def test_files_of_the_stock_mcap_writer_are_read_through_their_message_indexes(
    tmp_path: Path,
) -> None:
    """Another writer (the `mcap` package: message indexes, small chunks, an episode
    spread over many chunks) reads the same as ours."""
    import numpy as np
    from mcap.writer import Writer

    from punctures.datasets.reader import ReadReport, read_folders
    from punctures.recorder import messages as msg

    camp = tmp_path / "other-writer"
    camp.mkdir()
    n = 1240
    with open(camp / "session-0001.mcap", "wb") as fh:
        w = Writer(fh, chunk_size=4096)
        w.start()
        sid = w.register_schema("punctures.v1.EpisodeBoundary", "protobuf", msg.schema_data())
        ep_ch = w.register_channel("/episodes", "protobuf", sid)
        imu_ch = w.register_channel("/imu", "protobuf", sid, metadata={"rate_hz": "1000"})
        v_ch = w.register_channel("/valves", "protobuf", sid)
        labels = dict(
            episode_id=0, campaign="other", protocol="localisation", chamber=2, state="working",
            rig_id="x", start_ns=10**9, end_ns=10**9 + n * 10**6,
        )  # fmt: skip
        w.add_message(
            ep_ch, 10**9, msg.encode_boundary(boundary=msg.BEGIN, **labels), 10**9, sequence=0
        )
        p = msg.IMU.empty(n)
        p["seq"] = np.arange(n)
        p["accel_z"] = 1000
        p["accel_scale"] = 0.01
        p["gyro_scale"] = 0.001
        raw = p.view(np.uint8).reshape(n, -1)
        v = msg.VALVE.empty(4)
        v["chamber"] = 2
        v["valve"] = [1, 1, 2, 2]
        v["open"] = [1, 0, 1, 0]
        vt = [10**9 + 200 * 10**6, 10**9 + 220 * 10**6, 10**9 + 720 * 10**6, 10**9 + 740 * 10**6]
        vi = 0
        for i in range(n):
            t = 10**9 + i * 10**6
            while vi < 4 and vt[vi] <= t:
                w.add_message(v_ch, vt[vi], v[vi : vi + 1].tobytes(), vt[vi], sequence=vi)
                vi += 1
            w.add_message(imu_ch, t, raw[i].tobytes(), t, sequence=i)
        end = labels["end_ns"]
        w.add_message(
            ep_ch,
            end,
            msg.encode_boundary(boundary=msg.END, imu_samples=n, valve_events=4, **labels),
            end,
            sequence=1,
        )
        w.finish()
    report = ReadReport()
    eps = list(read_folders([camp], report))
    assert report.left_out == [] and report.files[0].problems == []
    assert len(eps) == 1 and eps[0].n_imu == n and eps[0].valve_kind.tolist() == [0, 0, 1, 1]
    assert np.allclose(eps[0].imu[2], 10.0) and eps[0].dropped_samples == 0
    # cut inside the episode (it spans many chunks): left out as cut, nothing else read
    data = (camp / "session-0001.mcap").read_bytes()
    (camp / "session-0001.mcap").write_bytes(data[: len(data) * 6 // 10])
    report = ReadReport()
    assert list(read_folders([camp], report)) == []
    assert [lo.reason for lo in report.left_out] == [
        "cut before its closing boundary (the recording was cut or damaged)"
    ]
    assert any("cut off" in p or "was cut" in p for p in report.files[0].problems)


def test_selection_null_selects_any_and_an_empty_list_is_refused() -> None:
    from punctures.datasets.recipes import parse_recipe
    from punctures.errors import InvalidInput

    r = parse_recipe({"name": "r", "select": {"chambers": None, "labels": None}})
    assert r.select.chambers is None  # any chamber of the recordings' actuator
    assert r.select.labels == ("working", "punctured")
    assert parse_recipe({"name": "r", "select": {"other_failed": []}}).select.other_failed == ()
    for field in ("chambers", "labels", "diameters_mm", "campaigns", "protocols"):
        with pytest.raises(InvalidInput, match=f"{field}.*empty list selects no episode"):
            parse_recipe({"name": "r", "select": {field: []}})
