"""`punctures benchmark SUITE --out DIR`: a tiny suite end to end (a few percent of each
campaign, two seeds, two detectors), the leaderboard recomputed from its stored scores,
its metrics against sklearn's, reuse on a rerun, and bad suites refused naming the field."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
from recorder_helpers import cli_output
from sklearn import metrics

from punctures.apps.benchmark.leaderboard import (
    METRICS,
    recompute,
    t_interval,
)
from punctures.apps.benchmark.suite import load_suite, parse_suite
from punctures.errors import InvalidInput
from punctures.pipeline.kinds import DetectorKind

TINY = """\
name: tiny
description: a smoke test of the benchmark
rig: sim
seeds: [0, 1]
fraction: 0.03
detectors: [ocsvm, response-ratio]
train_config: {selections: [ttest], folds: 2}
conditions:
  - name: nominal
    plan: paper-dataset1
    recipe: dataset1
    split: test
  - name: neighbours
    plan: paper-dataset2
  - name: two-apart
    plan:
      name: two-apart
      blocks:
        - {name: b, condition: {punctures: {2: 0.51, 6: 2.0}}, chambers: [1, 2, 6], repetitions: 40}
"""


@pytest.fixture(scope="module")
def tiny(tmp_path_factory) -> tuple[Path, Path, str]:
    root = tmp_path_factory.mktemp("bench")
    suite = root / "tiny.yaml"
    suite.write_text(TINY)
    out = root / "out"
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("SOURCE_DATE_EPOCH", "1700000000")
        code, stdout, err = cli_output(
            ["benchmark", str(suite), "--out", str(out), "--workers", "1", "--json"]
        )
    assert code == 0, err
    return suite, out, stdout


def _board(out: Path) -> dict:
    return json.loads((out / "leaderboard" / "leaderboard.json").read_text())


def test_the_leaderboard_covers_every_detector_on_every_condition(tiny):
    _, out, stdout = tiny
    summary = json.loads(stdout)
    assert summary["recorded_now"] == summary["campaigns"] == 6  # 3 campaigns x 2 seeds
    board = _board(out)
    assert board["label"] == "simulator results"
    assert board["seeds"] == [0, 1]
    assert board["conditions"] == ["nominal", "neighbours", "two-apart"]
    keys = {"ocsvm/ttest", "response-ratio"}
    assert set(board["detectors"]) == keys
    assert {(r["condition"], r["detector"]) for r in board["results"]} == {
        (c, d) for c in board["conditions"] for d in keys
    }
    for r in board["results"]:
        for m in METRICS:
            assert set(r["metrics"][m]["per_seed"]) == {"0", "1"}
    md = (out / "leaderboard" / "leaderboard.md").read_text()
    assert "simulator results" in md and "Student t interval" in md
    for fig in ("accuracy.png", "metrics.png"):
        assert (out / "leaderboard" / fig).stat().st_size > 1000


def test_the_json_is_recomputed_from_the_stored_scores(tiny, tmp_path):
    _, out, _ = tiny
    stored, again = recompute(out)
    assert stored == again
    code, stdout, err = cli_output(["benchmark", "--recompute", str(out)])
    assert code == 0, err
    assert "matches" in stdout
    # a leaderboard whose numbers were edited no longer matches its scores
    copy = tmp_path / "leaderboard"
    copy.mkdir()
    for f in (out / "leaderboard").iterdir():
        (copy / f.name).write_bytes(f.read_bytes())
    board = json.loads((copy / "leaderboard.json").read_text())
    board["results"][0]["metrics"]["accuracy"]["mean"] = 1.0 - 1e-9
    (copy / "leaderboard.json").write_text(json.dumps(board, indent=2) + "\n")
    code, _, err = cli_output(["benchmark", "--recompute", str(copy)])
    assert code == 1 and "not what its episode scores give" in err


def test_the_metrics_are_sklearns_on_the_stored_scores(tiny):
    _, out, _ = tiny
    scores = pq.read_table(out / "leaderboard" / "episode_scores.parquet").to_pandas()
    board = _board(out)
    checked = 0
    for r in board["results"]:
        for seed in ("0", "1"):
            g = scores[
                (scores.condition == r["condition"])
                & (scores.detector == r["detector"])
                & (scores.seed == int(seed))
            ]
            y, s = g.is_punctured.to_numpy(), g.score.to_numpy()
            p = s >= g.threshold.to_numpy()
            assert (p == g.predicted_punctured.to_numpy()).all()
            got = {m: r["metrics"][m]["per_seed"][seed] for m in METRICS}
            assert got["accuracy"] == metrics.accuracy_score(y, p)
            assert got["precision"] == metrics.precision_score(y, p, zero_division=0)
            assert got["recall"] == metrics.recall_score(y, p, zero_division=0)
            if len(set(y)) == 2:
                assert got["roc_auc"] == metrics.roc_auc_score(y, s)
                assert got["pr_auc"] == metrics.average_precision_score(y, s)
                checked += 1
            else:
                assert got["roc_auc"] is None and got["pr_auc"] is None
        acc = [r["metrics"]["accuracy"]["per_seed"][k] for k in ("0", "1")]
        assert r["metrics"]["accuracy"]["mean"] == pytest.approx(np.mean(acc))
    assert checked > 0


def test_one_threshold_per_detector_and_seed_from_the_training_data(tiny):
    from punctures.pipeline.model_store import load_models

    _, out, _ = tiny
    scores = pq.read_table(out / "leaderboard" / "episode_scores.parquet").to_pandas()
    meta = json.loads(
        pq.read_schema(out / "leaderboard" / "episode_scores.parquet").metadata[
            b"punctures.benchmark"
        ]
    )
    for seed, run in meta["training"].items():
        models = load_models(out / "models" / run["models"])
        for t in models.detectors:
            mine = scores[(scores.seed == int(seed)) & (scores.detector == t.key)]
            # every condition scored at the threshold the training data fixed
            assert set(mine.threshold) == {t.threshold}
            assert set(mine.condition) == {"nominal", "neighbours", "two-apart"}


def test_a_rerun_reuses_campaigns_and_models(tiny):
    suite, out, _ = tiny
    files = sorted((out / "campaigns").rglob("*.mcap"))
    before = {f: f.stat().st_mtime_ns for f in files}
    old = (out / "leaderboard" / "leaderboard.json").read_bytes()
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("SOURCE_DATE_EPOCH", "1700000000")
        code, stdout, err = cli_output(
            ["benchmark", str(suite), "--out", str(out), "--workers", "1", "--json"]
        )
    assert code == 0, err
    summary = json.loads(stdout)
    assert summary["recorded_now"] == 0 and summary["reused"] == 6
    assert summary["trained_now"] == 0 and summary["models_reused"] == 2
    assert {f: f.stat().st_mtime_ns for f in sorted((out / "campaigns").rglob("*.mcap"))} == before
    assert (out / "leaderboard" / "leaderboard.json").read_bytes() == old
    assert not [p for p in out.iterdir() if p.name.startswith(".leaderboard")]


def test_t_interval_over_seeds():
    from scipy import stats

    values = [0.9, 0.95, 0.97]
    lo, hi = t_interval(values)
    half = stats.t.ppf(0.975, 2) * np.std(values, ddof=1) / np.sqrt(3)
    assert lo == pytest.approx(np.mean(values) - half)
    assert hi == pytest.approx(min(1.0, np.mean(values) + half))
    assert t_interval([0.9]) is None
    assert t_interval([0.99, 0.6])[1] == 1.0  # clipped to the metric's range


def test_the_builtin_suite_scores_every_detector_kind():
    suite = load_suite("robustness")
    assert set(suite.detectors) == {str(k) for k in DetectorKind}
    names = [c.name for c in suite.conditions]
    assert {"nominal", "neighbours-punctured", "tip-contact"} <= set(names)
    assert suite.training.campaign.plan.name == "paper-dataset1"
    assert suite.training.campaign.rig == "sim:profile=paper-calibrated"


@pytest.mark.parametrize(
    ("change", "field"),
    [
        ({"colour": "red"}, "colour: unknown field"),
        ({"seeds": "3-1"}, "seeds:"),
        ({"fraction": 0}, "fraction:"),
        ({"detectors": ["svm"]}, "detectors: unknown detector 'svm'"),
        ({"rig": "serial:/dev/ttyACM0"}, "rig: 'serial:/dev/ttyACM0' is not a simulated rig"),
        ({"train_config": {"seed": 3}}, "train_config.seed"),
        ({"train_config": {"foldz": 3}}, "train_config.foldz: unknown field"),
        ({"train_config": {"deployable": False}}, "train_config.deployable:"),
        ({"training": {"recipe": "dataset2"}}, "training.recipe: dataset2 makes no `train` split"),
        ({"timing": 3}, "timing: expected a mapping"),
        (
            {"conditions": [{"name": "a", "plan": "paper-dataset2", "speed": 1}]},
            "conditions[0].speed: unknown field",
        ),
        (
            {
                "conditions": [
                    {
                        "name": "a",
                        "plan": {"name": "x", "blocks": [{"chambers": [0], "repetitions": 1}]},
                    }
                ]
            },
            "conditions[0].plan",
        ),
        ({"conditions": [{"name": "A b", "plan": "paper-dataset2"}]}, "conditions[0].name"),
        (
            {
                "conditions": [
                    {"name": "a", "plan": "paper-dataset2"},
                    {"name": "a", "plan": "paper-dataset3"},
                ]
            },
            "the name 'a' is used by more than one condition",
        ),
        (
            {"conditions": [{"name": "a", "plan": "paper-dataset2", "split": "train"}]},
            "conditions[0].split",
        ),
    ],
)
def test_a_bad_suite_is_refused_naming_the_field_and_writes_nothing(tmp_path, change, field):
    import yaml

    data = yaml.safe_load(TINY) | change
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(data))
    out = tmp_path / "out"
    code, _, err = cli_output(["benchmark", str(path), "--out", str(out), "--workers", "1"])
    assert code == 2, err
    assert field in err
    assert err.count("\n") == 1 and err.startswith("error: ")
    assert not out.exists()


def test_every_mistake_is_named_at_once():
    with pytest.raises(InvalidInput) as err:
        parse_suite({"name": "x", "seeds": "a", "conditions": [{"plan": 3}]})
    text = str(err.value)
    assert "seeds:" in text and "conditions[0].name: missing" in text
    assert "conditions[0].plan" in text and "mistakes" in text


def test_a_folder_that_holds_something_else_is_refused(tmp_path):
    (tmp_path / "out").mkdir()
    (tmp_path / "out" / "notes.txt").write_text("mine")
    suite = tmp_path / "tiny.yaml"
    suite.write_text(TINY)
    code, _, err = cli_output(
        ["benchmark", str(suite), "--out", str(tmp_path / "out"), "--workers", "1"]
    )
    assert code == 2 and "holds no benchmark" in err
    assert os.listdir(tmp_path / "out") == ["notes.txt"]


def test_a_timing_section_is_checked_before_any_work(tmp_path):
    """The section goes to the sweep-timing study's own settings (a pulse of 1 ms is out
    of its range); a version without the study refuses the section, naming it."""
    import importlib.util

    present = importlib.util.find_spec("punctures.apps.benchmark.timing") is not None
    suite = tmp_path / "t.yaml"
    suite.write_text(TINY + "timing: {pulse_ms: [1]}\n")
    code, _, err = cli_output(["benchmark", str(suite), "--out", str(tmp_path / "o")])
    assert code == 2
    assert ("timing.pulse_ms" if present else "timing: the sweep-timing study") in err
    assert not (tmp_path / "o").exists()


def test_a_models_folder_is_named_by_the_configuration_not_the_seed():
    from dataclasses import replace

    from punctures.apps.benchmark.run import config_digest
    from punctures.pipeline.training import TrainConfig

    base = TrainConfig()
    assert config_digest(base) == config_digest(replace(base, seed=7))
    assert config_digest(base) != config_digest(replace(base, folds=2))
