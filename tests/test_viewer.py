"""`punctures view`: the saved .rrd verifies, and holds the source's values and times.

Headless: `--save` everywhere, and `--serve` once, on localhost ports, read back through
the rerun CLI as a second viewer would (no display is needed). The source side of each
comparison is read independently of the viewer (the recorder's session reader, pyarrow
on the split, the report's own Parquet), so a mistake in the viewer's readers shows.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from recorder_helpers import SMALL_PLAN, rerun_binary, run_cli

from punctures.cli.main import main
from punctures.recorder import mcap_format as fmt
from punctures.recorder import messages as msg
from punctures.recorder.session_reader import decode_channel, read_session
from punctures.viewer import paths as vp
from punctures.viewer.readback import read_rrd

RECIPE = "name: small\nselect: {chambers: [2, 3]}\nsplits: {ratios: {test: 1.0}}\nrequire: {min_episodes: 1}\n"


def _cli(args: list[str]) -> int:
    try:
        main(args)
    except SystemExit as err:
        return int(err.code or 0)
    return 0


@pytest.fixture(autouse=True)
def _no_telemetry(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.setenv("RERUN_ANALYTICS", "off")
    monkeypatch.setenv("TELEMETRY_ENABLED", "false")


@pytest.fixture(scope="module")
def world(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """A small campaign (severity protocol: pressure; contact block: tip force), a
    dataset built from it, and a report folder scoring its test split."""
    root = tmp_path_factory.mktemp("viewer")
    plan = root / "plan.yaml"
    plan.write_text(SMALL_PLAN, encoding="utf-8")
    camp = root / "camp"
    assert _cli(["record", str(plan), "--out", str(camp)]) == 0
    out = root / "rep"
    recipe = root / "recipe.yaml"
    recipe.write_text(RECIPE, encoding="utf-8")
    catalog = out / "catalog.yaml"
    assert (
        _cli(
            [
                "datasets",
                "build",
                str(recipe),
                "--from",
                str(camp),
                "--version",
                "1.0.0",
                "--catalog",
                str(catalog),
            ]
        )
        == 0
    )
    split = out / "small" / "1.0.0" / "test.parquet"
    t = pq.read_table(
        split, columns=["episode_id", "chamber", "is_punctured", "diameter_mm"]
    ).to_pydict()
    report = out / "report"
    report.mkdir()
    n = len(t["episode_id"])
    rows: dict[str, list] = {
        k: []
        for k in (
            "dataset",
            "episode_id",
            "chamber",
            "detector",
            "rule",
            "score",
            "threshold",
            "predicted_punctured",
            "is_punctured",
        )
    }
    rng = np.random.default_rng(1)
    scores = {d: rng.uniform(0, 4, n) for d in ("autoencoder/ttest", "ocsvm/ttest")}
    for det, rule, thr in (
        ("autoencoder/ttest", "paper", 2.0),
        ("autoencoder/ttest", "deployable", 3.0),
        ("ocsvm/ttest", "paper", 0.5),
    ):
        score = scores[det]  # a detector's score does not depend on the threshold rule
        rows["dataset"] += ["small"] * n
        rows["episode_id"] += t["episode_id"]
        rows["chamber"] += t["chamber"]
        rows["detector"] += [det] * n
        rows["rule"] += [rule] * n
        rows["score"] += score.tolist()
        rows["threshold"] += [thr] * n
        rows["predicted_punctured"] += (score >= thr).tolist()
        rows["is_punctured"] += t["is_punctured"]
    sev = {
        "dataset": "small@1.0.0:test",
        "episode_id": t["episode_id"],
        "diameter_mm": t["diameter_mm"],
        "alpha": [0.5 if p else 0.0 for p in t["is_punctured"]],
        "predicted": rng.uniform(0, 1, n).tolist(),
    }
    table = pa.table(rows).replace_schema_metadata(
        {"punctures.kind": "episode-scores", "punctures.severity": json.dumps(sev)}
    )
    pq.write_table(table, report / "episode_scores.parquet")
    (report / "metrics.json").write_text(
        json.dumps({"datasets": {"small": "small@1.0.0:test"}}), encoding="utf-8"
    )
    return {"root": root, "camp": camp, "catalog": catalog, "split": split, "report": report}


def _verify(path: Path) -> None:
    env = {**os.environ, "RERUN_ANALYTICS": "off", "TELEMETRY_ENABLED": "false"}
    res = subprocess.run(
        [rerun_binary(), "rrd", "verify", str(path)],
        capture_output=True,
        text=True,
        env=env,
        timeout=120,
        check=False,
    )
    assert res.returncode == 0, res.stderr + res.stdout


def test_recording_view_holds_the_mcap_samples_and_times(
    world: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    rrd = tmp_path / "camp.rrd"
    code, out, err = run_cli(["view", str(world["camp"]), "--save", str(rrd)], capsys)
    assert code == 0, err
    assert f"rerun {rrd}" in out and "0.41" in out
    _verify(rrd)
    data = read_rrd(rrd)
    session_path = sorted(world["camp"].glob("session-*.mcap"))[0]
    s = read_session(session_path)
    imu_t = s.channel(fmt.TOPIC_IMU).log_time
    imu = decode_channel(s.channel(fmt.TOPIC_IMU), msg.IMU)
    v_t = s.channel(fmt.TOPIC_VALVES).log_time
    v = decode_channel(s.channel(fmt.TOPIC_VALVES), msg.VALVE)
    p_t = s.channel(fmt.TOPIC_PRESSURE).log_time
    p = decode_channel(s.channel(fmt.TOPIC_PRESSURE), msg.pressure_layout(7))
    f_t = s.channel(fmt.TOPIC_FORCE).log_time
    f = decode_channel(s.channel(fmt.TOPIC_FORCE), msg.FORCE)
    assert len(s.episodes) == 9
    saw_pressure = saw_force = False
    for er in s.episodes:
        lab = er.labels
        key = f"{lab['campaign']}/{session_path.stem}/{er.episode_id}"
        m = (imu_t >= lab["start_ns"]) & (imu_t <= lab["end_ns"])
        for axis in "xyz":
            ent = data[vp.accel(key, axis)]
            np.testing.assert_array_equal(ent.time(vp.RIG_TIME), imu_t[m])
            np.testing.assert_array_equal(ent.time(vp.EPISODE_TIME), imu_t[m] - lab["start_ns"])
            np.testing.assert_array_equal(
                ent.scalars(), imu[f"accel_{axis}"][m] * imu["accel_scale"][m]
            )
            ent = data[vp.gyro(key, axis)]
            np.testing.assert_array_equal(
                ent.scalars(), imu[f"gyro_{axis}"][m] * imu["gyro_scale"][m]
            )
        mv = (v_t >= lab["start_ns"]) & (v_t <= lab["end_ns"])
        assert mv.sum() > 0
        for enum, kind in ((1, "inlet"), (2, "exhaust")):
            sel = mv & (v["valve"] == enum)
            for chamber in np.unique(v["chamber"][sel]):
                ent = data[vp.valve(key, int(chamber), kind)]
                mm = sel & (v["chamber"] == chamber)
                np.testing.assert_array_equal(ent.time(vp.RIG_TIME), v_t[mm])
                np.testing.assert_array_equal(ent.scalars(), v["open"][mm].astype(float))
        text = data[vp.labels(key)].texts("TextDocument:text")[0]
        for want in (
            key,
            f"| chamber under test | {lab['chamber']} |",
            f"| state | {lab['state']} |",
            f"| puncture diameter (mm) | {lab['puncture_diameter_mm']:g} |",
            f"| block_name | {lab['block_name']} |",
        ):
            assert want in text
        # pressure and force in physical units: (counts - offset) x scale, as
        # docs/recording-format.md defines them
        mp = (p_t >= lab["start_ns"]) & (p_t <= lab["end_ns"])
        if vp.pressure(key, 1) in data:
            saw_pressure = True
            for c in range(7):
                ent = data[vp.pressure(key, c + 1)]
                np.testing.assert_array_equal(ent.time(vp.RIG_TIME), p_t[mp])
                kpa = (p["counts"][mp, c].astype(float) - p["offset_counts"][mp]) * p["scale_kpa"][
                    mp
                ]
                np.testing.assert_allclose(ent.scalars(), kpa, rtol=1e-12)
        mf = (f_t >= lab["start_ns"]) & (f_t <= lab["end_ns"])
        if vp.tip_force(key) in data:
            saw_force = True
            ent = data[vp.tip_force(key)]
            np.testing.assert_array_equal(ent.time(vp.RIG_TIME), f_t[mf])
            newton = (f["counts"][mf].astype(float) - f["offset_counts"][mf]) * f["scale_n"][mf]
            np.testing.assert_allclose(ent.scalars(), newton, rtol=1e-12)
    assert saw_pressure and saw_force  # severity protocol records pressure; contact gives force


def test_dataset_view_filters_and_holds_the_split_values(
    world: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    rrd = tmp_path / "ds.rrd"
    code, _, err = run_cli(
        [
            "view",
            "small@1.0.0:test",
            "--catalog",
            str(world["catalog"]),
            "--chamber",
            "2",
            "--punctured",
            "--save",
            str(rrd),
        ],
        capsys,
    )
    assert code == 0, err
    _verify(rrd)
    data = read_rrd(rrd)
    t = pq.read_table(world["split"]).to_pydict()
    wanted = [
        i for i in range(len(t["episode_id"])) if t["chamber"][i] == 2 and t["is_punctured"][i]
    ]
    assert wanted
    shown = {k.rsplit("/labels", 1)[0] for k in data if k.endswith("/labels")}
    assert shown == {vp.episode_root(t["episode_id"][i]) for i in wanted}
    for i in wanted:
        key = t["episode_id"][i]
        ent = data[vp.gyro(key, "z")]
        np.testing.assert_array_equal(
            ent.time(vp.EPISODE_TIME), np.rint(np.asarray(t["t_s"][i]) * 1e9).astype(np.int64)
        )
        np.testing.assert_array_equal(
            ent.scalars(), np.asarray(t["imu"][i][5], dtype=np.float32).astype(np.float64)
        )
        ent = data[vp.valve(key, 2, "exhaust")]
        m = (np.asarray(t["valve_chamber"][i]) == 2) & (np.asarray(t["valve_kind"][i]) == "exhaust")
        np.testing.assert_array_equal(
            ent.scalars(), np.asarray(t["valve_open"][i])[m].astype(float)
        )


def test_report_view_has_score_and_threshold_of_every_test_episode(
    world: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    rrd = tmp_path / "rep.rrd"
    code, _, err = run_cli(["view", str(world["report"].parent), "--save", str(rrd)], capsys)
    assert code == 0, err
    _verify(rrd)
    data = read_rrd(rrd)
    scores = pq.read_table(world["report"] / "episode_scores.parquet").to_pandas()
    order = {e: k for k, e in enumerate(dict.fromkeys(scores["episode_id"]))}
    for (det, rule), rows in scores.groupby(["detector", "rule"]):
        pos = rows["episode_id"].map(order).to_numpy()
        thr = data[vp.threshold("small", det, rule)]
        np.testing.assert_array_equal(np.sort(thr.time(vp.TEST_EPISODE)), np.sort(pos))
        np.testing.assert_allclose(thr.scalars(), rows["threshold"].to_numpy())
        got: dict[int, float] = {}
        for label in ("working", "punctured"):
            path = vp.score("small", det, label)
            if path in data:
                got |= dict(
                    zip(
                        data[path].time(vp.TEST_EPISODE).tolist(),
                        data[path].scalars().tolist(),
                        strict=True,
                    )
                )
        assert got == dict(zip(pos.tolist(), rows["score"].tolist(), strict=True))
        wrong = rows["predicted_punctured"] != rows["is_punctured"]
        mis = data.get(vp.misclassified("small", det, rule))
        n_mis = len(mis.time(vp.TEST_EPISODE)) if mis is not None else 0
        assert n_mis == int(wrong.sum())
    assert len(data[vp.severity("small", "alpha")].scalars()) == len(order)
    assert any(k.endswith("/labels") for k in data)  # the test episodes' signals came along


HEAVY = ("torch", "matplotlib", "scipy", "sklearn", "numba")
_IMPORTED_AFTER_VIEW = """
import sys
from punctures.cli.main import main
try:
    main(sys.argv[1:])
except SystemExit as err:
    if err.code:
        raise
print(" ".join(sorted({m.partition(".")[0] for m in sys.modules})))
"""


@pytest.mark.parametrize("kind", ["recording", "dataset", "report"])
def test_view_save_imports_no_learning_or_plotting_package(
    world: dict[str, Path], tmp_path: Path, kind: str
) -> None:
    """`punctures view ... --save` in a fresh interpreter: neither torch, matplotlib,
    scipy, scikit-learn nor numba is ever imported, whatever the source."""
    source = {
        "recording": [str(sorted(world["camp"].glob("session-*.mcap"))[0])],
        "dataset": ["small@1.0.0:test", "--catalog", str(world["catalog"])],
        "report": [str(world["report"].parent)],
    }[kind]
    rrd = tmp_path / "v.rrd"
    env = {**os.environ, "RERUN_ANALYTICS": "off", "TELEMETRY_ENABLED": "false"}
    res = subprocess.run(
        [sys.executable, "-c", _IMPORTED_AFTER_VIEW, "view", *source, "--save", str(rrd)],
        capture_output=True,
        text=True,
        env=env,
        timeout=300,
        check=False,
    )
    assert res.returncode == 0, res.stderr
    assert rrd.is_file()
    imported = set(res.stdout.split("\n")[-2].split())
    assert "punctures" in imported and "rerun" in imported  # the line is the module list
    assert imported.isdisjoint(HEAVY), sorted(imported & set(HEAVY))


def test_score_table_reads_back_what_was_written(tmp_path: Path) -> None:
    from punctures.apps.score_table import COLUMNS, read_score_table, write_score_table
    from punctures.errors import InvalidInput

    rows = {
        "dataset": ["d1", "d1", "d3"],
        "episode_id": ["c/s/0", "c/s/1", "c/s/0"],
        "chamber": [3, 4, 3],
        "detector": ["autoencoder/ttest"] * 3,
        "rule": ["paper", "paper", "deployable"],
        "score": [0.5, 2.25, 1.0],
        "threshold": [1.0, 1.0, 0.75],
        "predicted_punctured": [False, True, True],
        "is_punctured": [False, True, False],
    }
    severity = {
        "dataset": "severity@1.0.0:test",
        "episode_id": ["c/s/9"],
        "diameter_mm": [1.3],
        "alpha": [0.6],
        "predicted": [0.55],
    }
    path = tmp_path / "episode_scores.parquet"
    write_score_table(path, rows, "test 0", severity)
    table = read_score_table(path)
    for column in COLUMNS:
        assert getattr(table, column).tolist() == rows[column], column
    assert table.severity == severity
    meta = pq.read_schema(path).metadata
    assert (
        meta[b"punctures.kind"] == b"episode-scores"
        and meta[b"punctures.code_version"] == b"test 0"
    )
    write_score_table(path, rows, "test 0")
    assert read_score_table(path).severity is None
    pq.write_table(pa.table({"dataset": ["d1"]}), path)
    with pytest.raises(InvalidInput, match="lacks chamber, detector"):
        read_score_table(path)


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["/no/such/thing"], "no such file or folder"),
        (["{txt}"], "no known kind"),
        (["{fake}"], "not an MCAP file"),
        (["{empty}"], "no recording or report"),
        (["{camp}", "--chamber", "7"], "no episode of"),
        (["{camp}", "--diameter", "0.51"], "no episode of"),
        (["small@9.9.9:test", "--catalog", "{catalog}"], "no such dataset version"),
        (["small@1.0.0:test", "--catalog", "{catalog}", "--chamber", "1"], "no episode of"),
        (["small@1.0.0:valid", "--catalog", "{catalog}"], "has no split"),
        (["nonsense@", "--catalog", "{catalog}"], "NAME@VERSION"),
        (["{camp}", "--chamber", "9"], "chambers are 1 to 7"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(
    world: dict[str, Path],
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    args: list[str],
    needle: str,
) -> None:
    (tmp_path / "notes.txt").write_text("hello")
    (tmp_path / "fake.mcap").write_text("hello")
    (tmp_path / "empty").mkdir()
    subst = {
        "txt": tmp_path / "notes.txt",
        "fake": tmp_path / "fake.mcap",
        "empty": tmp_path / "empty",
        "camp": world["camp"],
        "catalog": world["catalog"],
    }
    argv = [a.format(**subst) for a in args]
    rrd = tmp_path / "x.rrd"
    code, out, err = run_cli(["view", *argv, "--save", str(rrd)], capsys)
    assert code == 2, (out, err)
    assert err.startswith("error: ") and needle in err and err.count("\n") == 1, err
    assert not rrd.exists()


def test_modes_are_exclusive_and_spawn_needs_a_display(
    world: dict[str, Path],
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    code, _, err = run_cli(["view", str(world["camp"])], capsys)
    assert code == 2 and "exactly one of" in err
    code, _, err = run_cli(
        ["view", str(world["camp"]), "--spawn", "--save", str(tmp_path / "a.rrd")], capsys
    )
    assert code == 2 and "exactly one of" in err
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    code, _, err = run_cli(["view", str(world["camp"]), "--spawn"], capsys)
    assert code == 2 and "--save FILE.rrd" in err
    code, _, err = run_cli(["view", str(world["camp"]), "--save", str(tmp_path / "a.txt")], capsys)
    assert code == 2 and ".rrd" in err


def listening_on(port: int) -> set[str]:
    """The local addresses with a TCP socket listening on `port` (Linux's /proc/net)."""
    import ipaddress

    found = set()
    for table, size in (("/proc/net/tcp", 4), ("/proc/net/tcp6", 16)):
        for line in Path(table).read_text().splitlines()[1:]:
            local, state = line.split()[1], line.split()[3]
            addr, _, hex_port = local.partition(":")
            if state == "0A" and int(hex_port, 16) == port:  # 0A: LISTEN
                raw = bytes.fromhex(addr)
                # the kernel prints each 32-bit word in host (little-endian) order
                raw = b"".join(raw[i : i + 4][::-1] for i in range(0, size, 4))
                found.add(str(ipaddress.ip_address(raw)))
    return found


def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.filterwarnings("ignore:RRD file has no footer")  # a live stream has none yet
def test_serve_streams_the_same_view_and_hosts_the_web_viewer(
    world: dict[str, Path], tmp_path: Path
) -> None:
    import signal
    import time
    import urllib.request

    saved = tmp_path / "saved.rrd"
    assert _cli(["view", str(world["camp"]), "--limit", "2", "--save", str(saved)]) == 0
    web, grpc, own = _free_port(), _free_port(), _free_port()
    env = {**os.environ, "RERUN_ANALYTICS": "off"}
    cmd = [sys.executable, "-m", "punctures.cli.main", "view", str(world["camp"]), "--limit", "2"]
    server = subprocess.Popen(
        [*cmd, "--serve", "--web-port", str(web), "--grpc-port", str(grpc)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )
    got = tmp_path / "got.rrd"
    client = None
    try:
        first = server.stdout.readline()
        assert first.startswith(f"web viewer: http://127.0.0.1:{web}/"), first
        url = f"rerun+http://127.0.0.1:{grpc}/proxy"
        assert url in first
        with urllib.request.urlopen(f"http://127.0.0.1:{web}/", timeout=10) as page:
            assert page.status == 200
        # both servers on the loopback interface only, by default
        assert listening_on(web) == listening_on(grpc) == {"127.0.0.1"}
        client = subprocess.Popen(
            [rerun_binary(), url, "--save", str(got), "--port", str(own)],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            env=env,
        )
        want = read_rrd(saved)
        key = next(k for k in want if k.endswith("/imu/accel/x"))
        deadline = time.monotonic() + 60
        data: dict = {}
        while time.monotonic() < deadline:
            time.sleep(1)
            try:
                data = read_rrd(got)
            except Exception:  # still being written
                continue
            if key in data and len(data[key].scalars()) == len(want[key].scalars()):
                break
        assert set(want) <= set(data)
        np.testing.assert_array_equal(data[key].scalars(), want[key].scalars())
    finally:
        if client is not None:
            client.kill()
            client.wait(10)
        server.send_signal(signal.SIGINT)
        try:  # rerun's servers can take a while to shut down on a loaded machine
            server.wait(60)
        except subprocess.TimeoutExpired:
            server.kill()
            raise
    assert server.returncode in (0, 130), server.stderr.read()
    # the servers went with it: nothing left listening on either port
    assert listening_on(web) == listening_on(grpc) == set()


def test_bind_exposes_the_servers_on_purpose_with_a_warning(
    world: dict[str, Path], tmp_path: Path, capsys
) -> None:
    import signal

    code, _, err = run_cli(["view", str(world["camp"]), "--serve", "--bind", "lab-pc"], capsys)
    assert code == 2 and "--bind" in err and "not an IP address" in err, err
    saved = tmp_path / "a.rrd"
    code, _, err = run_cli(
        ["view", str(world["camp"]), "--save", str(saved), "--bind", "0.0.0.0"], capsys
    )
    assert code == 2 and "--serve only" in err and not saved.exists(), err
    web, grpc = _free_port(), _free_port()
    env = {**os.environ, "RERUN_ANALYTICS": "off"}
    cmd = [sys.executable, "-m", "punctures.cli.main", "view", str(world["camp"]), "--limit", "1"]
    server = subprocess.Popen(
        [*cmd, "--serve", "--bind", "0.0.0.0", "--web-port", str(web), "--grpc-port", str(grpc)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )
    try:
        first = server.stdout.readline()
        assert first.startswith(f"web viewer: http://127.0.0.1:{web}/"), first
        assert listening_on(web) == listening_on(grpc) == {"0.0.0.0"}
    finally:
        server.send_signal(signal.SIGINT)
        try:
            server.wait(60)
        except subprocess.TimeoutExpired:
            server.kill()
            raise
    err = server.stderr.read()
    assert "warning: --bind 0.0.0.0" in err and "other machines" in err, err
    assert listening_on(web) == listening_on(grpc) == set()  # not left exposed
