"""Perturbation protocols (paper, section III-C) as plain data.

A protocol is the valve schedule applied to the one chamber under test, all other
chambers holding their pre-inflation pressure:

    baseline | inflate pulse | delay | deflate pulse (x N, spaced) | tail

Durations are milliseconds. The defaults are the paper's: a 20 ms inflation pulse, a
500 ms delay and a 20 ms deflation pulse; the severity protocol ends with four deflation
pulses instead of one. The paper gives no spacing for those four: we start one every
100 ms (20 ms open, 80 ms closed), long enough for the exhaust valve to close fully
(its response is about 5-10 ms) and short enough that the four act as one deflation
cycle on the chamber.

Simultaneous perturbation (beyond the paper): `groups` lists sets of chambers perturbed
together. An episode on a chamber of a group opens every chamber of the group with the
same schedule, at the same times; the episode is still labelled by its chamber under
test. The chambers of a group must not be neighbours (segments k and k + 1 share a
joint's load, so their responses overlap most), and a chamber is in one group at most.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from itertools import pairwise
from typing import Any

from punctures.errors import InvalidInput, excerpt
from punctures.recorder.kinds import Valve
from punctures.validate import check_int, check_range, from_mapping

# Bounds that protect a silicone chamber and keep episodes finite: an inlet valve open
# for a second at pump pressure can burst a chamber, and episodes over a minute long
# are not perturbations any more.
MAX_PULSE_MS = 1000.0
MAX_PHASE_MS = 60_000.0
MAX_DEFLATE_PULSES = 20
MAX_CHAMBER = 255  # valve events store the chamber as one byte; a rig checks its own count


@dataclass(frozen=True)
class ValveCommand:
    """One timed valve opening of the chamber under test, relative to episode start."""

    start_ms: float
    duration_ms: float
    valve: Valve

    def __post_init__(self) -> None:
        # A programming error, not the user's: text ("inlet") would compare unequal to
        # every member and silently become the other valve downstream.
        if not isinstance(self.valve, Valve):
            raise TypeError(f"ValveCommand.valve must be a Valve, got {self.valve!r}")


@dataclass(frozen=True)
class Protocol:
    """A perturbation schedule; every duration is a parameter, the defaults the paper's."""

    name: str = "localisation"
    baseline_ms: float = 200.0
    inflate_ms: float = 20.0
    delay_ms: float = 500.0
    deflate_ms: float = 20.0
    deflate_pulses: int = 1
    deflate_spacing_ms: float = 100.0
    tail_ms: float = 500.0
    record_pressure: bool = False
    groups: tuple[tuple[int, ...], ...] = ()

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise InvalidInput("name", "expected a non-empty protocol name")
        check_range("baseline_ms", self.baseline_ms, 0, MAX_PHASE_MS, unit="ms")
        check_range("inflate_ms", self.inflate_ms, 0, MAX_PULSE_MS, low_inclusive=False, unit="ms")
        check_range("delay_ms", self.delay_ms, 0, MAX_PHASE_MS, unit="ms")
        check_range("deflate_ms", self.deflate_ms, 0, MAX_PULSE_MS, low_inclusive=False, unit="ms")
        check_int("deflate_pulses", self.deflate_pulses, 1, MAX_DEFLATE_PULSES)
        check_range("deflate_spacing_ms", self.deflate_spacing_ms, 0, MAX_PHASE_MS, unit="ms")
        check_range("tail_ms", self.tail_ms, 0, MAX_PHASE_MS, unit="ms")
        if self.deflate_pulses > 1 and self.deflate_spacing_ms <= self.deflate_ms:
            raise InvalidInput(
                "deflate_spacing_ms",
                f"{self.deflate_spacing_ms:g} ms must exceed deflate_ms ({self.deflate_ms:g} ms) "
                "when there is more than one deflation pulse",
            )
        if not isinstance(self.record_pressure, bool):
            raise InvalidInput(
                "record_pressure", f"expected true or false, got {self.record_pressure!r}"
            )
        object.__setattr__(self, "groups", check_groups("groups", self.groups))

    def group_of(self, chamber: int) -> tuple[int, ...]:
        """The chambers an episode on `chamber` perturbs: its group (the chamber under test
        first, then the others in order), or the chamber alone."""
        for group in self.groups:
            if chamber in group:
                return (chamber, *(c for c in group if c != chamber))
        return (chamber,)

    @property
    def commands(self) -> tuple[ValveCommand, ...]:
        """The valve openings of the chamber under test, in time order."""
        inflate = ValveCommand(self.baseline_ms, self.inflate_ms, Valve.INLET)
        first_deflate = self.baseline_ms + self.inflate_ms + self.delay_ms
        deflates = tuple(
            ValveCommand(
                first_deflate + k * self.deflate_spacing_ms, self.deflate_ms, Valve.EXHAUST
            )
            for k in range(self.deflate_pulses)
        )
        return (inflate, *deflates)

    @property
    def perturbation_ms(self) -> float:
        """From the start of the inflation pulse to the end of the last deflation pulse."""
        last = self.commands[-1]
        return last.start_ms + last.duration_ms - self.baseline_ms

    @property
    def duration_ms(self) -> float:
        """Length of one episode: baseline, perturbation and tail."""
        return self.baseline_ms + self.perturbation_ms + self.tail_ms

    def sweep_chambers(self, n_chambers: int) -> tuple[int, ...]:
        """The chamber under test of each episode of a sweep over chambers 1..n: one per
        group (its first chamber), one per chamber outside every group."""
        done: set[int] = set()
        out = []
        for c in range(1, n_chambers + 1):
            if c not in done:
                out.append(c)
                done |= set(self.group_of(c))
        return tuple(out)

    def screen_s(self, n_chambers: int) -> float:
        """A sweep's length (s): one baseline, then its episodes' perturbation and tail
        back to back (the next inflation cannot start before the previous chamber's
        response, which the detectors read, has been recorded)."""
        per = self.perturbation_ms + self.tail_ms
        return (self.baseline_ms + len(self.sweep_chambers(n_chambers)) * per) * 1e-3

    def sweep_s(self, n_chambers: int) -> float:
        """Time to a verdict on every chamber (s). Without groups: the sweep. With groups
        the sweep says which group holds a puncture, not which of its chambers (one IMU at
        the tip sees the sum of the group's bending), so localising one punctured group,
        one episode per chamber of the largest group, is added."""
        largest = max((len(g) for g in self.groups), default=0)
        return self.screen_s(n_chambers) + largest * (self.perturbation_ms + self.tail_ms) * 1e-3

    def to_dict(self) -> dict[str, Any]:
        """Plain values for YAML; `groups` only when there are any, so a protocol without
        them writes what it wrote before groups existed (plans keep their sha256)."""
        out = asdict(self)
        if self.groups:
            out["groups"] = [list(g) for g in self.groups]
        else:
            del out["groups"]
        return out

    @classmethod
    def from_dict(cls, data: Any, where: str = "protocol") -> Protocol:
        """Build from a mapping (a YAML file's content); unknown fields are refused."""
        return from_mapping(cls, data, where)


def check_groups(field: str, value: Any) -> tuple[tuple[int, ...], ...]:
    """Groups as sorted tuples: each a list of chamber numbers, no two neighbours, no
    chamber in two groups (refused with one line naming the offending chambers)."""
    if not isinstance(value, (list, tuple)):
        raise InvalidInput(field, f"expected a list of chamber lists, got {excerpt(value)}")
    seen: set[int] = set()
    out = []
    for i, group in enumerate(value):
        if not isinstance(group, (list, tuple)) or not group:
            raise InvalidInput(
                f"{field}[{i}]", f"expected a non-empty list of chambers, got {excerpt(group)}"
            )
        chambers = sorted(check_int(f"{field}[{i}]", c, 1, MAX_CHAMBER) for c in group)
        for a, b in pairwise(chambers):
            if b - a <= 1:
                raise InvalidInput(
                    f"{field}[{i}]",
                    f"chambers {a} and {b} are {'the same' if a == b else 'neighbours'}; "
                    "a group perturbs non-neighbouring chambers only (e.g. [1, 4, 7])",
                )
        if twice := seen & set(chambers):
            raise InvalidInput(f"{field}[{i}]", f"chamber {min(twice)} is already in another group")
        seen |= set(chambers)
        out.append(tuple(chambers))
    return tuple(out)


LOCALISATION = Protocol()
SEVERITY = Protocol(name="severity", deflate_pulses=4, record_pressure=True)

# The sweep-timing study's pick (docs/benchmark.md, "Sweep timing"): the fastest timing
# of its grid whose validation accuracy was within one point of the paper timing's, on
# the study's default run. 3.18 s to a verdict on seven chambers instead of 7.48 s; its
# held-out accuracy there was 81.7 % against 99.0 % (simulator results), so it does not
# meet the one-point target, and detectors must be trained on its own episodes.
FAST = Protocol(name="fast", baseline_ms=100.0, delay_ms=200.0, tail_ms=200.0)

BUILTIN_PROTOCOLS: dict[str, Protocol] = {p.name: p for p in (LOCALISATION, SEVERITY, FAST)}


def get_protocol(spec: str | dict[str, Any] | Protocol) -> Protocol:
    """A protocol from a built-in name, a mapping, or a protocol (returned as is).

    A mapping may name a built-in in `base:` and override some of its fields.
    """
    if isinstance(spec, Protocol):
        return spec
    if isinstance(spec, str):
        if spec not in BUILTIN_PROTOCOLS:
            raise InvalidInput(
                "protocol", f"unknown protocol {spec!r}; built-ins: {', '.join(BUILTIN_PROTOCOLS)}"
            )
        return BUILTIN_PROTOCOLS[spec]
    if isinstance(spec, dict) and "base" in spec:
        data = dict(spec)
        base = get_protocol(data.pop("base"))
        merged = {**base.to_dict(), **data}
        return Protocol.from_dict(merged)
    return Protocol.from_dict(spec)


def load_protocol(spec: str, overrides: dict[str, Any] | None = None) -> Protocol:
    """A protocol from a built-in name or a YAML file, with optional field overrides.

    This is what the command line's `--protocol NAME|FILE` and `--set FIELD=VALUE` use.
    """
    from pathlib import Path

    from punctures.yamlio import load_yaml

    if spec in BUILTIN_PROTOCOLS:
        base: Protocol = BUILTIN_PROTOCOLS[spec]
    elif spec.endswith((".yaml", ".yml")) or Path(spec).exists():
        base = get_protocol(load_yaml(spec))
    else:
        raise InvalidInput(
            "--protocol",
            f"{spec!r} is neither a built-in ({', '.join(BUILTIN_PROTOCOLS)}) nor a YAML file",
        )
    if not overrides:
        return base
    # Unknown override names are refused by from_dict like unknown fields in a file.
    return Protocol.from_dict({**base.to_dict(), **overrides})
