"""MCAP constants and the recording's topics, shared by the writer and the reader.

MCAP (https://mcap.dev/spec, version 0) is a sequence of records `opcode:u8 length:u64
body`, between two magic strings. Only what the recorder writes is named here; the
reader skips any other opcode, as the specification asks.
"""

from __future__ import annotations

MAGIC = b"\x89MCAP0\r\n"
PROFILE = ""  # no ROS profile: the messages are our own protobuf schemas
LIBRARY_PREFIX = "softbot-punctures"
FORMAT_VERSION = "1"  # of the layout described in docs/recording-format.md

OP_HEADER = 0x01
OP_FOOTER = 0x02
OP_SCHEMA = 0x03
OP_CHANNEL = 0x04
OP_MESSAGE = 0x05
OP_CHUNK = 0x06
OP_MESSAGE_INDEX = 0x07
OP_CHUNK_INDEX = 0x08
OP_ATTACHMENT = 0x09
OP_ATTACHMENT_INDEX = 0x0A
OP_STATISTICS = 0x0B
OP_METADATA = 0x0C
OP_METADATA_INDEX = 0x0D
OP_SUMMARY_OFFSET = 0x0E
OP_DATA_END = 0x0F

# Fixed part of a Message record: opcode, length, channel id, sequence, log and publish time.
MESSAGE_HEADER_SIZE = 1 + 8 + 2 + 4 + 8 + 8

TOPIC_IMU = "/imu"
TOPIC_VALVES = "/valves"
TOPIC_PRESSURE = "/pressure"
TOPIC_FORCE = "/tip_force"
TOPIC_EPISODES = "/episodes"
TOPIC_SETPOINTS = "/setpoints"  # closed-loop runs only (failure recovery)
TOPIC_EVENTS = "/events"  # closed-loop runs only

METADATA_SESSION = "punctures.session"
METADATA_RIG = "punctures.rig"
ATTACHMENT_PLAN = "plan.yaml"
ATTACHMENT_RIG = "rig.json"

SESSION_GLOB = "session-*.mcap"
