"""`punctures reproduce --quick`, `train`, `evaluate` and the models on disk, end to end."""

from __future__ import annotations

import dataclasses
import json
import pickle
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
import yaml

from punctures.apps import workflow
from punctures.apps.report import EPISODE_SCORES, side_by_side, side_by_side_records, write_report
from punctures.datasets.build import build_dataset
from punctures.datasets.recipes import Requirements, load_recipe
from punctures.pipeline.kinds import FeatureSet
from punctures.pipeline.model_store import load_models
from punctures.recorder.sim.profiles import load_profile

PUNCTURES = [sys.executable, "-m", "punctures.cli.main"]
PAPER_ROWS = (
    "autoencoder, Dataset 1, thresh 0.4",
    "autoencoder, mean reconstruction error, Dataset 1 test",
    "autoencoder, Dataset 2, thresh 0.4",
    "autoencoder, Dataset 3",
    "one-class SVM, Dataset 1",
    "isolation forest (100 learners), Dataset 1",
    "severity perceptron (tanh)",
    "response ratio (ours, beyond the paper)",
    "innovation ratio (ours, beyond the paper)",
    "recovery",
)


def run(*args: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run([*PUNCTURES, *args], capture_output=True, text=True, cwd=cwd, timeout=600)


@pytest.fixture(scope="module")
def quick_run(tmp_path_factory) -> tuple[Path, subprocess.CompletedProcess[str]]:
    out = tmp_path_factory.mktemp("reproduce")
    result = run("reproduce", "--out", str(out), "--quick", "--json", cwd=out)
    assert result.returncode == 0, result.stderr[-2000:]
    return out, result


@pytest.fixture(scope="module")
def quick(quick_run) -> Path:
    return quick_run[0]


def test_quick_json_is_the_report_table_and_the_stage_times(quick_run):
    out, result = quick_run
    data = json.loads(result.stdout)  # stdout holds the one JSON object, nothing else
    metrics = json.loads((out / "report" / "metrics.json").read_text())
    assert data["results"] == metrics["side_by_side"] and data["simulated"] is True
    assert data["report"] == str(out / "report" / "report.md") and data["quick"] is True
    assert set(data["stage_seconds"]) == {"record", "datasets", "train", "evaluate"}
    # off a terminal: plain progress lines on stderr, each stage counted, no bar escapes
    assert "reproduce 4/4 stages" in result.stderr and "\x1b[" not in result.stderr
    assert "trained" in result.stderr and "read " in result.stderr


def test_quick_report_has_every_row_of_the_paper_table(quick):
    report = (quick / "report" / "report.md").read_text()
    assert "results of the simulator, not of a real actuator" in report
    assert "A quick run (`--quick`)" in report  # never mistaken for a reproduction
    # the default rig is the calibrated one, and the report says what was fitted
    assert "Simulated rig profile: `paper-calibrated`" in report
    assert "**Calibration:** the rig profile `paper-calibrated`" in report
    assert "**blind prediction**" in report
    test_rows = pq.read_metadata(next((quick / "dataset1").rglob("test.parquet"))).num_rows
    assert f"dataset1 = `dataset1@1.0.0:test` ({test_rows} episodes:" in report
    table = [line for line in report.splitlines() if line.startswith("| ")]
    for row in PAPER_ROWS:
        assert any(line.startswith(f"| {row} |") for line in table), row
    metrics = json.loads((quick / "report" / "metrics.json").read_text())
    assert [r["result"] for r in metrics["side_by_side"]] == list(PAPER_ROWS)
    fitted = metrics["calibration"]["paper-calibrated"]["fitted"]
    assert set(fitted) == set(load_profile("paper-calibrated").provenance.targets)
    assert all("not evaluated" not in r["deployable_rule"] for r in metrics["side_by_side"][:9])
    for fig in metrics["figures"]:
        assert (quick / "report" / fig).stat().st_size > 1000
    names = {Path(f).name for f in metrics["figures"]}
    for needed in (
        "roc_curves.png",
        "reconstruction_errors_dataset1.png",
        "alpha_vs_diameter.png",
        "severity_pca.png",
        "severity_predicted_vs_true.png",
        "accuracy_per_chamber_dataset1.png",
        "confusion_autoencoder_paper_rule.png",
    ):
        assert needed in names


def test_episode_scores_cover_every_test_episode(quick):
    scores = pq.read_table(quick / "report" / EPISODE_SCORES)
    metrics = json.loads((quick / "report" / "metrics.json").read_text())
    d1 = next(s for s in metrics["detection"] if s["dataset"] == "dataset1")["episodes"]
    ae = scores.filter(
        pa.compute.and_(
            pa.compute.equal(scores["detector"], "autoencoder/ttest"),
            pa.compute.equal(scores["dataset"], "dataset1"),
        )
    )
    assert ae.num_rows == 2 * d1  # both rules, every test episode
    row = ae.to_pylist()[0]
    assert row["predicted_punctured"] == (row["score"] >= row["threshold"])
    severity = json.loads(scores.schema.metadata[b"punctures.severity"])
    assert len(severity["alpha"]) == len(severity["predicted"]) > 0


def test_reported_metrics_and_the_paper_rule_recomputed_from_the_scores(quick):
    """Every metrics.json row, recomputed here from the per-episode scores with plain
    numpy: the paper's rule is thresh x the mean score of the test batch (0.4; 1.6 for
    Dataset 3), punctured is the positive class."""
    scores = pq.read_table(quick / "report" / EPISODE_SCORES).to_pandas()
    metrics = json.loads((quick / "report" / "metrics.json").read_text())
    thresh = {
        "paper": {"dataset1": 0.4, "dataset2": 0.4, "dataset3": 1.6},
        "paper-0.4": {"dataset3": 0.4},
    }
    checked_batch_rule = 0
    for m in metrics["detection"]:
        rows = scores[
            (scores.detector == m["detector"])
            & (scores.dataset == m["dataset"])
            & (scores.rule == m["rule"])
        ]
        assert len(rows) == m["episodes"] > 0
        y = rows.is_punctured.to_numpy()
        s, t = rows.score.to_numpy(), rows.threshold.to_numpy()
        p = s >= t
        assert np.array_equal(p, rows.predicted_punctured.to_numpy())
        if m["detector"].startswith("autoencoder") and m["rule"] in thresh:
            factor = thresh[m["rule"]][m["dataset"]]
            assert np.allclose(t, factor * s.mean(), rtol=1e-12)
            checked_batch_rule += 1
        tp, fp = int(np.sum(p & y)), int(np.sum(p & ~y))
        fn, tn = int(np.sum(~p & y)), int(np.sum(~p & ~y))
        assert m["confusion"] == {"tn": tn, "fp": fp, "fn": fn, "tp": tp}
        assert m["accuracy"] == pytest.approx((tp + tn) / len(y))
        assert m["precision"] == pytest.approx(tp / (tp + fp) if tp + fp else 0.0)
        assert m["recall"] == pytest.approx(tp / (tp + fn) if tp + fn else 0.0)
    assert checked_batch_rule == 2 * 4  # two autoencoders x (D1, D2, D3 at 1.6, D3 at 0.4)
    ae_d1 = next(
        m
        for m in metrics["detection"]
        if (m["detector"], m["dataset"], m["rule"]) == ("autoencoder/ttest", "dataset1", "paper")
    )
    assert ae_d1["accuracy"] > 0.85  # the seed-0 quick run: a floor, not the paper's number


def test_saved_models_load_without_pickle_and_score_the_same(quick, tmp_path):
    models = load_models(quick / "models")
    card = json.loads((quick / "models" / "autoencoder__ttest.json").read_text())
    assert card["dataset"]["ref"] == "dataset1@1.0.0" and len(card["features"]) == 20
    assert card["thresholds"]["deployable"] > 0 and card["code_version"]
    # scikit-learn's feature_names_in_, kept through the store
    ae = models.detector("autoencoder/ttest").detector
    assert ae.feature_names_in_.tolist() == card["features"] == card["feature_names_in"]
    # the model card: data version and checksums, features, thresholds, metrics, limits
    readme = (quick / "models" / "README.md").read_text()
    header = yaml.safe_load(readme.split("---\n")[1])
    assert header["datasets"] == ["dataset1@1.0.0"] and header["library_name"] == "scikit-learn"
    for sha in card["dataset"]["splits_sha256"].values():
        assert f"sha256 `{sha}`" in readme
    assert "**simulated rig**" in readme and "simulator result" in readme
    row = rf"\|\s*`autoencoder/ttest`\s*\|\s*autoencoder\s*\|\s*20: {re.escape(', '.join(card['features']))}\s*\|\s*{card['thresholds']['deployable']:.6g}\s*\|"
    assert re.search(row, readme), readme
    metrics = models.detector("autoencoder/ttest").metrics
    assert set(metrics) == {"false_alarm_rate_out_of_fold", "detection_rate_training_punctured"}
    assert 0 <= metrics["false_alarm_rate_out_of_fold"] <= 0.05  # the 0.99 quantile's
    detected = f"{metrics['detection_rate_training_punctured']:.4g}"
    assert re.search(
        rf"autoencoder/ttest detection_rate_training_punctured\s*\|\s*{detected}\s*\|", readme
    )
    assert "# Intended uses & limitations" in readme and "## Limits" in readme
    # train again from the CLI into another folder: same models, same scores
    out = tmp_path / "models"
    result = run(
        "train",
        "dataset1@1.0.0",
        "--severity",
        "severity@1.0.0",
        "--out",
        str(out),
        "--catalog",
        str(quick / "catalog.yaml"),
        cwd=tmp_path,
    )
    assert result.returncode == 0, result.stderr[-2000:]
    again = load_models(out)
    x = np.random.default_rng(0).normal(size=(5, 20))
    for a, b in zip(models.detectors, again.detectors, strict=True):
        if a.feature_set == FeatureSet.PAPER60:
            np.testing.assert_allclose(
                a.detector.anomaly_score(x), b.detector.anomaly_score(x), rtol=1e-9
            )
        assert a.threshold == pytest.approx(b.threshold)


def test_evaluate_cli_writes_a_report(quick, tmp_path):
    result = run(
        "evaluate",
        str(quick / "models"),
        "--on",
        "dataset3@1.0.0",
        "--report",
        str(tmp_path / "r"),
        "--catalog",
        str(quick / "catalog.yaml"),
        "--json",
        cwd=tmp_path,
    )
    assert result.returncode == 0, result.stderr[-2000:]
    rows = json.loads(result.stdout)
    d3 = next(r for r in rows if r["result"] == "autoencoder, Dataset 3")
    assert "at thresh 1.6" in d3["paper_rule"]
    assert (tmp_path / "r" / "report.md").exists()


def test_evaluate_cli_takes_the_paper_multiplier_with_the_split(quick, tmp_path):
    cat = str(quick / "catalog.yaml")
    report = tmp_path / "r"
    result = run(
        "evaluate",
        str(quick / "models"),
        "--on",
        "dataset1@1.0.0:test=1.6",
        "--report",
        str(report),
        "--catalog",
        cat,
        cwd=tmp_path,
    )
    assert result.returncode == 0, result.stderr[-2000:]
    metrics = json.loads((report / "metrics.json").read_text())
    rules = {
        m["rule"]: m["rule_detail"]
        for m in metrics["detection"]
        if (m["detector"], m["dataset"]) == ("autoencoder/ttest", "dataset1")
    }
    assert rules["paper"] == "1.6 x batch mean" and rules["paper-0.4"] == "0.4 x batch mean"
    for bad, needle in (("dataset1@1.0.0=much", "'much'"), ("severity@1.0.0=1.6", "severity")):
        _one_error_line(
            run(
                "evaluate",
                str(quick / "models"),
                "--on",
                bad,
                "--report",
                str(tmp_path / "bad"),
                "--catalog",
                cat,
                cwd=tmp_path,
            ),
            needle,
        )


def test_a_renamed_build_of_the_dataset1_recipe_fills_the_dataset1_rows(quick, tmp_path):
    """The report finds the paper's Dataset 1 by the recipe its catalog entry was built
    from, not by the dataset's name: the same recordings built from the dataset1 recipe as
    `mine` give the Dataset 1 rows and figures the reproduce run gave `dataset1`."""
    recipe = dataclasses.replace(load_recipe("dataset1"), require=Requirements(min_episodes=1))
    catalog = tmp_path / "catalog.yaml"
    build_dataset(recipe, [quick / "recordings" / "paper-dataset1"], "1.0.0", catalog, name="mine")
    models = load_models(quick / "models")
    evaluation = workflow.evaluate(models, ["mine@1.0.0"], catalog, progress=None)
    assert {r.dataset for r in evaluation.detection} == {"mine"}
    rows = {r["result"]: r for r in side_by_side_records(side_by_side(evaluation))}
    reproduced = json.loads((quick / "report" / "metrics.json").read_text())["side_by_side"]
    for row in reproduced:
        if "Dataset 1" in row["result"] or row["result"].endswith(("SVM", "learners)")):
            assert row["result"] in rows
    d1_rows = [r for r in reproduced if "Dataset 1" in r["result"]]
    assert len(d1_rows) == 4
    for row in d1_rows:  # the Datasets 2 and 3 parts of the OCSVM / IF rows are absent here
        mine = rows[row["result"]]
        assert "not evaluated" not in mine["paper_rule"] + mine["deployable_rule"]
        assert row["paper_rule"].startswith(mine["paper_rule"])
        assert row["deployable_rule"].startswith(mine["deployable_rule"])
    for ours in ("response ratio", "innovation ratio"):
        ratio = rows[f"{ours} (ours, beyond the paper)"]["deployable_rule"]
        assert ratio.startswith("Dataset 1: "), ours
    write_report(evaluation, tmp_path / "report")
    figures = json.loads((tmp_path / "report" / "metrics.json").read_text())["figures"]
    for needed in ("accuracy_per_chamber_dataset1.png", "reconstruction_errors_dataset1.png"):
        assert f"figures/{needed}" in figures


def _one_error_line(result: subprocess.CompletedProcess[str], needle: str) -> None:
    assert result.returncode == 2, result.stderr
    assert needle in result.stderr
    assert "Traceback" not in result.stderr and len(result.stderr.strip().splitlines()) == 1


def test_bad_input(quick, tmp_path):
    cat = str(quick / "catalog.yaml")
    _one_error_line(
        run(
            "train", "dataset9@1.0.0", "--out", str(tmp_path / "m"), "--catalog", cat, cwd=tmp_path
        ),
        "dataset9",
    )
    _one_error_line(
        run(
            "evaluate",
            str(quick / "models"),
            "--on",
            "dataset1@9.9.9",
            "--report",
            str(tmp_path / "r"),
            "--catalog",
            cat,
            cwd=tmp_path,
        ),
        "9.9.9",
    )
    # a model folder from another feature set
    other = tmp_path / "other"
    other.mkdir()
    for f in (quick / "models").iterdir():
        (other / f.name).write_bytes(f.read_bytes())
    manifest = json.loads((other / "manifest.json").read_text())
    manifest["feature_names"] = [*manifest["feature_names"][:-1], "gz_entropy"]
    (other / "manifest.json").write_text(json.dumps(manifest))
    _one_error_line(
        run(
            "evaluate",
            str(other),
            "--on",
            "dataset1@1.0.0",
            "--report",
            str(tmp_path / "r"),
            "--catalog",
            cat,
            cwd=tmp_path,
        ),
        "another feature set",
    )
    # a model file that is a pickle is never loaded
    pickled = tmp_path / "pickled"
    pickled.mkdir()
    for f in (quick / "models").iterdir():
        (pickled / f.name).write_bytes(f.read_bytes())
    (pickled / "ocsvm__ttest.skops").write_bytes(pickle.dumps({"not": "a model"}))
    _one_error_line(
        run(
            "evaluate",
            str(pickled),
            "--on",
            "dataset1@1.0.0",
            "--report",
            str(tmp_path / "r"),
            "--catalog",
            cat,
            cwd=tmp_path,
        ),
        "pickles are never loaded",
    )


def test_output_folders_are_checked_before_any_work(quick, tmp_path):
    cat = str(quick / "catalog.yaml")
    blocker = tmp_path / "a-file"
    blocker.write_text("x")
    _one_error_line(
        run("train", "dataset1@1.0.0", "--out", str(blocker / "m"), "--catalog", cat, cwd=tmp_path),
        "is a file, not a folder",
    )
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "notes.txt").write_text("keep me")
    _one_error_line(
        run("train", "dataset1@1.0.0", "--out", str(mine), "--catalog", cat, cwd=tmp_path),
        "not empty",
    )
    _one_error_line(
        run(
            "evaluate",
            str(quick / "models"),
            "--on",
            "dataset1@1.0.0",
            "--report",
            str(mine),
            "--catalog",
            cat,
            cwd=tmp_path,
        ),
        "not empty",
    )
    assert [p.name for p in mine.iterdir()] == ["notes.txt"]
    _one_error_line(run("reproduce", "--out", str(mine), "--quick", cwd=tmp_path), "notes.txt")
    assert [p.name for p in mine.iterdir()] == ["notes.txt"]
    # the severity dataset is looked up before the detectors are trained
    _one_error_line(
        run(
            "train",
            "dataset1@1.0.0",
            "--severity",
            "nosuch@1.0.0",
            "--out",
            str(tmp_path / "m"),
            "--catalog",
            cat,
            cwd=tmp_path,
        ),
        "nosuch",
    )
    assert not (tmp_path / "m").exists()


def test_split_without_the_needed_columns(quick, tmp_path):
    from punctures.datasets.split_format import read_split
    from punctures.errors import InvalidInput

    catalog = yaml.safe_load((quick / "catalog.yaml").read_text())
    entry = next(d for d in catalog["datasets"] if d["name"] == "dataset2")
    split = quick / entry["splits"][0]["path"]
    table = pq.read_table(split).drop_columns(["imu", "valve_t_s"])
    bad = tmp_path / "bad.parquet"
    pq.write_table(table, bad)
    with pytest.raises(InvalidInput, match="imu, valve_t_s"):
        read_split(bad)
