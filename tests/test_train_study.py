"""`punctures train --configs FILE --seeds ...`: a study of training configurations and
seeds on the execution layer. The same models folders, byte for byte, in this process and
on a local cluster of two workers; bad input stops it before anything is written."""

from __future__ import annotations

import pytest
from cluster_helpers import EPOCH, SWEEP_PLAN, SWEEP_RECIPE, tree_bytes
from recorder_helpers import build_args, cli_output, write_plan

from punctures.pipeline.model_store import load_models

# small and quick: the detectors whose files (skops archives, safetensors) carry the most
# that could differ between processes; `python -m bench cluster` trains the paper's
# configuration (the autoencoder too) on one and two workers and compares the bytes
CONFIGS = """\
configs:
  svm:
    detectors: [ocsvm, response-ratio]
    selections: [ttest]
    folds: 2
  forest-ten:
    detectors: [iforest]
    selections: [working-only]
    n_features: 10
    folds: 2
"""


@pytest.fixture(scope="module")
def catalog(tmp_path_factory):
    """sweepset@1.0.0: SWEEP_PLAN's campaigns of seeds 0-3 (42 working train episodes)."""
    tmp = tmp_path_factory.mktemp("train-study")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("SOURCE_DATE_EPOCH", EPOCH)
        plan = write_plan(tmp, SWEEP_PLAN)
        recipe = write_plan(tmp, SWEEP_RECIPE, "recipe.yaml")
        sweep = tmp / "sweep"
        code, _, err = cli_output(
            ["sweep", str(plan), "--seeds", "0-3", "--out", str(sweep), "--workers", "1"]
        )
        assert code == 0, err
        path = tmp / "cat" / "catalog.yaml"
        code, _, err = cli_output(build_args(recipe, sweep, path))
        assert code == 0, err
    return path


def _train(catalog, out, *extra: str) -> tuple[int, str, str]:
    return cli_output(
        ["train", "sweepset@1.0.0", "--catalog", str(catalog), "--out", str(out), *extra]
    )


def test_a_study_on_two_workers_equals_the_study_in_one_process(tmp_path, catalog):
    configs = write_plan(tmp_path, CONFIGS, "configs.yaml")
    one, two = tmp_path / "one", tmp_path / "two"
    code, out, err = _train(
        catalog, one, "--configs", str(configs), "--seeds", "1", "--workers", "1"
    )
    assert code == 0, err
    assert "2 of 2 trainings complete" in out
    code, out, err = _train(
        catalog, two, "--configs", str(configs), "--seeds", "1", "--workers", "2", "--json"
    )
    assert code == 0, err
    assert '"complete": 2' in out and '"workers": 2' in out
    assert "local Dask cluster: 2 workers" in err
    names = ["forest-ten-seed0001", "svm-seed0001"]
    assert sorted(p.name for p in one.iterdir()) == names  # no .partial left
    assert tree_bytes(one) == tree_bytes(two)
    svm, forest = load_models(one / "svm-seed0001"), load_models(one / "forest-ten-seed0001")
    assert [d.key for d in svm.detectors] == ["ocsvm/ttest", "response-ratio"]
    assert svm.config.seed == 1 and svm.config.folds == 2
    assert [d.key for d in forest.detectors] == ["iforest/working-only"]
    assert forest.detectors[0].selection is not None
    assert len(forest.detectors[0].selection.names) == 10 and forest.config.seed == 1
    assert forest.detectors[0].detector.get_params()["random_state"] == 1


def test_the_seed_comes_from_the_seeds_option(tmp_path, catalog):
    out = tmp_path / "study"
    configs = write_plan(
        tmp_path, "configs:\n  default: {detectors: [response-ratio], folds: 2}\n", "c.yaml"
    )
    code, _, err = _train(catalog, out, "--seeds", "3", "--configs", str(configs), "--workers", "1")
    assert code == 0, err
    assert load_models(out / "default-seed0003").config.seed == 3


BAD_CONFIGS = [
    ("configs:\n  a: {n_feature: 10}\n", ["configs.a.n_feature", "unknown field"]),
    ("configs:\n  a: {seed: 3}\n", ["configs.a.seed", "--seeds"]),
    ("configs:\n  a: {detectors: [svm]}\n", ["svm"]),
    ("configs:\n  a: {folds: 1}\n", ["folds"]),
    ("configs:\n  a: {quantile: 1.5}\n", ["quantile"]),
    ("configs:\n  a: {deployable: false}\n", ["configs.a.deployable", "deployable threshold"]),
    ("configs:\n  a: {preparation: {cutoff: 3}}\n", ["configs.a.preparation.cutoff"]),
    ("configs:\n  A/b: {}\n", ["'A/b'", "configuration name"]),
    ("a: {}\n", ["configs:"]),
]


@pytest.mark.parametrize(("text", "words"), BAD_CONFIGS)
def test_bad_configurations_write_nothing(tmp_path, catalog, text, words):
    configs = write_plan(tmp_path, text, "configs.yaml")
    out = tmp_path / "never"
    code, _, err = _train(catalog, out, "--configs", str(configs), "--workers", "1")
    lines = err.strip().splitlines()
    assert code == 2 and len(lines) == 1 and lines[0].startswith("error: "), err
    for w in words:
        assert w in lines[0], (w, lines[0])
    assert not out.exists()


@pytest.mark.parametrize(
    ("args", "words"),
    [
        (["--workers", "2"], ["--workers", "--seeds or --configs"]),
        (["--seeds", "0-1", "--workers", "0"], ["--workers", "give 1 or more"]),
        (["--seeds", "1,1"], ["--seeds", "twice"]),
    ],
)
def test_bad_options_write_nothing(tmp_path, catalog, args, words):
    out = tmp_path / "never"
    code, _, err = _train(catalog, out, *args)
    lines = err.strip().splitlines()
    assert code == 2 and len(lines) == 1, err
    for w in words:
        assert w in lines[0], (w, lines[0])
    assert not out.exists()


def test_an_unknown_dataset_stops_the_study_before_anything_is_written(tmp_path, catalog):
    out = tmp_path / "never"
    code, _, err = cli_output(
        ["train", "nosuch@1.0.0", "--catalog", str(catalog), "--out", str(out), "--seeds", "0-1"]
    )
    assert code == 2 and "nosuch" in err and len(err.strip().splitlines()) == 1, err
    assert not out.exists()
