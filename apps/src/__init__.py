"""Applications built on the learning core: the report, `reproduce`, diagnosis and recovery.

`train` and `evaluate` are the pipeline's two jobs as functions, `write_report` turns an
`Evaluation` into report.md, metrics.json and figures; `punctures.apps.reproduce.reproduce`
runs the paper's whole job on the simulated rig. `diagnose` sweeps a rig's seven chambers
and decides each (`Diagnosis`); `RecoveryController` keeps the tip force with the intact
chambers after a failure (`RecoveryConfig`, `get_scenario`). See docs/recovery.md.

Every name loads its module on first use (`punctures.lazy`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from punctures.lazy import lazy_exports

__all__ = [
    "Diagnosis",
    "Evaluation",
    "RecoveryConfig",
    "RecoveryController",
    "diagnose",
    "evaluate",
    "get_scenario",
    "train",
    "write_report",
]

if TYPE_CHECKING:
    from punctures.apps.diagnosis import Diagnosis, diagnose
    from punctures.apps.recovery import RecoveryConfig, RecoveryController, get_scenario
    from punctures.apps.report import Evaluation, write_report
    from punctures.apps.workflow import evaluate, train
else:
    __getattr__, __dir__ = lazy_exports(
        __name__,
        {
            "diagnosis": ["Diagnosis", "diagnose"],
            "recovery": ["RecoveryConfig", "RecoveryController", "get_scenario"],
            "report": ["Evaluation", "write_report"],
            "workflow": ["evaluate", "train"],
        },
    )
