"""The names the toolkit decides by: the chambers, the valve kinds, the problem kinds.

Why one module: each of these used to be written several times (the chamber count as a
literal 7, the valve as "inlet" text, 0/1 codes and protobuf values, a scan problem as a
sentence that callers searched for words). Code that must decide compares the members
here; text for people is made from them, never parsed back. Only the standard library is
imported, so any layer (the CLI's help, the viewer) can use it at no cost.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum, IntEnum

N_CHAMBERS = 7
"""The paper's actuator (Fig. 2) and the serial rig's firmware have seven chambers: the
default count. An actuator's own count is its rig's (`RigDescription.n_chambers`, the
simulated rig's `mechanics.chambers`), written into every recording; code that handles
recordings follows the recording's count, never this constant."""

MAX_CHAMBERS = 12
"""The most chambers an actuator may have: the simulated rig's physical range
(`mechanics.chambers`, docs/simulator.md section 6). Plans and conditions accept chambers
1 to MAX_CHAMBERS; the rig they run on refuses the ones it does not have."""


def chamber_numbers(n_chambers: int = N_CHAMBERS) -> tuple[int, ...]:
    """Every chamber number of an `n_chambers` actuator, base to tip, as in Fig. 2."""
    return tuple(range(1, n_chambers + 1))


CHAMBERS: tuple[int, ...] = chamber_numbers(N_CHAMBERS)
"""Every chamber number of the paper's seven-chamber actuator, base to tip."""


class Valve(IntEnum):
    """One of a chamber's two solenoid valves (2-way, normally closed).

    The value is the valve code everywhere it is an integer in memory or on the serial
    wire: `streams.ValveEvents.valve` arrays (so they compare with members directly) and
    the firmware's `VALVE_INLET 0u` / `VALVE_EXHAUST 1u` (protocol.h; a test compares
    them). The other encodings are converted at their boundary, in one place each:

    - the recording's protobuf enum `punctures.v1.Valve` (code + 1, since a proto3
      enum's zero means unspecified): `messages.VALVE_PROTO`, `valve_to_proto`,
      `valve_from_proto`;
    - text (the split format's `valve_kind` column, the viewer's entity paths, a CSV
      mapping's keys): `label` and `from_label`.
    """

    INLET = 0
    EXHAUST = 1

    @property
    def label(self) -> str:
        """'inlet' or 'exhaust': the valve as text files and people name it."""
        return self.name.lower()

    @classmethod
    def from_label(cls, text: str) -> Valve:
        """The valve named by `label` text; ValueError for any other text."""
        for v in cls:
            if v.label == text:
                return v
        raise ValueError(f"{text!r} is not a valve; valves are {', '.join(VALVE_LABELS)}")


VALVE_LABELS: tuple[str, ...] = tuple(v.label for v in Valve)
"""('inlet', 'exhaust'), indexed by valve code: `VALVE_LABELS[code]` is its label."""


class ProblemKind(Enum):
    """What is wrong with a recording: found by the MCAP scanner (`mcap_scan`) in the
    file's records, or by a reader in what the messages hold. The kind is for code
    (`recordings check` tells a crash's cut from damage by it); the `ScanProblem` text
    next to it is for people."""

    NOT_MCAP = "not_mcap"  # no MCAP magic at the start
    UNSUPPORTED_VERSION = "unsupported_version"  # an MCAP or recording format version not read
    CUT = "cut"  # every record read is whole, but the summary and footer never came
    TRUNCATED = "truncated"  # the last top-level record runs past the end of the file
    BAD_FOOTER = "bad_footer"  # a footer without the closing magic after it
    MALFORMED_RECORD = "malformed_record"  # a record's fields do not fit its length
    CORRUPT_ATTACHMENT = "corrupt_attachment"  # an attachment fails its CRC
    CORRUPT_CHUNK = "corrupt_chunk"  # a chunk cannot be decompressed or fails its CRC
    CHUNK_RECORD_CUT = "chunk_record_cut"  # a record inside a readable chunk runs past it
    UNDECODABLE_PAYLOAD = "undecodable_payload"  # a message its schema cannot decode
    DUPLICATE_EPISODE = "duplicate_episode"  # one episode id complete more than once


@dataclass(frozen=True)
class ScanProblem:
    """One problem a scan found: its kind, and a sentence saying where and what."""

    kind: ProblemKind
    text: str

    def __str__(self) -> str:
        return self.text
