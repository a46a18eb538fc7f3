"""Recording: the rig interface, perturbation protocols, campaign plans and MCAP sessions.

`N_CHAMBERS`, `CHAMBERS`, `Valve` and `ProblemKind` name what the toolkit decides by.
`Rig` is what every rig offers the recorder; two implement it, the simulated rig
(`punctures.recorder.sim`, a seeded physics model) and the serial rig
(`punctures.recorder.serial`, an Arduino Mega 2560 over USB). `open_rig` opens either
from a `--rig` value. A `Protocol` perturbs one chamber; a `Plan` lists a campaign's
episodes; `record_campaign` runs a plan on a rig into a campaign folder of MCAP session
files, through a `CampaignRecorder`, the one way episodes are written (`record_episodes`
keeps episodes a caller ran itself, as the diagnosis sweep does); `read_session` reads a
session back and `check_path` checks a file or campaign. Formats:
docs/recording-format.md.

Every name loads its module on first use (`punctures.lazy`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from punctures.lazy import lazy_exports

__all__ = [
    "CHAMBERS",
    "N_CHAMBERS",
    "CampaignRecorder",
    "CheckReport",
    "Condition",
    "EpisodeRequest",
    "EpisodeStream",
    "ImuConfig",
    "Plan",
    "ProblemKind",
    "Protocol",
    "RecordResult",
    "Rig",
    "RigDescription",
    "SessionRead",
    "Valve",
    "check_path",
    "get_protocol",
    "load_plan",
    "load_protocol",
    "open_rig",
    "read_session",
    "record_campaign",
    "record_episodes",
]

if TYPE_CHECKING:
    from punctures.recorder.campaign_recorder import CampaignRecorder, record_episodes
    from punctures.recorder.check import CheckReport, check_path
    from punctures.recorder.conditions import Condition
    from punctures.recorder.kinds import CHAMBERS, N_CHAMBERS, ProblemKind, Valve
    from punctures.recorder.plans import Plan, load_plan
    from punctures.recorder.protocols import Protocol, get_protocol, load_protocol
    from punctures.recorder.rig import EpisodeRequest, ImuConfig, Rig, RigDescription
    from punctures.recorder.rigs import open_rig
    from punctures.recorder.runner import RecordResult, record_campaign
    from punctures.recorder.session_reader import SessionRead, read_session
    from punctures.recorder.streams import EpisodeStream
else:
    __getattr__, __dir__ = lazy_exports(
        __name__,
        {
            "campaign_recorder": ["CampaignRecorder", "record_episodes"],
            "check": ["CheckReport", "check_path"],
            "conditions": ["Condition"],
            "kinds": ["CHAMBERS", "N_CHAMBERS", "ProblemKind", "Valve"],
            "plans": ["Plan", "load_plan"],
            "protocols": ["Protocol", "get_protocol", "load_protocol"],
            "rig": ["EpisodeRequest", "ImuConfig", "Rig", "RigDescription"],
            "rigs": ["open_rig"],
            "runner": ["RecordResult", "record_campaign"],
            "session_reader": ["SessionRead", "read_session"],
            "streams": ["EpisodeStream"],
        },
    )
