"""Every session file's facts and manifest come from one place (`SessionFacts`): a
campaign written by `punctures record` and one written in one go (`write_session`) carry
the same metadata and `campaign.yaml` for the same identity."""

from __future__ import annotations

from pathlib import Path

import pytest
from recorder_helpers import write_plan

from punctures.recorder.campaign_dir import MANIFEST, PLAN_FILE, identity_of
from punctures.recorder.campaign_recorder import SessionFacts, write_session
from punctures.recorder.plans import load_plan
from punctures.recorder.rig import EpisodeRequest
from punctures.recorder.rigs import open_rig
from punctures.recorder.runner import record_campaign
from punctures.recorder.session_reader import read_session


def _meta(path: Path) -> dict[str, str]:
    session = read_session(path).session
    session.pop("created_utc", None)
    return session


def test_one_go_session_matches_a_recorded_campaign(tmp_path: Path) -> None:
    plan = load_plan(str(write_plan(tmp_path)))
    record_campaign(plan, tmp_path / "rec", seed=4)
    recorded = tmp_path / "rec" / "session-0001.mcap"

    facts = SessionFacts(identity_of(plan, 4, "sim"), plan.to_yaml())
    out = tmp_path / "one" / "session-0001.mcap"
    out.parent.mkdir()
    episodes = plan.episodes()
    with open_rig("sim", seed=4) as rig:
        requests = [EpisodeRequest(e.protocol, e.chamber, e.condition) for e in episodes]
        streams = list(rig.run_many(requests))
        desc = rig.describe()
    pressure = any(e.protocol.record_pressure for e in episodes)
    contact = any(e.condition.contact for e in episodes)
    with write_session(
        out, facts, desc, with_pressure=pressure, with_force=contact, manifest=True
    ) as writer:
        for ep, stream in zip(episodes, streams, strict=True):
            writer.write_episode(stream, ep)

    assert _meta(out) == _meta(recorded)
    for name in (MANIFEST, PLAN_FILE):
        assert (out.parent / name).read_text() == (recorded.parent / name).read_text()
    assert [e.labels for e in read_session(out).episodes] == [
        e.labels for e in read_session(recorded).episodes
    ]


def test_content_id_names_the_campaign_in_metadata_and_manifest(tmp_path: Path) -> None:
    plan = load_plan(str(write_plan(tmp_path)))
    ident = identity_of(plan, 0, "import:lab")
    facts = SessionFacts(ident, "x: 1\n", name="lab-a", content_id="0123456789abcdef")
    assert facts.info().campaign_id == facts.manifest()["campaign_id"] == "0123456789abcdef"
    assert facts.info().campaign == "lab-a" and facts.manifest()["plan"] == plan.name
    plain = SessionFacts(ident, "x: 1\n")
    assert plain.manifest() == ident.to_dict() and plain.info().campaign_id == ident.campaign_id


def test_an_error_leaves_a_valid_prefix_and_no_manifest(tmp_path: Path) -> None:
    plan = load_plan(str(write_plan(tmp_path)))
    facts = SessionFacts(identity_of(plan, 0, "sim"), plan.to_yaml())
    path = tmp_path / "c" / "session-0001.mcap"
    path.parent.mkdir()
    with open_rig("sim") as rig:
        desc = rig.describe()
    with (
        pytest.raises(RuntimeError, match="stop"),
        write_session(path, facts, desc, with_pressure=False, with_force=False, manifest=True),
    ):
        raise RuntimeError("stop")
    assert read_session(path).episodes == []
    assert sorted(p.name for p in path.parent.iterdir()) == [path.name]
