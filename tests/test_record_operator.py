"""On a rig that needs an operator, the recorder prompts before each block and waits."""

from __future__ import annotations

import pytest
from recorder_helpers import write_plan

from punctures.errors import InvalidInput
from punctures.recorder import runner
from punctures.recorder.plans import load_plan
from punctures.recorder.session_reader import read_session
from punctures.recorder.sim import SimulatedRig


class OperatorRig(SimulatedRig):
    """The simulator, but behaving like hardware: a person sets each condition."""

    needs_operator = True


@pytest.fixture
def operator_rig(monkeypatch):
    monkeypatch.setattr(
        runner,
        "open_rig",
        lambda spec, *, seed, first_episode, last_end_ns=None, realtime=False: OperatorRig(
            seed=seed, first_episode=first_episode
        ),
    )


def test_each_block_prompts_once_before_its_episodes(tmp_path, operator_rig):
    plan = load_plan(str(write_plan(tmp_path)))
    prompts: list[str] = []
    result = runner.record_campaign(plan, tmp_path / "c", confirm=prompts.append)
    assert [p.split(": ", 1)[1] for p in prompts] == [b.prompt for b in plan.blocks]
    assert all(f"'{b.name}'" in p for b, p in zip(plan.blocks, prompts, strict=True))
    episodes = read_session(tmp_path / "c" / "session-0001.mcap").episodes
    assert result.complete and result.recorded == plan.count == sum(e.complete for e in episodes)


def test_closed_input_stops_cleanly_and_resume_continues(tmp_path, operator_rig):
    plan = load_plan(str(write_plan(tmp_path)))
    answers = iter([None])

    def confirm(text: str) -> None:
        if next(answers, "eof") == "eof":
            raise EOFError

    with pytest.raises(InvalidInput, match="operator"):
        runner.record_campaign(plan, tmp_path / "c", confirm=confirm)
    first = [e for e in read_session(tmp_path / "c" / "session-0001.mcap").episodes if e.complete]
    assert len(first) == plan.blocks[0].count  # the first block was recorded, then it stopped
    result = runner.record_campaign(plan, tmp_path / "c", resume=True, confirm=lambda text: None)
    assert result.complete and result.done_before + result.recorded == plan.count
