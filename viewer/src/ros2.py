"""A copy of a session in ROS 2 messages and SI units, for tools that plot those.

Why: `rerun mcap convert` turns the recordings' own protobuf messages into one struct
column per topic, which its viewer lists but does not plot; its MCAP importer maps only
known ROS 2 and Foxglove schemas to plottable archetypes (rerun 0.41: `sensor_msgs/Imu`
and `sensor_msgs/JointState` to `Scalars`, `sensor_msgs/FluidPressure` to
`Measurements`). `punctures recordings ros2 SESSION --out FILE.mcap` writes the same
samples as:

| topic | message | values |
| --- | --- | --- |
| `/imu` | `sensor_msgs/msg/Imu` | `linear_acceleration` m/s^2, `angular_velocity` rad/s (sensor frame); no orientation (`orientation_covariance[0]` = -1) |
| `/pressure/chamber_N` | `sensor_msgs/msg/FluidPressure` | `fluid_pressure` in Pa, gauge (not absolute), variance 0 (unknown) |
| `/tip_force` | `sensor_msgs/msg/JointState` | `effort` [N] of one joint `tip` |
| `/valves` | `sensor_msgs/msg/JointState` | at each switching, `position` of every valve `chamber_N_inlet` / `_exhaust`: 1 open, 0 shut |
| `/episodes` | `punctures.v1.EpisodeBoundary` | the boundaries as recorded (protobuf) |

Each message's `header.stamp` is the rig clock (the sample's time; rerun 0.41 puts it on
its `ros2_timestamp` timeline), its log time the recording's wall-clock log time. The
session's metadata and attachments are copied. Encoding: CDR (little endian), each
message type a fixed template whose value bytes numpy fills for a whole channel at once.
"""

from __future__ import annotations

import json
import struct
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from punctures.errors import InvalidInput
from punctures.recorder import mcap_format as fmt
from punctures.recorder import messages as msg
from punctures.recorder import units
from punctures.recorder.kinds import N_CHAMBERS, Valve
from punctures.recorder.mcap_chunks import ChannelMessages
from punctures.recorder.mcap_writer import (
    McapWriter,
    MessageBatch,
    encode_message,
    encode_messages,
)
from punctures.recorder.payloads import decode_fixed
from punctures.recorder.session_reader import SessionRead, read_session

_RULE = "=" * 80
_TIME = "MSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n"
_HEADER = f"MSG: std_msgs/Header\nbuiltin_interfaces/Time stamp\nstring frame_id\n{_RULE}\n{_TIME}"
_VECTOR = "MSG: geometry_msgs/Vector3\nfloat64 x\nfloat64 y\nfloat64 z\n"
_QUAT = "MSG: geometry_msgs/Quaternion\nfloat64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1\n"
# ROS 2 message definitions as `ros2msg` schema data: the type, then its dependencies
DEFINITIONS = {
    "sensor_msgs/msg/Imu": (
        "std_msgs/Header header\ngeometry_msgs/Quaternion orientation\n"
        "float64[9] orientation_covariance\ngeometry_msgs/Vector3 angular_velocity\n"
        "float64[9] angular_velocity_covariance\ngeometry_msgs/Vector3 linear_acceleration\n"
        f"float64[9] linear_acceleration_covariance\n{_RULE}\n{_HEADER}{_RULE}\n{_QUAT}"
        f"{_RULE}\n{_VECTOR}"
    ),
    "sensor_msgs/msg/FluidPressure": (
        f"std_msgs/Header header\nfloat64 fluid_pressure\nfloat64 variance\n{_RULE}\n{_HEADER}"
    ),
    "sensor_msgs/msg/JointState": (
        "std_msgs/Header header\nstring[] name\nfloat64[] position\nfloat64[] velocity\n"
        f"float64[] effort\n{_RULE}\n{_HEADER}"
    ),
}


@dataclass
class _Cdr:
    """One CDR message written field by field; remembers where the values it will fill go.

    Alignment is counted from the end of the 4-byte encapsulation header, as CDR does."""

    buf: bytearray = field(default_factory=lambda: bytearray(b"\x00\x01\x00\x00"))
    at: dict[str, int] = field(default_factory=dict)

    def _put(self, fmt_: str, value: float | int, name: str = "") -> None:
        size = struct.calcsize(fmt_)
        self.buf += b"\x00" * ((-(len(self.buf) - 4)) % size)
        if name:
            self.at[name] = len(self.buf)
        self.buf += struct.pack(fmt_, value)

    def u4(self, value: int) -> None:
        self._put("<I", value)

    def f8(self, value: float = 0.0, name: str = "") -> None:
        self._put("<d", value, name)

    def string(self, text: str) -> None:
        self.u4(len(text) + 1)
        self.buf += text.encode() + b"\x00"

    def header(self, frame_id: str) -> None:
        self._put("<i", 0, "sec")
        self._put("<I", 0, "nanosec")
        self.string(frame_id)

    def doubles(self, names: list[str]) -> None:
        """A `float64[]` sequence of the given value slots."""
        self.u4(len(names))
        for name in names:
            self.f8(name=name)

    def fill(self, t_ns: np.ndarray, values: dict[str, np.ndarray]) -> np.ndarray:
        """n messages from this template: stamps `t_ns` and `values` per slot, (n, size)."""
        n = len(t_ns)
        rows = np.tile(np.frombuffer(bytes(self.buf), np.uint8), (n, 1))
        sec, nsec = np.divmod(np.asarray(t_ns, np.int64), 1_000_000_000)
        for name, col, dtype in (("sec", sec, "<i4"), ("nanosec", nsec, "<u4")):
            rows[:, self.at[name] : self.at[name] + 4] = _bytes(col, dtype)
        for name, col in values.items():
            rows[:, self.at[name] : self.at[name] + 8] = _bytes(col, "<f8")
        return rows


def _bytes(col: np.ndarray, dtype: str) -> np.ndarray:
    arr = np.ascontiguousarray(np.asarray(col).astype(dtype))
    return arr.view(np.uint8).reshape(len(arr), arr.dtype.itemsize)


def _imu_template() -> _Cdr:
    c = _Cdr()
    c.header("imu")
    for v in (0.0, 0.0, 0.0, 1.0):
        c.f8(v)
    c.f8(-1.0)  # orientation_covariance[0] = -1: no orientation estimate (REP 145)
    for _ in range(8):
        c.f8()
    for kind in ("gyro", "accel"):  # angular_velocity, its covariance, linear_acceleration, ...
        for axis in "xyz":
            c.f8(name=f"{kind}_{axis}")
        for _ in range(9):
            c.f8()  # covariance unknown
    return c


def _joint_template(frame: str, names: list[str], slots: str) -> _Cdr:
    """A JointState of `names` whose `slots` list ("position" or "effort") is filled."""
    c = _Cdr()
    c.header(frame)
    c.u4(len(names))
    for name in names:
        c.string(name)
    for which in ("position", "velocity", "effort"):
        c.doubles(names if which == slots else [])
    return c


def _pressure_template(chamber: int) -> _Cdr:
    c = _Cdr()
    c.header(f"chamber_{chamber}")
    c.f8(name="pressure")
    c.f8(0.0)  # variance 0: unknown
    return c


def _sorted(ch: ChannelMessages | None, layout: msg.FixedLayout) -> tuple[np.ndarray, np.ndarray]:
    """(rig times, decoded rows) of a channel in time order; undecodable rows left out."""
    if ch is None or not len(ch):
        return np.zeros(0, np.int64), layout.empty(0)
    decoded = decode_fixed(ch, layout)
    keep = ~decoded.bad if decoded.n_bad else slice(None)
    t, rows = np.asarray(ch.log_time, np.int64)[keep], decoded.values[keep]
    order = np.argsort(t, kind="stable")
    return t[order], rows[order]


def _valve_states(t: np.ndarray, rows: np.ndarray, n_chambers: int) -> np.ndarray:
    """After each event, the open state of every valve (chamber-major, inlet then exhaust)."""
    codes = msg.valve_from_proto(rows["valve"])
    column = (rows["chamber"].astype(np.int64) - 1) * len(Valve) + codes
    state = np.zeros((len(t), n_chambers * len(Valve)))
    for i in range(len(t)):  # few events per episode (tens)
        if i:
            state[i] = state[i - 1]
        if 0 <= column[i] < state.shape[1]:
            state[i, column[i]] = float(rows["open"][i])
    return state


def export(session_path: Path, out: Path) -> dict[str, int]:
    """Write `out` from one session file; returns messages per topic written."""
    session = read_session(session_path)
    if session.version is not None:
        raise InvalidInput(str(session_path), session.version.text)
    if fmt.METADATA_SESSION not in session.scan.metadata:
        raise InvalidInput(str(session_path), "is not a recording of this toolkit")
    if out.exists():
        raise InvalidInput("--out", f"{out} exists; give a new file")
    writer = McapWriter(out)
    try:
        counts = _write(session, writer)
        writer.close()
    except BaseException:
        writer.abandon()
        out.unlink(missing_ok=True)
        raise
    return counts


def _write(session: SessionRead, w: McapWriter) -> dict[str, int]:
    scan, offset = session.scan, session.scan.clock_offset_ns
    rig = json.loads(scan.metadata.get(fmt.METADATA_RIG, {}).get("description_json", "{}"))
    n_ch = int(rig.get("n_chambers", N_CHAMBERS))
    schema_ids: dict[str, int] = {}

    def channel(topic: str, type_name: str) -> int:
        if type_name not in schema_ids:
            schema_ids[type_name] = w.add_schema(
                type_name, "ros2msg", DEFINITIONS[type_name].encode()
            )
        return w.add_channel(topic, schema_ids[type_name], "cdr", {"source_topic": topic})

    batch = MessageBatch()
    counts: dict[str, int] = {}

    def add(topic: str, cid: int, t: np.ndarray, rows: np.ndarray) -> None:
        log = t + offset
        seq = np.arange(len(t), dtype=np.uint32)
        batch.add(cid, log, encode_messages(cid, log, seq, rows))
        counts[topic] = len(t)

    t, imu = _sorted(session.channel(fmt.TOPIC_IMU), msg.IMU)
    si = units.imu_si(imu)
    add(
        fmt.TOPIC_IMU,
        channel(fmt.TOPIC_IMU, "sensor_msgs/msg/Imu"),
        t,
        _imu_template().fill(t, dict(zip(units.IMU_AXES, si, strict=True))),
    )
    t, pressure = _sorted(session.channel(fmt.TOPIC_PRESSURE), msg.pressure_layout(n_ch))
    if len(t):
        pa = units.pressure_kpa(pressure) * 1e3
        for c in range(1, n_ch + 1):
            topic = f"{fmt.TOPIC_PRESSURE}/chamber_{c}"
            cid = channel(topic, "sensor_msgs/msg/FluidPressure")
            add(topic, cid, t, _pressure_template(c).fill(t, {"pressure": pa[:, c - 1]}))
    t, force = _sorted(session.channel(fmt.TOPIC_FORCE), msg.FORCE)
    if len(t):
        cid = channel(fmt.TOPIC_FORCE, "sensor_msgs/msg/JointState")
        tpl = _joint_template("tip", ["tip"], "effort")
        add(fmt.TOPIC_FORCE, cid, t, tpl.fill(t, {"tip": units.force_n(force)}))
    t, valves = _sorted(session.channel(fmt.TOPIC_VALVES), msg.VALVE)
    names = [f"chamber_{c}_{v.name.lower()}" for c in range(1, n_ch + 1) for v in Valve]
    cid = channel(fmt.TOPIC_VALVES, "sensor_msgs/msg/JointState")
    state = _valve_states(t, valves, n_ch)
    tpl = _joint_template("valves", names, "position")
    add(fmt.TOPIC_VALVES, cid, t, tpl.fill(t, {n: state[:, i] for i, n in enumerate(names)}))
    bounds = session.channel(fmt.TOPIC_EPISODES)
    if bounds is not None and len(bounds):
        sid = w.add_schema(f"{msg.PACKAGE}.EpisodeBoundary", "protobuf", msg.schema_data(n_ch))
        cid = w.add_channel(fmt.TOPIC_EPISODES, sid, "protobuf", {"role": "episode boundaries"})
        payloads = [bounds.payload(i) for i in range(len(bounds))]
        for i, data in enumerate(payloads):
            log = int(bounds.log_time[i]) + offset
            batch.add(cid, np.array([log]), encode_message(cid, log, int(bounds.sequence[i]), data))
        counts[fmt.TOPIC_EPISODES] = len(payloads)
    for name, values in scan.metadata.items():
        w.add_metadata(name, dict(values))
    for att in scan.attachments.values():
        w.add_attachment(att.name, att.media_type, att.data, att.log_time, att.create_time)
    records, times, at, channels = batch.build()
    # one chunk per episode (from each BEGIN to the next), as the recordings have
    begins = [e.labels["start_ns"] + offset for e in session.episodes]
    edges = np.unique(np.searchsorted(times, np.array(begins, np.int64)))
    for lo, hi in zip([0, *edges.tolist()], [*edges.tolist(), len(times)], strict=True):
        if hi > lo:
            w.write_chunk(
                records[at[lo] : at[hi]], times[lo:hi], channels[lo:hi], at[lo:hi] - at[lo]
            )
    return counts
