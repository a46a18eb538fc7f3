"""A whole fit: recordings in, a rig profile out (`punctures sim fit`).

Steps: read the intact, free-hanging episodes (`recordings`); fit the rig unit and the
damping to each chamber's mean traces by least squares (`model`, `solver`); estimate the
episode-to-episode variation and the sensor noise from the spread across repetitions
(`spread`); check every value against its physical range; build the profile with its
provenance. Nothing is written here: the caller saves the profile, so a fit that fails
leaves no file behind.
"""

from __future__ import annotations

import dataclasses
import hashlib
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from punctures.recorder.sim.fit.model import (
    Layout,
    Rig,
    Simulator,
    fitted_quantities,
    nominal_spec,
    output_noise_sigma,
    read_quantity,
)
from punctures.recorder.sim.fit.recordings import Recorded, read_recordings
from punctures.recorder.sim.fit.solver import IMU_AXES, FitFailed, Solution, Target, solve
from punctures.recorder.sim.fit.spread import (
    MAX_RELATIVE_ERROR,
    MIN_SHARE,
    Spread,
    estimate_spread,
    set_field,
)
from punctures.recorder.sim.params import SimParams, param_ranges
from punctures.recorder.sim.profiles import Provenance, RigProfile, uncalibrated_profile

# What the fit leaves at the base profile's values, and why (docs/simulator.md).
KEPT = {
    "segment and tip masses": "scaling masses, stiffnesses and moments together leaves every "
    "trace unchanged",
    "how stiffness is shared between segments": "the tip's motion hardly changes with it; one "
    "stiffness for all",
    "chamber volume": "the pressure sees the capacity at the nominal pressure, which the "
    "fitted compliance carries (without pressure the orifices absorb it)",
    "internal channels and lines": "the rig's build (bore, lead, tubing volume): the base "
    "profile's",
    "pump, manifold, valve plunger lag, gas": "seen only through the same flows",
    "IMU sensitivity errors": "they scale a trace as the moment does",
    "IMU drift": "too slow to show in a short session; zero in the fitted unit",
    "rig-to-rig spread (variation.*_cv, valve_delay_std_ms)": "the unit is stated chamber by "
    "chamber instead",
    "contact": "a free-hanging calibration never touches the object",
}
KEPT_WITHOUT_PRESSURE = {
    "inlet orifice, closing delays": "without pressure only their product with the moment "
    "shows, and the IMU sees a pulse's middle (the opening delays absorb the closing ones)",
    "chamber compliance": "without pressure only orifice area over capacity shows: the "
    "orifices absorb it",
    "pre-inflation spread, pressure-sensor noise": "seen only in the pressures",
}


@dataclass(frozen=True)
class FitReport:
    profile: RigProfile
    solution: Solution
    spread: Spread
    recorded: Recorded
    episodes_simulated: int
    imu_noise_floor: np.ndarray  # (6,) the fitted white IMU noise alone in the recorded means


def fit_profile(
    paths: Sequence[str | Path],
    *,
    name: str,
    base: RigProfile | None = None,
    seed: int = 0,
    progress: Callable[[str], None] | None = None,
) -> FitReport:
    """Fit a rig profile to the recordings at `paths` (module docstring); `base` gives
    every value the recordings do not determine (default: the uncalibrated profile)."""
    say = progress or (lambda _: None)
    base = base or uncalibrated_profile()
    rec = read_recordings(paths)
    say(
        f"sim fit: {rec.episodes} episodes of protocol {rec.protocol.name!r} on chambers "
        f"{', '.join(map(str, rec.chambers_recorded))}"
        + (" with pressure" if rec.has_pressure else " (IMU only)")
        + (f"; {rec.left_out} of other conditions left out" if rec.left_out else "")
        + (f"; {rec.incomplete} missing samples left out" if rec.incomplete else "")
    )
    params = dataclasses.replace(
        base.params,
        pneumatics=dataclasses.replace(
            base.params.pneumatics, nominal_pressure_kpa=rec.nominal_pressure_kpa
        ),
    )
    sim = Simulator(
        params,
        rec.protocol,
        rec.imu,
        rec.nominal_pressure_kpa,
        rec.n_chambers,
        rec.chambers_recorded,
        rec.pressure_rate_hz,
    )
    start = Rig(nominal_spec(params, rec.n_chambers), params.mechanics.damping_s)
    layout = Layout(fitted_quantities(rec.has_pressure), rec.chambers_recorded, start)
    solution = solve(layout, sim, Target.of(rec))
    say(
        f"sim fit: traces fitted in {solution.iterations} evaluations, residual RMS "
        f"{solution.residual_rms:.2f} standard errors of the recorded means"
    )
    fitted = set_field(params, "mechanics.damping_s", solution.rig.damping_s)
    spread = estimate_spread(rec, sim, solution.rig, fitted, seed)
    fitted = _with_spread(fitted, spread)
    say(
        f"sim fit: spread of {len(spread.magnitudes)} sources estimated, "
        f"{len(spread.kept)} kept at the base profile's"
    )
    reps = np.array(list(rec.repetitions().values()), dtype=float)
    noise_floor = output_noise_sigma(fitted.imu_noise, rec.imu) * math.sqrt(np.mean(1 / reps))
    profile = RigProfile(
        name=name,
        description=(
            f"Fitted by `punctures sim fit` to {rec.episodes} recorded episodes "
            f"(protocol {rec.protocol.name!r}). Simulated numbers on it are simulator results."
        ),
        params=fitted,
        unit=solution.rig.spec,
        provenance=_provenance(rec, layout, solution, spread, base, seed, noise_floor),
    )
    return FitReport(profile, solution, spread, rec, sim.episodes_simulated, noise_floor)


def _with_spread(params: SimParams, spread: Spread) -> SimParams:
    """`params` with each determined magnitude, checked against its physical range."""
    ranges = param_ranges()
    for key, value in spread.magnitudes.items():
        rng = ranges[key]
        if not rng.contains(value):
            raise FitFailed(
                f"sim fit: the recordings' spread needs {key} = {value:.4g} {rng.unit}, outside "
                f"its physical range [{rng.low:g}, {rng.high:g}]: they show variation the "
                "simulator does not model; nothing written"
            )
        params = set_field(params, key, value)
    return params


def _provenance(
    rec: Recorded,
    layout: Layout,
    solution: Solution,
    spread: Spread,
    base: RigProfile,
    seed: int,
    noise_floor: np.ndarray,
) -> Provenance:
    from punctures import __version__

    fitted_lines = []
    for q in layout.quantities:
        values = read_quantity(solution.rig, q)
        if q.per_chamber and not q.shared:
            values = values[np.array(layout.chambers) - 1]
        elif q.shared:
            values = values[:1]
        fitted_lines.append(f"  {q.label}: {', '.join(f'{v:.4g}' for v in values)}")
    spread_lines = [
        f"  {k}: {v:.4g} +- {spread.standard_error.get(k, 0.0):.2g}"
        for k, v in spread.magnitudes.items()
    ]
    spread_lines += [
        f"  {k}: {v:.4g} not determined (standard error over {MAX_RELATIVE_ERROR:.0%} of "
        f"it, or under {MIN_SHARE:.0%} of every moment at the base's value): the base's "
        "value kept"
        for k, v in spread.undetermined.items()
    ]
    spread_lines += [
        f"  {k}: not estimated (it changes a pulse's air mass as the valves' jitter does): "
        "the base's value kept"
        for k in spread.kept
        if k not in spread.undetermined
    ]
    kept_lines = [f"  {k}: {why}" for k, why in KEPT.items()]
    if not rec.has_pressure:
        kept_lines += [f"  {k}: {why}" for k, why in KEPT_WITHOUT_PRESSURE.items()]
    floor = ", ".join(
        f"{axis} {rms:.3g} (floor {err:.3g})"
        for axis, rms, err in zip(IMU_AXES, solution.imu_rms, solution.imu_floor, strict=True)
    )
    log = "\n".join(
        [
            f"least squares: {solution.iterations} evaluations, objective "
            + " -> ".join(f"{c:.4g}" for c in solution.cost_history),
            f"residual RMS {solution.residual_rms:.3f} standard errors of the recorded means",
            f"IMU mean-trace RMS against the recordings (SI; floor: standard error of the "
            f"recorded mean): {floor}",
            "the IMU's white noise alone in the recorded means (fitted density, low-passed): "
            + ", ".join(f"{a} {v:.3g}" for a, v in zip(IMU_AXES, noise_floor, strict=True)),
            *(
                [f"pressure mean-trace RMS {solution.pressure_rms:.3g} kPa"]
                if solution.pressure_rms is not None
                else []
            ),
            f"spread moments matched to {spread.match:.1%} RMS",
            f"episodes simulated: {solution.episodes_simulated + spread.episodes_simulated}",
            "fitted (chambers " + ", ".join(map(str, layout.chambers)) + "):",
            *fitted_lines,
            "spread and noise (bootstrap standard errors):",
            *spread_lines,
            f"kept at the base profile {base.name!r}:",
            *kept_lines,
        ]
    )
    return Provenance(
        method="sim fit",
        targets={
            "protocol": rec.protocol.name,
            "episodes": rec.episodes,
            "chambers": list(rec.chambers_recorded),
            "repetitions": {str(c): n for c, n in rec.repetitions().items()},
            "pressure": rec.has_pressure,
            "imu_rate_hz": rec.imu.rate_hz,
            "left_out": rec.left_out,
            "incomplete": rec.incomplete,
            "base_profile": base.name,
        },
        seed=seed,
        code_version=__version__,
        recordings=tuple(_sha256(Path(p)) for p in rec.sources),
        log=log,
    )


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()
