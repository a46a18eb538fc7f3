"""The fitted rig profile: the calibrated parameters and how they were found.

Its provenance names the target numbers (the paper's, read from `punctures.apps.paper`),
the seed, the code version, the optimiser, the number of evaluations and the objective
at the start and the end, so the profile can be made again and checked.
"""

from __future__ import annotations

from pathlib import Path

from punctures.apps.calibration.chain import OcsvmSetting
from punctures.apps.calibration.fit import OPTIMISER, CalibrationResult, start_profile
from punctures.apps.calibration.targets import get_target
from punctures.apps.report import CALIBRATION_METHOD
from punctures.recorder.sim.profiles import Provenance, RigProfile, save_profile


def summary(result: CalibrationResult) -> str:
    """The provenance's log: optimiser, evaluations, objective, each parameter's move."""
    s, start, best = result.settings, result.start, result.best
    lines = [
        f"target: {s.target} (the paper's published Dataset 1 statistics only)",
        f"optimiser: {OPTIMISER}",
        f"evaluations: {result.evaluations} (budget {s.budget}); stopped: {result.stop_reason}",
        f"objective (sum of squared z-scores): {start.objective:.2f} at the start, "
        f"{best.objective:.2f} at the end (evaluation {best.index})",
        f"campaign fraction: {s.fraction:g}",
        f"campaigns per evaluation: {s.campaigns} (seeds {s.seed} to {s.seed + s.campaigns - 1}; "
        "the error ratio's geometric mean, the other statistics' means)",
        "one-class SVM setting (profiled out, the paper gives none): "
        f"{_setting(start.ocsvm)} at the start, {_setting(best.ocsvm)} at the end",
        f"started from: {_start(result)}",
        "fitted parameters (start -> fitted, physical range):",
    ]
    for p in result.space.parameters:
        r = p.range
        lines.append(
            f"  {p.key}: {start.values[p.key]:.4g} -> {best.values[p.key]:.4g} "
            f"[{r.low:g}, {r.high:g}] {r.unit}".rstrip()
        )
    lines.append("statistics (paper, start, fitted):")
    for t0, t1 in zip(start.terms, best.terms, strict=True):
        lines.append(f"  {t0.name}: {t0.paper:.4g}, {t0.measured:.4g}, {t1.measured:.4g}")
    return "\n".join(lines)


def _setting(value: OcsvmSetting | None) -> str:
    return "none" if value is None else value.describe()


def _start(result: CalibrationResult) -> str:
    profile = start_profile(result.settings)
    if profile is None:
        return "the uncalibrated rig (the defaults of docs/simulator.md section 6)"
    return f"rig profile {profile.name!r} ({result.settings.start}, sha256 {profile.sha256})"


def calibrated_profile(result: CalibrationResult, name: str) -> RigProfile:
    """The fitted parameters as a rig profile named `name`, with their provenance."""
    target = get_target(result.settings.target)
    description = (
        f"The simulated rig with its episode-to-episode variation and its estimated physics "
        f"fitted to the paper's published {target.recipe} statistics (target "
        f"{target.name}); every other parameter is the uncalibrated rig's, and the rig "
        "unit is drawn from the seed. "
        "Results on it are simulator results, not results of a real actuator."
    )
    return RigProfile(
        name=name,
        description=description,
        params=result.params,
        provenance=Provenance(
            method=CALIBRATION_METHOD,
            targets=target.paper_numbers(),
            seed=result.settings.seed,
            code_version=result.code_version,
            log=summary(result),
        ),
    )


def write_profile(result: CalibrationResult, path: Path, name: str) -> RigProfile:
    """Save the calibrated profile at `path` (never over an existing file)."""
    return save_profile(calibrated_profile(result, name), path)
