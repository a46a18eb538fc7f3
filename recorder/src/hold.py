"""What a rig returns when it holds chamber pressures in closed loop (the recovery mode).

An episode (`streams.EpisodeStream`) perturbs one chamber with timed valve pulses, all
others closed. For failure recovery the rig instead *regulates* every chamber to a target
pressure (its firmware switches the inlet and exhaust valves from its pressure sensors)
and the host watches the tip force. `Rig.hold` runs that mode for a while and returns a
`HoldStream`: the pressures, the tip force and every valve switching, on the rig clock.

A host running such a loop notes what it saw and did as `RunEvent`s, each with an
`EventKind`, so a recording of the run (`SessionWriter.write_holds`) and every tool after
it can select events by kind; the text is for people.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import IntEnum
from typing import Any

import numpy as np

from punctures.recorder.streams import ForceSamples, PressureSamples, ValveEvents


@dataclass(frozen=True)
class HoldStream:
    """One closed-loop pressure hold: targets in, sensor data out."""

    start_ns: int
    end_ns: int
    targets_kpa: tuple[float | None, ...]  # per chamber; None: vented, inlet shut
    pressure: PressureSamples  # every chamber, gauge
    force: ForceSamples | None  # tip force on the object (None: no force sensor)
    valves: ValveEvents  # switchings of the regulator, as the rig executed them
    info: dict[str, Any] = field(default_factory=dict)  # regulator settings, for the record

    @property
    def duration_s(self) -> float:
        return (self.end_ns - self.start_ns) * 1e-9

    def mean_force_n(self, last_s: float | None = None) -> float:
        """Mean tip force, over the whole hold or its last `last_s` seconds."""
        if self.force is None or len(self.force) == 0:
            return float("nan")
        t, f = self.force.t_ns, self.force.newton
        if last_s is not None:
            f = f[t >= self.end_ns - round(last_s * 1e9)]
        return float(np.mean(f)) if len(f) else float("nan")


class EventKind(IntEnum):
    """What a host saw or did during a closed-loop run (the failure recovery of paper
    section IV-C). The values are the wire values of the recording's `EventKind` enum
    (`messages`), 0 being protobuf's "unspecified"; never renumber one."""

    NORMAL = 1  # normal operation: every chamber at P0, the reference force measured
    FAILURE = 2  # a failure was applied (the simulated rig) or declared
    TRIGGER = 3  # the tip force left f_ref +- eps_th: a diagnosis follows
    ROUTINE_CHECK = 4  # a diagnosis without a trigger
    DIAGNOSIS = 5  # the sweep's verdict: punctured and excluded chambers
    RECOVERY = 6  # the kept chambers are being raised to restore f_ref
    RECOVERED = 7  # f_ref reached and held
    UNREACHABLE = 8  # f_ref cannot be reached within the pressure limit
    UNSETTLED = 9  # f_ref not settled within the time allowed


@dataclass(frozen=True)
class RunEvent:
    """One event of a closed-loop run, on the rig clock (`Rig.now_ns`)."""

    t_ns: int
    kind: EventKind
    text: str  # for people: what happened, with the numbers
