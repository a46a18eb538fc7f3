"""5- and 9-chamber campaigns end to end: recorded, checked, built into a dataset, trained
and scored, viewed and diagnosed, each following the recording's own chamber count; a
plan naming a chamber the rig does not have is refused before anything is written."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from recorder_helpers import run_cli, write_plan

from punctures.apps.diagnosis import diagnose
from punctures.cli.main import main
from punctures.datasets.build import build_dataset
from punctures.datasets.recipes import parse_recipe
from punctures.errors import InvalidInput
from punctures.pipeline.data import open_episodes
from punctures.pipeline.episodes import from_streams
from punctures.pipeline.evaluation import evaluate_detectors
from punctures.pipeline.model_store import ModelSet
from punctures.pipeline.severity import SeverityModel
from punctures.pipeline.training import TrainConfig, paper_features, train_detectors
from punctures.recorder.conditions import Condition
from punctures.recorder.protocols import SEVERITY
from punctures.recorder.rig import EpisodeRequest
from punctures.recorder.rigs import open_rig
from punctures.recorder.session_reader import read_session
from punctures.viewer.filters import EpisodeFilter
from punctures.viewer.sources import load_source

CONFIG = TrainConfig(detectors=("response-ratio",), selections=("ttest",), folds=3)


def plan_text(n: int) -> str:
    """Every chamber intact six times, then the base and the tip chamber punctured."""
    chambers = list(range(1, n + 1))
    return f"""\
name: chambers-{n}
protocol: localisation
blocks:
  - name: intact
    condition: {{punctures: {{}}, contact: false}}
    chambers: {chambers}
    repetitions: 6
  - name: base-punctured
    condition: {{punctures: {{1: 1.06}}, contact: false}}
    chambers: [1]
    repetitions: 3
  - name: tip-punctured
    condition: {{punctures: {{{n}: 1.06}}, contact: false}}
    chambers: [{n}]
    repetitions: 3
"""


RECIPE = {
    "name": "actuator",
    "select": {"protocols": ["localisation"], "contact": False},
    "splits": {"ratios": {"train": 0.5, "test": 0.5}, "stratify": ["chamber", "label"]},
}


@pytest.fixture(scope="module")
def campaigns(tmp_path_factory: pytest.TempPathFactory) -> dict[int, Path]:
    """A 5- and a 9-chamber campaign on the calibrated profile's actuator."""
    root = tmp_path_factory.mktemp("chambers")
    out = {}
    for n in (5, 9):
        plan = write_plan(root, plan_text(n), f"plan{n}.yaml")
        folder = root / f"c{n}"
        spec = f"sim:profile=paper-calibrated,chambers={n}"
        try:
            main(["record", str(plan), "--out", str(folder), "--rig", spec, "--seed", "2"])
        except SystemExit as err:
            assert err.code in (0, None)
        out[n] = folder
    return out


@pytest.mark.parametrize("n", [5, 9])
def test_a_campaign_records_and_checks_with_its_chamber_count(campaigns, capsys, n) -> None:
    (session,) = sorted(campaigns[n].glob("*.mcap"))
    read = read_session(session)
    rig = json.loads(read.scan.metadata["punctures.rig"]["description_json"])
    assert rig["n_chambers"] == n and rig["parameters"]["sim"]["mechanics"]["chambers"] == n
    assert rig["parameters"]["profile"]["name"] == "paper-calibrated"
    assert sorted({e.labels["chamber"] for e in read.episodes}) == list(range(1, n + 1))
    assert all(e.complete for e in read.episodes) and len(read.episodes) == 6 * n + 6
    code, out, err = run_cli(["recordings", "check", str(campaigns[n])], capsys)
    assert code == 0, err
    assert f"actuator: {n} chambers" in out and "ok: nothing damaged" in out


@pytest.mark.parametrize("n", [5, 9])
def test_a_campaign_builds_trains_and_scores(campaigns, tmp_path, n) -> None:
    catalog = tmp_path / "catalog.yaml"
    build_dataset(parse_recipe(RECIPE), [campaigns[n]], "1.0.0", catalog, name=f"a{n}")
    train, _ = open_episodes(f"a{n}@1.0.0", catalog, default_split="train")
    test, _ = open_episodes(f"a{n}@1.0.0", catalog, default_split="test")
    assert sorted(set(train.chamber.tolist())) == list(range(1, n + 1))
    assert sorted(set(test.chamber[test.is_punctured].tolist())) == [1, n]
    (trained,) = train_detectors(train, CONFIG)
    (result, *_) = evaluate_detectors([trained], {"test": test}, CONFIG)
    assert len(result.scores) == len(test) and len(test) + len(train) == 6 * n + 6
    assert set(result.summary()["accuracy_per_chamber"]) == set(range(1, n + 1))
    # a puncture is found on the base and on the tip chamber of either actuator
    punctured = result.scores[test.is_punctured]
    assert punctured.min() > result.scores[~test.is_punctured].mean()


def test_the_viewer_follows_the_recording_s_chambers(campaigns) -> None:
    view = load_source(str(campaigns[9]), EpisodeFilter(chambers=(9,)))
    assert {e.chamber for e in view.episodes} == {9}
    with pytest.raises(InvalidInput, match="chambers are 1 to 5"):
        load_source(str(campaigns[5]), EpisodeFilter(chambers=(9,)))


def test_diagnose_sweeps_every_chamber_of_the_rig(campaigns, tmp_path, capsys) -> None:
    catalog = tmp_path / "catalog.yaml"
    build_dataset(parse_recipe(RECIPE), [campaigns[9]], "1.0.0", catalog, name="a9")
    train, _ = open_episodes("a9@1.0.0", catalog, default_split="train")
    rig = open_rig("sim:profile=paper-calibrated,chambers=9", seed=5)
    severity_set = from_streams(
        list(
            rig.run_many(
                [
                    EpisodeRequest(SEVERITY, 8, Condition({8: d}) if d else Condition())
                    for d in (0.0, 0.51, 1.06, 2.0)
                    for _ in range(3)
                ]
            )
        )
    )
    severity = SeverityModel(n_features=10).fit(paper_features(severity_set, CONFIG), severity_set)
    models = ModelSet(CONFIG, train_detectors(train, CONFIG), severity, {"imu_rate_hz": 1000.0})
    result, streams = diagnose(
        rig,
        models,
        condition=Condition({8: 2.0}),
        record_to=tmp_path / "sweep",
        rig_spec="sim:profile=paper-calibrated,chambers=9",
    )
    assert [s.chamber for s in streams] == list(range(1, 10))
    assert [c.chamber for c in result.chambers] == list(range(1, 10))
    # the 2.00 mm hole is found (models trained on 27 working episodes may also flag one
    # intact chamber: the test is the sweep over every chamber, not the detector)
    assert 8 in result.punctured and len(result.punctured) <= 2
    code, out, _ = run_cli(["recordings", "check", str(tmp_path / "sweep")], capsys)
    assert code == 0 and "actuator: 9 chambers" in out


def test_a_plan_naming_a_chamber_the_rig_lacks_is_refused(tmp_path, capsys) -> None:
    plan = write_plan(tmp_path, plan_text(9))
    out = tmp_path / "campaign"
    code, _, err = run_cli(["record", str(plan), "--out", str(out)], capsys)
    lines = err.strip().splitlines()
    assert code == 2 and len(lines) == 1, err
    assert "blocks[0].chambers: chamber 8, 9 does not exist on the rig 'sim'" in lines[0]
    assert "7 chambers (1 to 7)" in lines[0] and "blocks[2].condition: chamber 9" in lines[0]
    assert not out.exists()
    code, _, err = run_cli(
        ["record", str(plan), "--out", str(out), "--rig", "sim:chambers=5"], capsys
    )
    assert code == 2 and "5 chambers (1 to 5)" in err and not out.exists()


def test_resuming_with_another_chamber_count_is_refused(campaigns, tmp_path, capsys) -> None:
    plan = write_plan(tmp_path, plan_text(5))
    out = tmp_path / "c"
    args = ["record", str(plan), "--out", str(out), "--limit", "3"]
    assert run_cli([*args, "--rig", "sim:chambers=5"], capsys)[0] == 0
    code, _, err = run_cli([*args, "--rig", "sim:chambers=6", "--resume"], capsys)
    assert code == 2 and "holds a different campaign" in err


def test_a_dataset_holds_one_actuator_s_pressure(tmp_path, capsys) -> None:
    plan = write_plan(
        tmp_path,
        "name: p\nprotocol: severity\nblocks:\n  - {chambers: [1, 2], repetitions: 2}\n",
    )
    for spec in ("sim", "sim:chambers=9"):
        out = tmp_path / spec.replace(":", "-").replace("=", "")
        assert run_cli(["record", str(plan), "--out", str(out), "--rig", spec], capsys)[0] == 0
    recipe = tmp_path / "r.yaml"
    recipe.write_text("name: mixed\nsplits: {ratios: {test: 1.0}}\n", encoding="utf-8")
    catalog = tmp_path / "catalog.yaml"
    args = ["datasets", "build", str(recipe), "--version", "1.0.0", "--catalog", str(catalog)]
    froms = ["--from", str(tmp_path / "sim"), "--from", str(tmp_path / "sim-chambers9")]
    code, _, err = run_cli([*args, *froms], capsys)
    assert code == 2 and "actuators of 7 and 9 chambers" in err, err
    assert not catalog.exists() or "mixed" not in catalog.read_text()
    code, _, err = run_cli([*args, "--from", str(tmp_path / "sim-chambers9")], capsys)
    assert code == 0, err
