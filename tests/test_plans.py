"""Campaign plans: built-ins reproduce the paper's counts, order is seeded, mistakes are named."""

from __future__ import annotations

from collections import Counter

import pytest
from recorder_helpers import run_cli, write_plan

from punctures.recorder.campaigns import PAPER_CAMPAIGN
from punctures.recorder.plans import BUILTIN_PLANS, PlanError, load_plan, parse_plan

DATASET_OF_PLAN = {
    "paper-dataset1": "dataset1",
    "paper-dataset2": "dataset2",
    "paper-dataset3": "dataset3",
    "paper-severity": "severity",
}


def _key(protocol, chamber, condition):
    return (protocol.name, chamber, tuple(condition.punctures.items()), condition.contact)


@pytest.mark.parametrize("name", list(DATASET_OF_PLAN))
def test_builtin_plans_have_the_paper_counts(name: str) -> None:
    plan = load_plan(name)
    got = Counter(_key(e.protocol, e.chamber, e.condition) for e in plan.episodes())
    want: Counter = Counter()
    for b in PAPER_CAMPAIGN:
        if b.dataset == DATASET_OF_PLAN[name]:
            want[_key(b.protocol, b.chamber, b.condition)] += b.count
    assert got == want


def test_paper_totals_and_labels() -> None:
    states = {n: Counter(e.state for e in load_plan(n).episodes()) for n in BUILTIN_PLANS}
    assert states["paper-dataset1"] == {"working": 682, "punctured": 706}
    assert states["paper-dataset2"] == {"working": 49, "punctured": 50}
    assert states["paper-dataset3"] == {"working": 53, "punctured": 50}
    assert states["paper-severity"] == {"working": 50, "punctured": 200}
    sev = load_plan("paper-severity").episodes()
    assert Counter(e.diameter_mm for e in sev) == {0.0: 50, 0.51: 50, 1.06: 50, 1.30: 50, 2.00: 50}


def test_interleaved_order_sweeps_chambers_and_numbers_repetitions() -> None:
    eps = load_plan("paper-dataset1").episodes()
    assert [e.chamber for e in eps[:14]] == [1, 2, 3, 4, 5, 6, 7] * 2
    assert [e.repetition for e in eps[:8]] == [1] * 7 + [2]
    assert [e.episode_id for e in eps] == list(range(len(eps)))
    # every (block, chamber) has repetitions 1..n exactly once
    reps: dict = {}
    for e in eps:
        reps.setdefault((e.block, e.chamber), []).append(e.repetition)
    assert all(sorted(r) == list(range(1, len(r) + 1)) for r in reps.values())


def _plan(order: str, seed: int) -> dict:
    return {
        "name": "p",
        "order": order,
        "shuffle_seed": seed,
        "blocks": [{"name": "b", "chambers": [1, 2, 3, 4, 5, 6, 7], "repetitions": 5}],
    }


def test_shuffled_order_is_seeded() -> None:
    a = [e.chamber for e in parse_plan(_plan("shuffled", 1)).episodes()]
    b = [e.chamber for e in parse_plan(_plan("shuffled", 1)).episodes()]
    c = [e.chamber for e in parse_plan(_plan("shuffled", 2)).episodes()]
    seq = [e.chamber for e in parse_plan(_plan("sequential", 1)).episodes()]
    assert a == b and a != c
    assert sorted(a) == sorted(seq) and seq == sorted(seq)


def test_default_prompt_names_the_needle() -> None:
    plan = parse_plan(
        {
            "name": "p",
            "blocks": [{"condition": {"punctures": {3: 1.06}}, "chambers": 3, "repetitions": 1}],
        }
    )
    assert "chamber 3 with the 1.06 mm needle" in plan.blocks[0].prompt


@pytest.mark.parametrize(
    ("change", "named"),
    [
        ({"colour": "red"}, "colour: unknown field"),
        (
            {"blocks": [{"chambers": [1], "repetitions": 1, "reps": 3}]},
            "blocks[0].reps: unknown field",
        ),
        (
            {"blocks": [{"chambers": [1], "repetitions": 0}]},
            "blocks[0].repetitions: 0 episodes is impossible",
        ),
        ({"blocks": [{"chambers": [1], "repetitions": -4}]}, "impossible"),
        ({"blocks": [{"chambers": [1], "repetitions": 2.5}]}, "whole number"),
        ({"blocks": [{"chambers": [13], "repetitions": 1}]}, "chamber 13 does not exist"),
        ({"blocks": [{"chambers": [1], "repetitions": {2: 3}}]}, "not in this block's chambers"),
        (
            {
                "blocks": [
                    {"chambers": [1], "repetitions": 1, "condition": {"punctures": {13: 1.0}}}
                ]
            },
            "blocks[0].condition.punctures",
        ),
        ({"order": "random"}, "order: 'random' is not one of"),
        (
            {"blocks": [{"chambers": [1], "repetitions": 1, "protocol": {"delay_msec": 1}}]},
            "delay_msec",
        ),
        ({"blocks": []}, "blocks: expected a list"),
    ],
)
def test_plan_mistakes_are_named(change: dict, named: str) -> None:
    data = {"name": "p", "blocks": [{"chambers": [1], "repetitions": 1}], **change}
    with pytest.raises(PlanError) as err:
        parse_plan(data, "plan.yaml")
    assert named in str(err.value)


def test_every_mistake_is_reported_at_once() -> None:
    data = {
        "name": "p",
        "extra": 1,
        "blocks": [{"chambers": [0], "repetitions": 1}, {"chambers": [2]}],
    }
    with pytest.raises(PlanError) as err:
        parse_plan(data)
    assert len(err.value.problems) == 3
    assert "3 mistakes" in str(err.value)


def test_cli_refuses_a_bad_plan_before_writing(tmp_path, capsys) -> None:
    plan = write_plan(tmp_path, "name: x\nblocks:\n  - chambers: [1, 8]\n    repetitions: 3\n")
    out = tmp_path / "campaign"
    code, _, err = run_cli(["record", str(plan), "--out", str(out)], capsys)
    assert code == 2
    lines = err.strip().splitlines()
    assert (
        len(lines) == 1
        and lines[0].startswith("error: ")
        and "chamber 8 does not exist" in lines[0]
    )
    assert "Traceback" not in err
    assert not out.exists()


def test_cli_unknown_plan_name(tmp_path, capsys) -> None:
    code, _, err = run_cli(["record", "paper-dataset9", "--out", str(tmp_path / "o")], capsys)
    assert code == 2 and "neither a built-in plan" in err


def test_every_chamber_is_accepted_and_messages_name_the_range() -> None:
    from punctures.recorder.kinds import CHAMBERS

    plan = parse_plan({"name": "p", "blocks": [{"chambers": list(CHAMBERS), "repetitions": 1}]})
    assert [e.chamber for e in plan.episodes()] == list(CHAMBERS)
    # the words people read stay those of a seven-chamber actuator
    for block, named in (
        ({"chambers": [], "repetitions": 1}, "expected at least one chamber, 1 to 12"),
        ({"repetitions": 1}, "list the chambers to perturb (1 to 12)"),
        ({"chambers": ["x"], "repetitions": 1}, "'x' is not a chamber number (1 to 12)"),
    ):
        with pytest.raises(PlanError) as err:
            parse_plan({"name": "p", "blocks": [block]})
        assert named in str(err.value)
