"""The online diagnosis (paper, section IV-C): sweep every chamber, decide per chamber.

A sweep pre-inflates the actuator, runs the localisation protocol (20 ms inflation,
500 ms, 20 ms deflation; or another, `protocol`, such as the built-in `fast` chosen by the
sweep-timing study, with models trained on its episodes) on each of its chambers in turn
(1 to 7 on the paper's actuator, as many as the rig has), scores the episodes with one
detector (default `response-ratio`, the best deployable one on the simulator) and, for
every chamber found punctured, scores its severity. Chambers with a severity below the
limit (0.3, the paper's) keep working; the others are excluded from actuation.

Severity. The paper defines severity from pressure, alpha from t0 (time for the chamber
to return to its initial pressure after the inflation pulse), and fits an IMU perceptron
to predict it. The localisation protocol has the same inflation pulse and 500 ms before
deflation as the severity protocol, so when the rig has pressure sensors the sweep
records pressure and alpha is measured directly, on the trained model's own t0 scale
(`SeverityModel.labels`): `severity_source="pressure"`. The IMU perceptron is
`severity_source="imu"`; both are reported. `auto` (default) takes pressure when the rig
has it. Why not the perceptron by default: it is trained on chamber 3 of one rig unit
(the paper's severity set) and, on the simulator, saturates near 1 for other chambers
and other rig units, intact ones included (docs/recovery.md), which would exclude every
minor puncture.

The sweep is recorded like any campaign (`record_sweep`, through the recorder's
`campaign_recorder.record_episodes`): a campaign folder with a plan and one MCAP session,
so `punctures view`, `recordings check` and `datasets build` read it.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from punctures.apps.diagnosis_core import score_episodes
from punctures.errors import InvalidInput
from punctures.pipeline.episodes import from_streams
from punctures.pipeline.kinds import DetectorKind
from punctures.pipeline.model_store import ModelSet
from punctures.recorder.campaign_recorder import record_episodes
from punctures.recorder.conditions import Condition
from punctures.recorder.plans import Plan, parse_plan
from punctures.recorder.protocols import LOCALISATION, Protocol
from punctures.recorder.rig import EpisodeRequest, Rig, RigDescription
from punctures.recorder.streams import EpisodeStream

# plain text, not the enum member: it is written into YAML (the recovery plan attachment)
DEFAULT_DETECTOR: str = DetectorKind.RESPONSE_RATIO.value
SEVERITY_LIMIT = 0.3  # paper IV-C: below it a punctured chamber keeps working
SEVERITY_SOURCES = ("auto", "pressure", "imu")
DEFAULT_IMU_RATE_HZ = 1000.0  # every built-in campaign's rate; models without a record


@dataclass(frozen=True)
class ChamberDiagnosis:
    chamber: int
    punctured: bool
    score: float
    threshold: float
    severity: float | None  # the one the decision used (None when working)
    severity_pressure: float | None
    severity_imu: float | None
    decision: str  # "keep" or "exclude"

    @property
    def state(self) -> str:
        return "punctured" if self.punctured else "working"

    def to_dict(self) -> dict[str, Any]:
        return {"state": self.state, **dataclasses.asdict(self)}


@dataclass(frozen=True)
class Diagnosis:
    """One sweep's verdict on every chamber."""

    chambers: tuple[ChamberDiagnosis, ...]
    detector: str
    severity_source: str
    severity_limit: float
    start_ns: int
    end_ns: int
    perturbation_s: float  # the valve activity of the sweep: 7 x 540 ms
    compute_s: float  # features, detectors, severity for the seven episodes
    protocol: str = LOCALISATION.name
    sweep_s: float = 0.0  # time to verdict (`Protocol.sweep_s`): 7.48 s at the paper's timing

    @property
    def punctured(self) -> tuple[int, ...]:
        return tuple(c.chamber for c in self.chambers if c.punctured)

    @property
    def excluded(self) -> tuple[int, ...]:
        return tuple(c.chamber for c in self.chambers if c.decision == "exclude")

    @property
    def kept_punctured(self) -> tuple[int, ...]:
        return tuple(c.chamber for c in self.chambers if c.punctured and c.decision == "keep")

    def to_dict(self) -> dict[str, Any]:
        return {
            "detector": self.detector,
            "severity_source": self.severity_source,
            "severity_limit": self.severity_limit,
            "punctured": list(self.punctured),
            "excluded": list(self.excluded),
            "start_s": self.start_ns * 1e-9,
            "end_s": self.end_ns * 1e-9,
            "perturbation_s": self.perturbation_s,
            "protocol": self.protocol,
            "sweep_s": self.sweep_s,
            "compute_ms": self.compute_s * 1e3,
            "chambers": [c.to_dict() for c in self.chambers],
        }

    def table(self) -> str:
        """The per-chamber report for people."""
        lines = [f"{'chamber':>7}  {'state':<9} {'score':>8} {'threshold':>9}  severity  decision"]
        for c in self.chambers:
            sev = f"{c.severity:8.2f}" if c.severity is not None else "       -"
            lines.append(
                f"{c.chamber:>7}  {c.state:<9} {c.score:8.3f} {c.threshold:9.3f}  {sev}  {c.decision}"
            )
        lines.append(
            f"protocol {self.protocol} ({self.sweep_s:.2f} s to verdict), "
            f"detector {self.detector}, severity from {self.severity_source}, "
            f"limit {self.severity_limit:g}; excluded: "
            f"{', '.join(map(str, self.excluded)) or 'none'}"
        )
        return "\n".join(lines)


def check_compatible(
    models: ModelSet, rig: RigDescription, detector: str, protocol: Protocol = LOCALISATION
) -> None:
    """Refuse models that were not trained for this rig's data or this protocol's timing
    (a detector trained at 500 ms delay does not transfer to 50 ms): one clear error."""
    rate = float(models.dataset.get("imu_rate_hz", DEFAULT_IMU_RATE_HZ))
    if abs(rate - rig.imu.rate_hz) > 1e-9:
        raise InvalidInput(
            "--models",
            f"trained on IMU data at {rate:g} Hz but the rig records at {rig.imu.rate_hz:g} Hz; "
            "train models on recordings of this rig's configuration",
        )
    models.detector(detector)  # refuses an unknown key, naming the ones there are
    if protocol.groups:
        raise InvalidInput(
            "--protocol",
            f"{protocol.name!r} perturbs groups of chambers at once, which says which group "
            "holds a puncture but not which chamber; diagnose with a protocol without groups",
        )
    # models trained before the protocol was recorded were trained on the localisation set
    trained = models.dataset.get("protocols", [LOCALISATION.name])
    if protocol.name not in trained:
        raise InvalidInput(
            "--protocol",
            f"the models were trained on episodes of protocol {', '.join(map(str, trained))}, "
            f"not {protocol.name!r}; train on recordings made with it (docs/benchmark.md, "
            "Sweep timing)",
        )
    segment_ms = models.config.preparation.tail_s * 1e3
    if segment_ms > protocol.tail_ms + 1e-9:
        raise InvalidInput(
            "--protocol",
            f"tail_ms {protocol.tail_ms:g} ms is shorter than the {segment_ms:g} ms after the "
            "deflation the models' features read; lengthen the tail or retrain",
        )


def sweep_protocol(rig: RigDescription, protocol: Protocol = LOCALISATION) -> Protocol:
    """The sweep's protocol (the localisation protocol unless told); with the pressure
    recorded when the rig can."""
    return dataclasses.replace(protocol, record_pressure=rig.has_pressure)


def run_sweep(
    rig: Rig,
    condition: Condition,
    protocol: Protocol,
    each: Callable[[EpisodeStream], object] | None = None,
) -> list[EpisodeStream]:
    """Pre-inflate, then perturb every chamber of the rig's actuator, base to tip; `each`
    sees every chamber's episode as the rig returns it (progress, a live view)."""
    rig.pre_inflate()
    n = rig.describe().n_chambers
    streams = []
    for stream in rig.run_many([EpisodeRequest(protocol, c, condition) for c in range(1, n + 1)]):
        streams.append(stream)
        if each is not None:
            each(stream)
    return streams


def resolve_source(source: str, models: ModelSet, streams: Sequence[EpisodeStream]) -> str:
    if source not in SEVERITY_SOURCES:
        raise InvalidInput(
            "--severity-source", f"{source!r} is not one of {', '.join(SEVERITY_SOURCES)}"
        )
    has_pressure = all(s.pressure is not None for s in streams)
    if source == "auto":
        source = "pressure" if has_pressure else "imu"
    if source == "pressure" and not has_pressure:
        raise InvalidInput("--severity-source", "pressure needs a rig with pressure sensors")
    if models.severity is None:
        raise InvalidInput(
            "--models", "has no severity model; train with a severity dataset (`--severity`)"
        )
    return source


def diagnose_streams(
    models: ModelSet,
    streams: Sequence[EpisodeStream],
    *,
    detector: str = DEFAULT_DETECTOR,
    severity_source: str = "auto",
    severity_limit: float = SEVERITY_LIMIT,
) -> Diagnosis:
    """Score a sweep's episodes (one per chamber) and decide keep / exclude per chamber."""
    source = resolve_source(severity_source, models, streams)
    start = time.perf_counter()
    episodes = from_streams(streams, name="sweep")
    scores = score_episodes(models, episodes)
    models.detector(detector)  # an unknown key is refused, naming the known ones
    s, thr = scores.scores[detector], scores.thresholds[detector]
    assert models.severity is not None
    imu = scores.severity
    pressure = models.severity.labels(episodes) if episodes.pressure_kpa is not None else None
    compute_s = time.perf_counter() - start
    out = []
    for i, stream in enumerate(streams):
        punctured = bool(s[i] >= thr)
        sev_p = float(pressure[i]) if pressure is not None else None
        sev_i = float(imu[i]) if imu is not None else None
        used = (sev_p if source == "pressure" else sev_i) if punctured else None
        keep = not punctured or (used is not None and used < severity_limit)
        out.append(
            ChamberDiagnosis(
                stream.chamber,
                punctured,
                float(s[i]),
                float(thr),
                used,
                sev_p,
                sev_i,
                "keep" if keep else "exclude",
            )
        )
    return Diagnosis(
        chambers=tuple(out),
        detector=detector,
        severity_source=source,
        severity_limit=severity_limit,
        start_ns=streams[0].start_ns,
        end_ns=streams[-1].end_ns,
        perturbation_s=sum(st.protocol.perturbation_ms for st in streams) * 1e-3,
        compute_s=compute_s,
        protocol=streams[0].protocol.name,
        sweep_s=streams[0].protocol.sweep_s(len(streams)),
    )


def diagnose(
    rig: Rig,
    models: ModelSet,
    *,
    condition: Condition | None = None,
    detector: str = DEFAULT_DETECTOR,
    severity_source: str = "auto",
    severity_limit: float = SEVERITY_LIMIT,
    record_to: Path | None = None,
    seed: int = 0,
    rig_spec: str = "sim",
    protocol: Protocol = LOCALISATION,
    each: Callable[[EpisodeStream], object] | None = None,
) -> tuple[Diagnosis, list[EpisodeStream]]:
    """The whole online diagnosis on a rig; `record_to` writes the sweep as a campaign;
    `each` sees every chamber's episode as it is swept (`run_sweep`)."""
    desc = rig.describe()
    check_compatible(models, desc, detector, protocol)
    condition = condition or Condition()
    streams = run_sweep(rig, condition, sweep_protocol(desc, protocol), each)
    result = diagnose_streams(
        models,
        streams,
        detector=detector,
        severity_source=severity_source,
        severity_limit=severity_limit,
    )
    if record_to is not None:
        record_sweep(record_to, streams, condition, desc, seed=seed, rig_spec=rig_spec)
    return result, streams


def sweep_plan(condition: Condition, protocol: Protocol, chambers: Sequence[int]) -> Plan:
    """The sweep as a campaign plan: one block, `protocol` on each chamber once."""
    return parse_plan(
        {
            "name": "diagnosis-sweep",
            "description": f"Online diagnosis: the {protocol.name} protocol on chambers "
            f"1..{max(chambers)}",
            "protocol": protocol.to_dict(),
            "order": "sequential",
            "blocks": [
                {
                    "name": "sweep",
                    "condition": condition.to_dict(),
                    "chambers": list(chambers),
                    "repetitions": 1,
                    "prompt": "Diagnosis sweep (the actuator as it is)",
                }
            ],
        },
        "diagnosis-sweep",
    )


def record_sweep(
    folder: Path,
    streams: Sequence[EpisodeStream],
    condition: Condition,
    desc: RigDescription,
    *,
    seed: int = 0,
    rig_spec: str = "sim",
) -> Path:
    """Write the sweep as a one-session campaign (plan + MCAP), through the recorder's
    one way of writing a campaign, so it is the folder `punctures record` would write.

    Labels are the condition the rig was given (the simulator's truth; on a real rig,
    what the operator declared), as for any recording.
    """
    plan = sweep_plan(condition, streams[0].protocol, [s.chamber for s in streams])
    return record_episodes(folder, plan, streams, desc, seed=seed, rig_spec=rig_spec)


def severity_values(d: Diagnosis) -> np.ndarray:
    """Per chamber, the severity used (NaN when working), for plots and tests."""
    return np.array([np.nan if c.severity is None else c.severity for c in d.chambers])
