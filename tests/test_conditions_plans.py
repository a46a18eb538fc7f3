"""The simulator's conditions in plans: validation, per-episode values, labels, real rigs."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import yaml
from recorder_helpers import run_cli, write_plan

from punctures.errors import InvalidInput
from punctures.recorder.conditions import Condition
from punctures.recorder.plans import load_plan, parse_plan
from punctures.recorder.session_reader import read_session

PROTOCOL = "{base: localisation, baseline_ms: 50, delay_ms: 100, tail_ms: 20}"

OPTIONS_PLAN = f"""\
name: options
protocol: {PROTOCOL}
blocks:
  - name: two-adjacent
    condition: {{punctures: {{2: 1.06, 3: 2.0}}}}
    chambers: [2, 3, 4]
    repetitions: 1
  - name: three-apart
    condition: {{punctures: {{1: 0.5, 4: 1.5, 7: 2.0}}, elastomer: ecoflex-00-10}}
    chambers: [1, 4]
    repetitions: 1
  - name: growing
    condition:
      punctures: {{5: 0.5}}
      puncture_growth: {{mm_per_episode: 0.25, max_mm: 1.0}}
      contact: true
      contact_motion: {{shift_mm: 0, end_shift_mm: 1, amplitude_mm: 0.2, frequency_hz: 2}}
      tip_load: {{force_n: 0.02, end_force_n: 0.06}}
      temperature: {{offset_k: 0, end_offset_k: 6}}
      imu_mount: {{offset_mm: 10, rotation_deg: [0, 0, 20]}}
    chambers: [5]
    repetitions: 4
"""


@pytest.fixture(scope="module")
def recorded(tmp_path_factory) -> Path:
    from recorder_helpers import cli_output

    tmp = tmp_path_factory.mktemp("options")
    out = tmp / "campaign"
    code, _, err = cli_output(["record", str(write_plan(tmp, OPTIONS_PLAN)), "--out", str(out)])
    assert code == 0, err
    return out


def test_every_episode_is_labelled_with_the_condition_applied(recorded: Path) -> None:
    s = read_session(recorded / "session-0001.mcap")
    labels = [e.labels for e in s.episodes]
    assert len(labels) == 3 + 2 + 4
    assert [lab["failed_chambers"] for lab in labels[:5]] == [[2, 3]] * 3 + [[1, 4, 7]] * 2
    assert labels[3]["failed_diameters_mm"] == [0.5, 1.5, 2.0]
    assert [lab["state"] for lab in labels[:5]] == [
        "punctured",
        "punctured",
        "working",
        "punctured",
        "punctured",
    ]
    applied = [json.loads(lab["condition_json"]) for lab in labels]
    assert applied[0] == {"punctures": {"2": 1.06, "3": 2.0}, "contact": False}
    assert applied[3]["elastomer"] == "ecoflex-00-10"
    growing = applied[5:]
    assert [c["punctures"]["5"] for c in growing] == [0.5, 0.75, 1.0, 1.0]
    assert [c["temperature"]["offset_k"] for c in growing] == pytest.approx([0, 2, 4, 6])
    assert [c["tip_load"]["force_n"] for c in growing] == pytest.approx(
        [0.02, 0.0333, 0.0467, 0.06], abs=1e-3
    )
    assert [c["contact_motion"]["shift_mm"] for c in growing] == pytest.approx([0, 1 / 3, 2 / 3, 1])
    assert all(
        "puncture_growth" not in c and "end_offset_k" not in c["temperature"] for c in growing
    )
    assert growing[0]["imu_mount"] == {"offset_mm": 10.0, "rotation_deg": [0.0, 0.0, 20.0]}
    assert [lab["puncture_diameter_mm"] for lab in labels[5:]] == [0.5, 0.75, 1.0, 1.0]


def test_the_saved_plan_keeps_the_options_and_reloads_to_the_same_plan(recorded: Path) -> None:
    saved = load_plan(str(recorded / "plan.yaml"))
    again = parse_plan(yaml.safe_load(OPTIONS_PLAN), "again")
    assert saved.sha256() == again.sha256()
    block = yaml.safe_load((recorded / "plan.yaml").read_text())["blocks"][2]["condition"]
    assert block["puncture_growth"] == {"mm_per_episode": 0.25, "max_mm": 1.0}
    assert block["temperature"] == {"offset_k": 0.0, "end_offset_k": 6.0}


def test_a_plain_condition_is_written_as_before_options_existed() -> None:
    assert Condition({3: 1.06}).to_dict() == {"punctures": {3: 1.06}, "contact": False}
    spelled = Condition({3: 1.06}, elastomer="ecoflex-00-50")
    assert spelled == Condition({3: 1.06}) and not spelled.simulator_only
    assert load_plan("paper-dataset3").simulator_only() == []


def _plan_with(condition: str) -> dict:
    return yaml.safe_load(
        f"""
name: bad
blocks:
  - condition: {condition}
    chambers: [3]
    repetitions: 1
"""
    )


@pytest.mark.parametrize(
    ("condition", "field", "says"),
    [
        ("{elastomer: ecoflex-00-20}", "condition.elastomer", "is not one of ecoflex-00-10"),
        (
            "{punctures: {3: 1}, puncture_growth: {mm_per_episode: -0.1, max_mm: 2}}",
            "condition.puncture_growth.mm_per_episode",
            "outside the allowed range (0, 0.5] mm",
        ),
        (
            "{puncture_growth: {mm_per_episode: 0.1, max_mm: 2}}",
            "condition.puncture_growth",
            "no puncture to grow",
        ),
        (
            "{punctures: {3: 1.5}, puncture_growth: {mm_per_episode: 0.1, max_mm: 1}}",
            "condition.puncture_growth.max_mm",
            "below chamber 3's 1.5 mm puncture",
        ),
        (
            "{imu_mount: {rotation_deg: [0, 200, 0]}}",
            "condition.imu_mount.rotation_deg[1]",
            "outside the allowed range [-180, 180] deg",
        ),
        (
            "{imu_mount: {rotation_deg: [0, 20]}}",
            "condition.imu_mount.rotation_deg",
            "expected three angles",
        ),
        ("{imu_mount: {offset_mm: 80}}", "condition.imu_mount.offset_mm", "[0, 50] mm"),
        ("{contact_motion: {shift_mm: 1}}", "condition.contact_motion", "set contact: true"),
        ("{tip_load: {force_n: 2}}", "condition.tip_load.force_n", "a 50 g weight"),
        (
            "{tip_load: {amplitude_n: 0.1, frequency_hz: 0}}",
            "condition.tip_load.frequency_hz",
            "(0, 50]",
        ),
        ("{temperature: {end_offset_k: 40}}", "condition.temperature.end_offset_k", "[-15, 15]"),
        ("{temperature: {drift_k: 4}}", "condition.temperature.drift_k", "unknown field"),
    ],
)
def test_each_mistake_gives_one_clear_error(condition: str, field: str, says: str) -> None:
    with pytest.raises(InvalidInput) as err:
        parse_plan(_plan_with(condition), "bad.yaml")
    message = str(err.value)
    assert f"blocks[0].{field}:" in message and says in message
    assert message.count(";") <= 2  # one mistake, one problem


def test_bad_option_exits_2_and_writes_nothing(tmp_path: Path, capsys) -> None:
    plan = write_plan(tmp_path, yaml.safe_dump(_plan_with("{elastomer: rubber}")))
    out = tmp_path / "out"
    code, _, err = run_cli(["record", str(plan), "--out", str(out)], capsys)
    assert code == 2 and "elastomer" in err and "'rubber' is not one of" in err
    assert not out.exists()


def test_a_real_rig_refuses_the_simulators_options(tmp_path: Path, capsys) -> None:
    plan = write_plan(
        tmp_path, yaml.safe_dump(_plan_with("{elastomer: gelatin, tip_load: {force_n: 0.1}}"))
    )
    out = tmp_path / "out"
    code, _, err = run_cli(
        ["record", str(plan), "--out", str(out), "--rig", "serial:/dev/null"], capsys
    )
    assert code == 2
    assert "blocks[0].condition.elastomer, blocks[0].condition.tip_load" in err
    assert "--rig sim" in err and not out.exists()


def test_a_hold_refuses_the_simulators_options() -> None:
    from punctures.recorder.sim import SimulatedRig

    rig = SimulatedRig(seed=1)
    rig.apply_condition(Condition({3: 1.0}, elastomer="gelatin"))
    with pytest.raises(InvalidInput, match="closed-loop hold simulates punctures and contact only"):
        rig.hold([10.0] * 7, 0.05)


def test_every_condition_shown_in_the_simulator_docs_is_a_valid_block_condition() -> None:
    docs = (Path(__file__).parents[1] / "docs" / "simulator.md").read_text("utf-8")
    section = docs[docs.index("## 12. Conditions") :]
    snippets, current = [], None
    for line in section.splitlines():
        if line.startswith("    condition:"):
            current = [line[4:]]
            snippets.append(current)
        elif current is not None and line.startswith("      "):
            current.append(line[4:])
        else:
            current = None
    assert len(snippets) == 7
    for text in snippets:
        condition = yaml.safe_load("\n".join(text))["condition"]
        plan = parse_plan(
            {
                "name": "docs",
                "blocks": [{"condition": condition, "chambers": [3], "repetitions": 2}],
            }
        )
        parsed = plan.blocks[0].condition
        assert Condition.from_dict(parsed.to_dict()) == parsed  # as plan.yaml writes it


def test_a_fit_leaves_out_episodes_under_the_simulators_options(tmp_path: Path) -> None:
    from recorder_helpers import cli_output

    from punctures.recorder.sim.fit.recordings import read_recordings

    plan = f"""\
name: fit-input
protocol: {PROTOCOL}
blocks:
  - {{name: plain, chambers: [1, 2], repetitions: 4}}
  - {{name: soft, condition: {{elastomer: ecoflex-00-10}}, chambers: [1, 2], repetitions: 2}}
"""
    out = tmp_path / "campaign"
    code, _, err = cli_output(["record", str(write_plan(tmp_path, plan)), "--out", str(out)])
    assert code == 0, err
    recorded = read_recordings([out])
    assert recorded.left_out == 4 and recorded.repetitions() == {1: 4, 2: 4}
