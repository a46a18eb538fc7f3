"""The sweep-timing study: time to verdict, the front, the rule, and its files."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import pytest

from punctures.apps.benchmark.timing import (
    PAPER_KEY,
    Timing,
    TimingSettings,
    pareto_front,
    recommend,
    result_json,
    run_timing_study,
    summarise,
)
from punctures.apps.benchmark.timing_files import load_scores
from punctures.cluster import Engine
from punctures.errors import InvalidInput
from punctures.recorder.protocols import LOCALISATION


def test_time_to_verdict_of_the_paper_timing_and_shorter_delays() -> None:
    # one 200 ms baseline, then 7 x (20 + 500 + 20 ms perturbation + 500 ms tail)
    assert LOCALISATION.sweep_s(7) == pytest.approx(0.2 + 7 * 1.04)
    assert len(LOCALISATION.sweep_chambers(7)) * LOCALISATION.perturbation_ms == 3780
    slow = Timing(20.0, 200.0, 200.0, 100.0).protocol()
    fast = Timing(20.0, 50.0, 200.0, 100.0).protocol()
    # 150 ms less delay in each of the seven episodes
    assert slow.sweep_s(7) - fast.sweep_s(7) == pytest.approx(7 * 0.150)
    assert fast.sweep_s(7) == pytest.approx(0.1 + 7 * (0.020 + 0.050 + 0.020 + 0.200))


def test_groups_shorten_the_sweep_but_add_localising_a_group() -> None:
    grouped = Timing(20.0, 50.0, 200.0, 100.0, ((1, 4, 7), (2, 5), (3, 6))).protocol()
    per = 0.020 + 0.050 + 0.020 + 0.200
    assert grouped.sweep_chambers(7) == (1, 2, 3)
    assert grouped.screen_s(7) == pytest.approx(0.1 + 3 * per)
    assert grouped.sweep_s(7) == pytest.approx(0.1 + 3 * per + 3 * per)  # largest group: 3
    partial = dataclasses.replace(grouped, groups=((2, 6),))
    assert partial.sweep_chambers(7) == (1, 2, 3, 4, 5, 7)


@pytest.mark.parametrize(
    ("change", "words"),
    [
        ({"pulse_ms": (3.0,)}, ("pulse_ms", "3", "[5, 20]")),
        ({"pulse_ms": (25.0,)}, ("pulse_ms", "25")),
        ({"delay_ms": (40.0,)}, ("delay_ms", "[50, 500]")),
        ({"groups": ((1, 2),)}, ("groups[0]", "neighbours")),
        ({"groups": ((1, 9),)}, ("groups", "9")),
        ({"validation_seeds": (1,), "test_seeds": (1, 2)}, ("seeds", "differ")),
        ({"detector": "autoencoder/ttest"}, ("detector",)),
        ({"fraction": 0.0}, ("fraction",)),
    ],
)
def test_bad_settings_are_refused_in_one_line(change: dict, words: tuple[str, ...]) -> None:
    with pytest.raises(InvalidInput) as err:
        TimingSettings(**change)
    line = str(err.value)
    assert "\n" not in line
    for w in words:
        assert w in line, line


def test_front_and_rule_on_known_points() -> None:
    points = {
        PAPER_KEY: (7.5, 0.99),
        "a": (1.2, 0.985),  # within one point of the paper: the rule's pick
        "b": (0.9, 0.90),  # faster, too inaccurate
        "c": (2.0, 0.985),  # as accurate as a, slower: dominated
        "d": (3.0, 0.995),
    }
    assert pareto_front(points) == {"a", "b", "d"}
    assert recommend(points, TimingSettings()) == "a"
    assert recommend(points, TimingSettings(max_loss=0.0)) == "d"
    assert recommend({PAPER_KEY: (7.5, 0.99), "b": (0.9, 0.5)}, TimingSettings()) is None


SMALL = TimingSettings(
    pulse_ms=(20.0,),
    delay_ms=(100.0,),
    tail_ms=(200.0,),
    groups=((1, 4, 7), (2, 5), (3, 6)),
    validation_seeds=(7,),
    test_seeds=(8,),
    fraction=0.1,
    fraction_23=0.15,
    detectors=("response-ratio",),
)


@pytest.fixture(scope="module")
def small_study(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, object]:
    out = tmp_path_factory.mktemp("study") / "timing"
    return out, run_timing_study(SMALL, out, engine=Engine())


def test_study_json_is_what_its_stored_scores_give(small_study) -> None:
    out, result = small_study
    assert sorted(p.name for p in out.iterdir()) == [
        "episode_scores.csv",
        "timing-front.png",
        "timing.json",
    ]
    rows = load_scores(out / "episode_scores.csv")
    again = summarise(rows, SMALL)
    assert (out / "timing.json").read_text() == result_json(again, SMALL)
    data = json.loads((out / "timing.json").read_text())
    assert [p["timing"] for p in data["points"]] == [
        PAPER_KEY,
        "p20-d100-t200",
        "p20-d100-t200-g147.25.36",
    ]
    assert data["simulated"] is True
    assert data["recommended"] == result.recommended and result.files["result"] == "timing.json"
    # every episode scored once per detector, seed and timing
    keys = {(r["timing"], r["seed"], r["dataset"]) for r in rows}
    assert len(keys) == 3 * 2 * 3
    by = {p["timing"]: p for p in data["points"]}
    assert by[PAPER_KEY]["sweep_s"] == pytest.approx(7.48)
    assert by["p20-d100-t200"]["sweep_s"] == pytest.approx(0.1 + 7 * 0.34)
    for p in data["points"]:
        assert 0.0 <= p["test_accuracy"] <= 1.0
        assert p["on_front"] == (p["timing"] in data["front"])


def test_study_refuses_a_folder_holding_something(tmp_path: Path) -> None:
    (tmp_path / "keep.txt").write_text("x")
    with pytest.raises(InvalidInput, match="not empty"):
        run_timing_study(SMALL, tmp_path, engine=Engine())
    assert [p.name for p in tmp_path.iterdir()] == ["keep.txt"]


def test_response_windows_end_at_the_exhaust_opening_of_a_short_delay() -> None:
    """With a 50 ms delay the inflation window (200 ms by default) would hold the
    deflation; both windows end at the exhaust opening, 70 ms after the inlet's."""
    from punctures.pipeline.episodes import from_streams
    from punctures.pipeline.response import response_ratios
    from punctures.pipeline.signals import Preparation
    from punctures.recorder.conditions import Condition
    from punctures.recorder.rig import EpisodeRequest
    from punctures.recorder.sim import SimulatedRig

    short = Timing(20.0, 50.0, 200.0, 100.0).protocol()
    reqs = [EpisodeRequest(short, c, Condition({c: 1.06} if c == 2 else {})) for c in (1, 2)]
    eps = from_streams(list(SimulatedRig(5).run_many(reqs)))
    prep = Preparation()
    # 200 ms and a whole second give the same windows: both end at the exhaust opening
    capped = response_ratios(eps, prep, window_s=1.0)
    assert response_ratios(eps, prep) == pytest.approx(capped, abs=0)
    assert response_ratios(eps, prep, window_s=0.060) != pytest.approx(capped)
