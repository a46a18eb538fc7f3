"""Failure recovery (paper, section IV-C, Fig. 7): keep the tip force with the intact chambers.

The tip force f is the controlled variable. In normal operation every chamber is held
at P0 (the rig's nominal pressure) and f = f_ref. When |f - f_ref| > eps_th the
controller waits `delay_s` (the paper's short delay, so the transient of the failure
itself does not trigger a wrong diagnosis), runs the chamber sweep (`diagnosis`),
excludes every chamber whose severity is at or above the limit (0.3) and raises the
remaining chambers' pressure equally, P = P0 + u, with a PI loop on the force error,

    u = kp e + ki integral(e dt),  e = f_ref - f,  clamped to [-P0, p_limit - margin - P0]

(anti-windup: the integral stops while u is clamped). Recovered: |f - f_ref| within
`tolerance_n` for `settle_s`. Unreachable: u at the pressure limit with f still below
f_ref - tolerance for `saturation_s`; the controller says so and holds that state, the
largest force the limit allows (the best safe state). The pressure limit is never
exceeded: targets are clamped before they reach the rig, and the rig's regulator
overshoots a target by less than its exhaust band.

The rig does the fast part (its firmware regulates each chamber's pressure at 1 kHz,
`Rig.hold`); this host loop runs at `period_s` on the mean force of the last
`force_window_s`. What it sees and does is noted as events with a kind (`EventKind`), on
the rig clock (`Rig.now_ns`). What a run writes: `recovery_outputs`.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from punctures.apps.diagnosis import (
    DEFAULT_DETECTOR,
    SEVERITY_LIMIT,
    Diagnosis,
    check_compatible,
    diagnose,
    sweep_plan,
)
from punctures.errors import InvalidInput
from punctures.pipeline.model_store import ModelSet
from punctures.recorder.conditions import Condition
from punctures.recorder.hold import EventKind, HoldStream, RunEvent
from punctures.recorder.plans import PlannedEpisode
from punctures.recorder.rig import Rig, RigDescription
from punctures.recorder.streams import EpisodeStream
from punctures.validate import check_range, from_mapping


@dataclass(frozen=True)
class RecoveryConfig:
    """The controller's parameters (docs/recovery.md). The paper gives the severity limit
    (0.3) and the structure; every other value is ours, chosen on the simulated rig."""

    f_ref_n: float | None = None  # None: the tip force measured at P0 before any failure
    eps_th_n: float = 0.008  # trigger: ~4x the load cell's 2 mN noise, ~17 % of f_ref
    delay_s: float = 0.5  # settling delay before the sweep (paper: "a short delay")
    severity_limit: float = SEVERITY_LIMIT  # paper IV-C
    pressure_limit_kpa: float = 40.0  # below the 44 kPa the valves still fill (0.8 x stall)
    limit_margin_kpa: float = 2.0  # targets stay this far below it: regulator overshoot, noise
    kp_kpa_per_n: float = 60.0  # PI on the force error: the plant gain is ~0.004-0.007
    ki_kpa_per_n_s: float = 250.0  # N/kPa, so ki gives a ~1 s closed-loop time constant
    period_s: float = 0.02  # host loop, 50 Hz
    force_window_s: float = 0.1  # mean over the load cell's last ~8 samples
    tolerance_n: float = 0.003  # recovered: within this of f_ref ...
    settle_s: float = 1.0  # ... for this long
    saturation_s: float = 2.0  # at the limit and still short this long: unreachable
    max_recovery_s: float = 30.0  # give up (as unreachable) after this long
    detector: str = DEFAULT_DETECTOR
    severity_source: str = "auto"

    def __post_init__(self) -> None:
        if self.f_ref_n is not None:
            check_range("f_ref_n", self.f_ref_n, 0.0, 50.0, low_inclusive=False, unit="N")
        check_range("eps_th_n", self.eps_th_n, 0.0, 10.0, low_inclusive=False, unit="N")
        check_range("delay_s", self.delay_s, 0.0, 60.0, unit="s")
        check_range("severity_limit", self.severity_limit, 0.0, 1.0)
        check_range("pressure_limit_kpa", self.pressure_limit_kpa, 0.0, 200.0, unit="kPa")
        check_range("limit_margin_kpa", self.limit_margin_kpa, 0.0, 20.0, unit="kPa")
        check_range("kp_kpa_per_n", self.kp_kpa_per_n, 0.0, 1e5)
        check_range("ki_kpa_per_n_s", self.ki_kpa_per_n_s, 0.0, 1e6)
        check_range("period_s", self.period_s, 0.001, 1.0, unit="s")
        check_range("force_window_s", self.force_window_s, 0.0, 5.0, low_inclusive=False)
        check_range("tolerance_n", self.tolerance_n, 0.0, 10.0, low_inclusive=False, unit="N")
        check_range("settle_s", self.settle_s, 0.0, 60.0, unit="s")
        check_range("saturation_s", self.saturation_s, 0.0, 60.0, unit="s")
        check_range("max_recovery_s", self.max_recovery_s, 0.1, 600.0, unit="s")

    @classmethod
    def from_dict(cls, data: Any, where: str = "config") -> RecoveryConfig:
        """From a YAML mapping; unknown fields are refused."""
        return from_mapping(cls, data, where)

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


@dataclass(frozen=True)
class Scenario:
    """A closed-loop experiment on the simulated rig: a failure at a given time."""

    name: str
    punctures: dict[int, float]
    description: str
    failure_s: float = 3.0  # after the start of the run (the rig holds P0 from 0)
    routine_check_s: float | None = None  # a diagnosis at this time even without a trigger
    hold_after_s: float = 3.0  # keep holding after recovery (or the verdict), for the plot
    end_s: float = 12.0  # without a trigger or check, the run ends here


SCENARIOS: dict[str, Scenario] = {
    s.name: s
    for s in (
        Scenario("severe", {3: 2.0}, "one severe puncture: chamber 3, 2.00 mm (alpha ~1)"),
        Scenario(
            "two-punctures",
            {4: 2.0, 6: 1.06},
            "the paper's case: chambers 4 (2.00 mm) and 6 (1.06 mm, alpha ~0.66)",
        ),
        Scenario(
            "minor",
            {2: 0.51},
            "a minor puncture: chamber 2, 0.51 mm, the smallest the paper tried (alpha ~0); "
            "the regulator holds its pressure, the force barely moves, so a routine diagnosis "
            "at 6 s finds and keeps it",
            routine_check_s=6.0,
        ),
        Scenario(
            "unrecoverable",
            {1: 2.0, 2: 2.0, 3: 1.3},
            "too many failures: chambers 1, 2 (2.00 mm) and 3 (1.30 mm), the three nearest "
            "the base, carry most of the bending",
        ),
    )
}


def get_scenario(name: str) -> Scenario:
    if name not in SCENARIOS:
        raise InvalidInput(
            "--scenario", f"unknown scenario {name!r}; known: {', '.join(SCENARIOS)}"
        )
    return SCENARIOS[name]


@dataclass
class Timeline:
    """Everything the run saw, for the plot, the MCAP file and the summary. Times in
    seconds are from `clock0_ns`, the rig clock when the controller started."""

    clock0_ns: int = 0
    holds: list[HoldStream] = field(default_factory=list)
    ticks_t_s: list[float] = field(default_factory=list)
    ticks_force_n: list[float] = field(default_factory=list)
    ticks_u_kpa: list[float] = field(default_factory=list)
    events: list[RunEvent] = field(default_factory=list)
    sweeps: list[tuple[float, float]] = field(default_factory=list)  # (start, end) s
    # every sweep's episodes with the labels they are recorded with
    sweep_episodes: list[tuple[PlannedEpisode, EpisodeStream]] = field(default_factory=list)

    def t_s(self, ns: int) -> float:
        """A rig-clock time in seconds from the start of the run."""
        return (ns - self.clock0_ns) * 1e-9


@dataclass
class RecoveryResult:
    scenario: Scenario
    config: RecoveryConfig
    f_ref_n: float
    nominal_kpa: float
    outcome: str  # "recovered", "unreachable", "not-needed"
    diagnosis: Diagnosis | None
    final_force_n: float
    final_targets_kpa: tuple[float | None, ...]
    max_pressure_kpa: float  # the highest pressure measured in any chamber after recovery began
    timeline: Timeline
    rig: RigDescription  # the rig it ran on, for the recording
    settled_at_s: float | None = None
    message: str = ""
    seed: int = 0
    rig_spec: str = "sim"

    def to_dict(self) -> dict[str, Any]:
        return {
            "scenario": self.scenario.name,
            "description": self.scenario.description,
            "punctures": {str(k): v for k, v in self.scenario.punctures.items()},
            "outcome": self.outcome,
            "message": self.message,
            "f_ref_n": self.f_ref_n,
            "final_force_n": self.final_force_n,
            "final_error_n": self.final_force_n - self.f_ref_n,
            "tolerance_n": self.config.tolerance_n,
            "settled_at_s": self.settled_at_s,
            "nominal_kpa": self.nominal_kpa,
            "pressure_limit_kpa": self.config.pressure_limit_kpa,
            "final_targets_kpa": list(self.final_targets_kpa),
            "max_pressure_kpa": self.max_pressure_kpa,
            "events": [
                {"t_s": self.timeline.t_s(e.t_ns), "event": e.text, "kind": e.kind.name.lower()}
                for e in self.timeline.events
            ],
            "diagnosis": self.diagnosis.to_dict() if self.diagnosis else None,
            "config": self.config.to_dict(),
        }


class RecoveryController:
    """The host loop of module docstring, driving a rig that supports `hold`."""

    def __init__(
        self,
        rig: Rig,
        models: ModelSet,
        config: RecoveryConfig,
        *,
        record_dir: Path | None = None,
        seed: int = 0,
        rig_spec: str = "sim",
    ) -> None:
        desc = rig.describe()
        if not desc.has_force:
            raise InvalidInput(
                "--rig", "recovery needs a tip-force sensor and this rig has none (force_rate_hz)"
            )
        if config.pressure_limit_kpa - config.limit_margin_kpa < desc.nominal_pressure_kpa:
            raise InvalidInput(
                "pressure_limit_kpa",
                f"{config.pressure_limit_kpa:g} kPa less the {config.limit_margin_kpa:g} kPa "
                f"margin is below the rig's nominal pressure {desc.nominal_pressure_kpa:g} kPa; "
                "the chambers could not even hold P0",
            )
        check_compatible(models, desc, config.detector)
        self.rig, self.models, self.config = rig, models, config
        self.p0 = desc.nominal_pressure_kpa
        self.record_dir, self.seed, self.rig_spec = record_dir, seed, rig_spec
        self.timeline = Timeline(clock0_ns=rig.now_ns())

    # -- helpers ------------------------------------------------------------------------

    def _t(self, ns: int) -> float:
        return self.timeline.t_s(ns)

    def _hold(self, targets: tuple[float | None, ...], duration_s: float) -> HoldStream:
        safe = tuple(
            None
            if t is None
            else min(t, self.config.pressure_limit_kpa - self.config.limit_margin_kpa)
            for t in targets
        )
        h = self.rig.hold(safe, duration_s)
        self.timeline.holds.append(h)
        return h

    def _force(self) -> float:
        """Mean tip force over the last `force_window_s` of the holds so far."""
        window = round(self.config.force_window_s * 1e9)
        end = self.timeline.holds[-1].end_ns
        vals: list[np.ndarray] = []
        for h in reversed(self.timeline.holds):
            if h.force is None or h.end_ns < end - window:
                break
            vals.append(h.force.newton[h.force.t_ns >= end - window])
        f = np.concatenate(vals) if vals else np.array([])
        return float(f.mean()) if len(f) else float("nan")

    def _tick(self, targets: tuple[float | None, ...], u: float = 0.0) -> float:
        h = self._hold(targets, self.config.period_s)
        f = self._force()
        self.timeline.ticks_t_s.append(self._t(h.end_ns))
        self.timeline.ticks_force_n.append(f)
        self.timeline.ticks_u_kpa.append(u)
        return f

    def _event(self, kind: EventKind, text: str) -> None:
        self.timeline.events.append(RunEvent(self.rig.now_ns(), kind, text))

    # -- the experiment -----------------------------------------------------------------

    def run(self, scenario: Scenario) -> RecoveryResult:
        cfg, rig, p0 = self.config, self.rig, self.p0
        n = rig.describe().n_chambers
        rig.apply_condition(Condition(contact=True))
        nominal = tuple([p0] * n)
        # Normal operation: every chamber at P0; f_ref is what that gives (unless set).
        self._hold(nominal, 1.0)
        f_measured = self._tick(nominal)
        f_ref = cfg.f_ref_n if cfg.f_ref_n is not None else self._mean_force_last(0.5)
        self._event(
            EventKind.NORMAL, f"normal operation at P0 = {p0:g} kPa, f = {f_measured:.4f} N"
        )
        failed = Condition(punctures=scenario.punctures, contact=True)
        broken = trigger_t = None
        while True:
            t = self.timeline.ticks_t_s[-1]
            if broken is None and t >= scenario.failure_s:
                rig.apply_condition(failed)
                broken = t
                self._event(EventKind.FAILURE, f"failure: {_holes(scenario.punctures)}")
            f = self._tick(nominal)
            t = self.timeline.ticks_t_s[-1]
            if abs(f - f_ref) > cfg.eps_th_n:
                trigger_t = t
                self._event(
                    EventKind.TRIGGER,
                    f"|f - f_ref| = {abs(f - f_ref):.4f} N > eps_th: diagnosis in {cfg.delay_s:g} s",
                )
                if cfg.delay_s > 0:
                    self._hold(nominal, cfg.delay_s)
                break
            if scenario.routine_check_s is not None and t >= scenario.routine_check_s:
                self._event(EventKind.ROUTINE_CHECK, "routine diagnosis (force within eps_th)")
                break
            if t >= scenario.end_s:
                return self._result(scenario, f_ref, "not-needed", None, nominal, None)
        diagnosis = self._diagnose(failed)
        keep = [c.chamber for c in diagnosis.chambers if c.decision == "keep"]
        self._event(
            EventKind.DIAGNOSIS,
            f"diagnosis: punctured {list(diagnosis.punctured) or 'none'}, "
            f"excluded {list(diagnosis.excluded) or 'none'}",
        )
        # The sweep ends with the actuator pre-inflated (punctured chambers empty): let
        # the regulator bring the chambers it keeps back to P0 before judging the force.
        after = tuple(p0 if c in keep else None for c in range(1, n + 1))
        self._hold(after, max(cfg.delay_s, 0.5))
        if trigger_t is None and abs(self._tick(after) - f_ref) <= cfg.eps_th_n:
            self._hold(after, scenario.hold_after_s)
            return self._result(
                scenario,
                f_ref,
                "not-needed",
                diagnosis,
                after,
                None,
                "the tip force stayed within eps_th; punctured chambers below the severity "
                "limit keep working at P0",
            )
        return self._recover(scenario, f_ref, diagnosis, keep, n)

    def _mean_force_last(self, seconds: float) -> float:
        return self.timeline.holds[-2].mean_force_n(seconds)

    def _diagnose(self, condition: Condition) -> Diagnosis:
        start = self.rig.now_ns()
        sweep_no = len(self.timeline.sweeps) + 1
        folder = self.record_dir / f"sweep-{sweep_no}" if self.record_dir else None
        result, streams = diagnose(
            self.rig,
            self.models,
            condition=condition,
            detector=self.config.detector,
            severity_source=self.config.severity_source,
            severity_limit=self.config.severity_limit,
            record_to=folder,
            seed=self.seed,
            rig_spec=self.rig_spec,
        )
        end = self.rig.now_ns()
        self.timeline.sweeps.append((self._t(start), self._t(end)))
        # the run's recording holds the sweep's episodes too, numbered on across sweeps
        first = len(self.timeline.sweep_episodes)
        planned = sweep_plan(condition, streams[0].protocol, [s.chamber for s in streams])
        self.timeline.sweep_episodes += [
            (dataclasses.replace(ep, episode_id=first + ep.episode_id), stream)
            for ep, stream in zip(planned.episodes(), streams, strict=True)
        ]
        self.timeline.ticks_t_s.append(self._t(start))  # a gap in the force line
        self.timeline.ticks_force_n.append(float("nan"))
        self.timeline.ticks_u_kpa.append(float("nan"))
        return result

    def _recover(
        self, scenario: Scenario, f_ref: float, diagnosis: Diagnosis, keep: list[int], n: int
    ) -> RecoveryResult:
        cfg, p0 = self.config, self.p0
        u_max = max(cfg.pressure_limit_kpa - cfg.limit_margin_kpa - p0, 0.0)
        u_min = -p0

        def targets(u: float) -> tuple[float | None, ...]:
            return tuple(p0 + u if c in keep else None for c in range(1, n + 1))

        def finish(outcome: str, u: float, settled: float | None, message: str) -> RecoveryResult:
            """Hold the final state for the scenario's last stretch and report it."""
            self._hold(targets(u), scenario.hold_after_s)
            return self._result(scenario, f_ref, outcome, diagnosis, targets(u), settled, message)

        if not keep:
            return finish(
                "unreachable",
                0.0,
                None,
                "every chamber is excluded: no chamber left to restore the force; all vented",
            )
        integral, u = 0.0, 0.0
        start_t = self._t(self.rig.now_ns())
        within = saturated = 0.0
        self._event(
            EventKind.RECOVERY,
            f"recovery: chambers {keep} raised equally, limit {cfg.pressure_limit_kpa:g} kPa",
        )
        while True:
            f = self._tick(targets(u), u)
            t = self.timeline.ticks_t_s[-1]
            e = f_ref - f
            raw = cfg.kp_kpa_per_n * e + cfg.ki_kpa_per_n_s * (integral + e * cfg.period_s)
            if u_min < raw < u_max or (raw >= u_max and e < 0) or (raw <= u_min and e > 0):
                integral += e * cfg.period_s  # anti-windup: no integration into the clamp
            u = float(np.clip(cfg.kp_kpa_per_n * e + cfg.ki_kpa_per_n_s * integral, u_min, u_max))
            within = within + cfg.period_s if abs(e) <= cfg.tolerance_n else 0.0
            # Saturated: the loop asks for the limit or more (the frozen integral keeps the
            # clipped output a hair below u_max, so test the demand, not the output).
            at_limit = raw >= u_max and e > cfg.tolerance_n
            saturated = saturated + cfg.period_s if at_limit else 0.0
            if within >= cfg.settle_s:
                self._event(
                    EventKind.RECOVERED, f"recovered: f = {f:.4f} N at P = {p0 + u:.1f} kPa"
                )
                return finish(
                    "recovered",
                    u,
                    t - cfg.settle_s,
                    f"f_ref reached with chambers {keep} at {p0 + u:.1f} kPa",
                )
            if saturated >= cfg.saturation_s:
                self._event(
                    EventKind.UNREACHABLE,
                    f"unreachable: f = {f:.4f} N at the {cfg.pressure_limit_kpa:g} kPa limit",
                )
                return finish(
                    "unreachable",
                    u_max,
                    None,
                    f"f_ref = {f_ref:.4f} N cannot be reached within {cfg.pressure_limit_kpa:g} kPa "
                    f"with chambers {keep}; holding them at the limit (the largest safe force, "
                    f"{f:.4f} N)",
                )
            if t - start_t >= cfg.max_recovery_s:
                self._event(
                    EventKind.UNSETTLED, f"unsettled: f = {f:.4f} N after {cfg.max_recovery_s:g} s"
                )
                return finish(
                    "unreachable",
                    u,
                    None,
                    f"f_ref = {f_ref:.4f} N not settled within {cfg.max_recovery_s:g} s with "
                    f"chambers {keep} below the {cfg.pressure_limit_kpa:g} kPa limit; holding "
                    f"them at {p0 + u:.1f} kPa ({f:.4f} N)",
                )

    def _result(
        self,
        scenario: Scenario,
        f_ref: float,
        outcome: str,
        diagnosis: Diagnosis | None,
        final: tuple[float | None, ...],
        settled: float | None,
        message: str = "",
    ) -> RecoveryResult:
        holds = self.timeline.holds
        after = [h for h in holds if diagnosis is None or h.start_ns >= diagnosis.end_ns]
        peak = max((float(h.pressure.kpa.max()) for h in after), default=float("nan"))
        return RecoveryResult(
            scenario=scenario,
            config=self.config,
            f_ref_n=f_ref,
            nominal_kpa=self.p0,
            outcome=outcome,
            diagnosis=diagnosis,
            final_force_n=holds[-1].mean_force_n(1.0),
            final_targets_kpa=final,
            max_pressure_kpa=peak,
            timeline=self.timeline,
            rig=self.rig.describe(),
            settled_at_s=settled,
            message=message or outcome,
            seed=self.seed,
            rig_spec=self.rig_spec,
        )


def _holes(punctures: dict[int, float]) -> str:
    return ", ".join(f"chamber {c} {d:.2f} mm" for c, d in punctures.items())
