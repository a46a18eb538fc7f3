"""`punctures sim score`: a rig profile scored on several campaigns, each seed's
statistics, their pool (as `calibrate --campaigns` pools them) and their spread."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from recorder_helpers import cli_output, run_cli

from punctures.apps.calibration.targets import PAPER_DATASET1, Statistic, get_target
from punctures.recorder.sim.profiles import load_profile

# the smallest real chain: a twentieth of the paper's campaign, two seeds, in this process
TINY = ["--fraction", "0.05", "--workers", "1"]
RATIO = next(
    s.name for s in get_target(PAPER_DATASET1).statistics if s.statistic == Statistic.ERROR_RATIO
)


@pytest.fixture(scope="module")
def scored() -> dict:
    code, out, err = cli_output(
        ["sim", "score", "--target", PAPER_DATASET1, "--seeds", "2-3", "--json", *TINY]
    )
    assert code == 0, err
    return json.loads(out)


def test_each_seed_is_its_own_campaign_and_the_pool_is_their_mean(scored):
    assert scored["profile"] == "paper-calibrated"  # the default
    assert scored["sha256"] == load_profile("paper-calibrated").sha256
    first, second = scored["campaigns"]
    assert [first["seed"], second["seed"]] == [2, 3]
    assert first["statistics"] != second["statistics"]  # another rig unit and other episodes
    pool = scored["pooled"]
    ratios = [first["statistics"][RATIO], second["statistics"][RATIO]]
    assert pool["statistics"][RATIO] == pytest.approx(math.sqrt(ratios[0] * ratios[1]))
    accuracy = "autoencoder accuracy"
    assert pool["statistics"][accuracy] == pytest.approx(
        (first["statistics"][accuracy] + second["statistics"][accuracy]) / 2
    )
    assert pool["episodes"] == first["episodes"] + second["episodes"]
    assert pool["objective"] not in (first["objective"], second["objective"])
    assert scored["paper"][accuracy] == pytest.approx(0.9685)


def test_the_spread_is_each_statistics_deviation_across_the_campaigns(scored):
    first, second = (c["statistics"] for c in scored["campaigns"])
    spread = scored["spread"]
    assert spread[RATIO] == pytest.approx(np.std(np.log([first[RATIO], second[RATIO]]), ddof=1))
    name = "iforest accuracy"
    assert spread[name] == pytest.approx(np.std([first[name], second[name]], ddof=1))


def test_the_text_names_the_profile_each_seed_the_pool_and_the_paper(capsys):
    code, out, err = run_cli(
        ["sim", "score", "--target", PAPER_DATASET1, "--seeds", "2", *TINY], capsys
    )
    assert code == 0, err
    sha = load_profile("paper-calibrated").sha256[:12]
    assert f"rig profile 'paper-calibrated' (sha256 {sha})" in out
    assert "seed 2: objective " in out and "autoencoder error ratio 1:" in out
    assert "paper: autoencoder error ratio 1:11.6" in out
    assert "pooled" not in out and "spread" not in out  # one campaign is its own pool
    assert "simulator results" in out


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--target", "paper-dataset2"], "Dataset 1 statistics only"),
        (["--target", PAPER_DATASET1, "--seeds", "x"], "--seeds"),
        (["--target", PAPER_DATASET1, "--seeds", "3-1"], "--seeds"),
        (["--target", PAPER_DATASET1, "--profile", "no-such-rig"], "neither a built-in profile"),
        (["--target", PAPER_DATASET1, "--fraction", "0"], "--fraction"),
        (["--target", PAPER_DATASET1, "--workers", "0"], "--workers"),
    ],
)
def test_bad_input_is_one_line_exit_2(capsys, extra, message):
    code, out, stderr = run_cli(["sim", "score", *extra], capsys)
    assert code == 2 and out == ""
    assert message in stderr and stderr.count("\n") == 1
