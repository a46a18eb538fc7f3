"""The recording's message schemas: protobuf messages with a fixed byte layout.

Why protobuf: every MCAP tool (rerun, Foxglove, the `mcap` CLI, mcap-protobuf-support)
decodes it from the schema record alone, and it carries integer counts losslessly (no
Foxglove or ROS 2 message keeps raw MPU-6050 counts with their scale). Why a fixed
layout: the sample messages use only fixed-width fields (`fixed32`, `sfixed32`,
`double`) and one-byte varints (`bool`, small enums), and the recorder always writes
every field, so each message of a channel has the same bytes in the same place. That
lets the writer encode a whole episode with one numpy assignment (over 100,000 IMU
messages per second) and a reader decode a chunk with `np.frombuffer`, while any
protobuf decoder still reads each message normally. A payload whose length differs from
the layout (a third-party writer omitting zero fields, as protobuf allows) is still valid;
fast readers must then fall back to a protobuf decoder
(`payloads.decode_fixed` does, and marks what protobuf cannot decode either).

The episode boundaries are few and variable (labels, lists), so they go through the
protobuf runtime, as do the two messages of closed-loop runs (failure recovery): a hold's
pressure setpoints and the host's events. The `.proto` text equivalent is in
`docs/recording-format.md`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from functools import cache
from typing import Any

import numpy as np
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

from punctures.recorder.hold import EventKind
from punctures.recorder.kinds import N_CHAMBERS, Valve

PACKAGE = "punctures.v1"
PROTO_FILE = "punctures/v1/recording.proto"

_F = descriptor_pb2.FieldDescriptorProto
_TYPES = {
    "fixed32": _F.TYPE_FIXED32,
    "sfixed32": _F.TYPE_SFIXED32,
    "fixed64": _F.TYPE_FIXED64,
    "double": _F.TYPE_DOUBLE,
    "bool": _F.TYPE_BOOL,
    "uint32": _F.TYPE_UINT32,
    "string": _F.TYPE_STRING,
    "enum": _F.TYPE_ENUM,
}
# protobuf wire types and the numpy type of each fixed-width kind
_WIRE = {"fixed32": 5, "sfixed32": 5, "double": 1, "bool": 0, "enum": 0, "packed_fixed32": 2}
_NP = {"fixed32": "<u4", "sfixed32": "<i4", "double": "<f8", "bool": "u1", "enum": "u1"}


@dataclass(frozen=True)
class FixedField:
    """One field of a fixed-layout message; `count` > 1 only for packed `fixed32` lists."""

    number: int
    name: str
    kind: str  # fixed32 | sfixed32 | double | bool | enum | packed_fixed32
    count: int = 1
    enum_type: str = ""


@dataclass(frozen=True)
class FixedLayout:
    """A protobuf message whose encoding is the same bytes every time (see module doc)."""

    name: str  # unqualified message name
    fields: tuple[FixedField, ...]

    @property
    def full_name(self) -> str:
        return f"{PACKAGE}.{self.name}"

    @property
    def dtype(self) -> np.dtype:
        """numpy dtype of one encoded message: tag bytes (`_t<n>`) and values, unaligned."""
        parts: list[tuple[Any, ...]] = []
        for f in self.fields:
            parts.append((f"_t{f.number}", "u1"))
            if f.kind == "packed_fixed32":
                parts.append((f"_n{f.number}", "u1"))
                parts.append((f.name, "<u4", (f.count,)))
            else:
                parts.append((f.name, _NP[f.kind]))
        return np.dtype(parts)

    @property
    def size(self) -> int:
        return self.dtype.itemsize

    def empty(self, n: int) -> np.ndarray:
        """`n` messages with their tag and length bytes set; fill the value fields, then
        `.tobytes()` is n valid protobuf encodings back to back."""
        out = np.zeros(n, dtype=self.dtype)
        for f in self.fields:
            out[f"_t{f.number}"] = (f.number << 3) | _WIRE[f.kind]
            if f.kind == "packed_fixed32":
                out[f"_n{f.number}"] = 4 * f.count
        return out


IMU = FixedLayout(
    "ImuSample",
    (
        FixedField(1, "seq", "fixed32"),
        FixedField(2, "accel_x", "sfixed32"),
        FixedField(3, "accel_y", "sfixed32"),
        FixedField(4, "accel_z", "sfixed32"),
        FixedField(5, "gyro_x", "sfixed32"),
        FixedField(6, "gyro_y", "sfixed32"),
        FixedField(7, "gyro_z", "sfixed32"),
        FixedField(8, "accel_scale", "double"),
        FixedField(9, "gyro_scale", "double"),
    ),
)
VALVE = FixedLayout(
    "ValveEvent",
    (
        FixedField(1, "chamber", "fixed32"),
        FixedField(2, "valve", "enum", enum_type="Valve"),
        FixedField(3, "open", "bool"),
    ),
)


def pressure_layout(n_chambers: int) -> FixedLayout:
    """Pressure of every chamber in one message; the list length is the rig's chamber count."""
    return FixedLayout(
        "PressureSample",
        (
            FixedField(1, "seq", "fixed32"),
            FixedField(2, "counts", "packed_fixed32", count=n_chambers),
            FixedField(3, "scale_kpa", "double"),
            FixedField(4, "offset_counts", "double"),
        ),
    )


FORCE = FixedLayout(
    "ForceSample",
    (
        FixedField(1, "seq", "fixed32"),
        FixedField(2, "counts", "sfixed32"),
        FixedField(3, "scale_n", "double"),
        FixedField(4, "offset_counts", "double"),
    ),
)

# The recording's protobuf `Valve` enum is a `kinds.Valve` code plus one, since a proto3
# enum's zero is "unspecified". This is the one place that knows the offset.
_VALVE_PROTO_OFFSET = 1
VALVE_PROTO: dict[Valve, int] = {v: int(v) + _VALVE_PROTO_OFFSET for v in Valve}
VALVE_ENUM = {"VALVE_UNSPECIFIED": 0, **{f"VALVE_{v.name}": n for v, n in VALVE_PROTO.items()}}
BOUNDARY_ENUM = {"BOUNDARY_UNSPECIFIED": 0, "BOUNDARY_BEGIN": 1, "BOUNDARY_END": 2}
BEGIN = 1
END = 2


def valve_to_proto(codes: np.ndarray) -> np.ndarray:
    """`ValveEvents.valve` codes as the protobuf enum values a recording stores (uint8)."""
    return np.asarray(codes).astype(np.uint8) + _VALVE_PROTO_OFFSET


def valve_from_proto(values: np.ndarray) -> np.ndarray:
    """Stored protobuf enum values as valve codes (uint8). A value that names no valve
    (unspecified 0, or beyond the last) is clipped to the nearest one, INLET or EXHAUST."""
    codes = np.asarray(values).astype(np.int16) - _VALVE_PROTO_OFFSET
    return codes.clip(min(Valve), max(Valve)).astype(np.uint8)


# (number, name, type, repeated) of the EpisodeBoundary message, the labelled boundary.
EPISODE_FIELDS: tuple[tuple[int, str, str, bool], ...] = (
    (1, "boundary", "enum", False),
    (2, "episode_id", "uint32", False),
    (3, "campaign", "string", False),
    (4, "protocol", "string", False),
    (5, "chamber", "uint32", False),
    (6, "state", "string", False),
    (7, "puncture_diameter_mm", "double", False),
    (8, "failed_chambers", "uint32", True),
    (9, "failed_diameters_mm", "double", True),
    (10, "contact", "bool", False),
    (11, "rig_id", "string", False),
    (12, "repetition", "uint32", False),
    (13, "block", "uint32", False),
    (14, "block_name", "string", False),
    (15, "start_ns", "fixed64", False),
    (16, "end_ns", "fixed64", False),
    (17, "protocol_json", "string", False),
    (18, "imu_samples", "uint32", False),
    (19, "pressure_samples", "uint32", False),
    (20, "force_samples", "uint32", False),
    (21, "valve_events", "uint32", False),
    # END only: the rig's own account of the link while the episode was recorded (a
    # serial rig: damaged or lost frames, samples missing by sequence number). Absent
    # (false, "") when nothing went wrong and on the simulated rig.
    (22, "flagged", "bool", False),
    (23, "quality_json", "string", False),
    # The condition applied to the episode (`Condition.to_dict`, ramps at their value):
    # what the simulator's options did, which the fields above cannot say.
    (24, "condition_json", "string", False),
)


# Closed-loop runs (`hold`): one PressureSetpoints per hold, at its start, and the host's
# events. A vented chamber (no target: inlet shut, exhaust open) has `vented` true and
# `target_kpa` 0; both lists run over chambers 1..N.
SETPOINT_FIELDS: tuple[tuple[int, str, str, bool], ...] = (
    (1, "start_ns", "fixed64", False),
    (2, "end_ns", "fixed64", False),
    (3, "target_kpa", "double", True),
    (4, "vented", "bool", True),
)
EVENT_FIELDS: tuple[tuple[int, str, str, bool], ...] = (
    (1, "kind", "enum", False),
    (2, "text", "string", False),
)
EVENT_KIND_ENUM = {
    "EVENT_KIND_UNSPECIFIED": 0,
    **{f"EVENT_KIND_{kind.name}": int(kind) for kind in EventKind},
}


def _add_closed_loop(fd: descriptor_pb2.FileDescriptorProto) -> None:
    """The EventKind enum and the PressureSetpoints and RunEvent messages."""
    enum = fd.enum_type.add(name="EventKind")
    for value_name, number in EVENT_KIND_ENUM.items():
        enum.value.add(name=value_name, number=number)
    for name, fields in (("PressureSetpoints", SETPOINT_FIELDS), ("RunEvent", EVENT_FIELDS)):
        msg = fd.message_type.add(name=name)
        for number, field_name, kind, repeated in fields:
            field = msg.field.add(name=field_name, number=number, type=_TYPES[kind])
            field.label = _F.LABEL_REPEATED if repeated else _F.LABEL_OPTIONAL
            if kind == "enum":
                field.type_name = f".{PACKAGE}.EventKind"


def _file_descriptor(n_chambers: int) -> descriptor_pb2.FileDescriptorProto:
    fd = descriptor_pb2.FileDescriptorProto(name=PROTO_FILE, package=PACKAGE, syntax="proto3")
    for name, values in (("Valve", VALVE_ENUM), ("Boundary", BOUNDARY_ENUM)):
        enum = fd.enum_type.add(name=name)
        for value_name, number in values.items():
            enum.value.add(name=value_name, number=number)
    for layout in (IMU, VALVE, pressure_layout(n_chambers), FORCE):
        msg = fd.message_type.add(name=layout.name)
        for f in layout.fields:
            kind = "fixed32" if f.kind == "packed_fixed32" else f.kind
            field = msg.field.add(name=f.name, number=f.number, type=_TYPES[kind])
            field.label = _F.LABEL_REPEATED if f.kind == "packed_fixed32" else _F.LABEL_OPTIONAL
            if f.enum_type:
                field.type_name = f".{PACKAGE}.{f.enum_type}"
    msg = fd.message_type.add(name="EpisodeBoundary")
    for number, name, kind, repeated in EPISODE_FIELDS:
        field = msg.field.add(name=name, number=number, type=_TYPES[kind])
        field.label = _F.LABEL_REPEATED if repeated else _F.LABEL_OPTIONAL
        if kind == "enum":
            field.type_name = f".{PACKAGE}.Boundary"
    _add_closed_loop(fd)
    return fd


@cache
def schema_data(n_chambers: int = N_CHAMBERS) -> bytes:
    """The MCAP schema record's data: a serialized `FileDescriptorSet` of our one file.

    The pressure list length is not part of a protobuf schema; `n_chambers` is only
    recorded in the channel metadata. It is a parameter here for symmetry with the layout.
    """
    fds = descriptor_pb2.FileDescriptorSet()
    fds.file.append(_file_descriptor(n_chambers))
    return fds.SerializeToString()


@cache
def _message_class(full_name: str) -> Any:
    pool = descriptor_pool.DescriptorPool()
    pool.Add(_file_descriptor(N_CHAMBERS))
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(full_name))


def encode_boundary(**fields: Any) -> bytes:
    """An `EpisodeBoundary` message with the given fields (names of `EPISODE_FIELDS`)."""
    return _message_class(f"{PACKAGE}.EpisodeBoundary")(**fields).SerializeToString()


def decode_boundary(data: bytes) -> dict[str, Any]:
    """An `EpisodeBoundary` as a dict of every field (defaults included)."""
    msg = _message_class(f"{PACKAGE}.EpisodeBoundary")()
    msg.ParseFromString(data)
    out: dict[str, Any] = {}
    for _, name, _, repeated in EPISODE_FIELDS:
        value = getattr(msg, name)
        out[name] = list(value) if repeated else value
    return out


def encode_setpoints(start_ns: int, end_ns: int, targets_kpa: Sequence[float | None]) -> bytes:
    """A `PressureSetpoints` message: one hold's target per chamber (None: vented)."""
    return _message_class(f"{PACKAGE}.PressureSetpoints")(
        start_ns=start_ns,
        end_ns=end_ns,
        target_kpa=[0.0 if t is None else float(t) for t in targets_kpa],
        vented=[t is None for t in targets_kpa],
    ).SerializeToString()


def decode_setpoints(data: bytes) -> dict[str, Any]:
    """A `PressureSetpoints` as a dict, with `targets_kpa` (None where vented) added."""
    out = _decode_fields("PressureSetpoints", SETPOINT_FIELDS, data)
    out["targets_kpa"] = [
        None if vented else t for t, vented in zip(out["target_kpa"], out["vented"], strict=True)
    ]
    return out


def encode_event(kind: EventKind, text: str) -> bytes:
    """A `RunEvent` message."""
    return _message_class(f"{PACKAGE}.RunEvent")(kind=int(kind), text=text).SerializeToString()


def decode_event(data: bytes) -> dict[str, Any]:
    """A `RunEvent` as a dict; `kind` is an `EventKind`."""
    out = _decode_fields("RunEvent", EVENT_FIELDS, data)
    out["kind"] = EventKind(out["kind"])
    return out


def _decode_fields(
    name: str, fields: tuple[tuple[int, str, str, bool], ...], data: bytes
) -> dict[str, Any]:
    msg = _message_class(f"{PACKAGE}.{name}")()
    msg.ParseFromString(data)
    return {
        field_name: list(getattr(msg, field_name)) if repeated else getattr(msg, field_name)
        for _, field_name, _, repeated in fields
    }


def decode_fixed_slow(layout: FixedLayout, data: bytes) -> dict[str, Any]:
    """Decode one fixed-layout message through the protobuf runtime (the fallback path)."""
    msg = _message_class(layout.full_name)()
    msg.ParseFromString(data)
    return {
        f.name: (
            list(getattr(msg, f.name))
            if f.count > 1 or f.kind == "packed_fixed32"
            else getattr(msg, f.name)
        )
        for f in layout.fields
    }
