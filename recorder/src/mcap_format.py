"""The recording format's names: topics, metadata, attachments, its version.

What is ours on top of MCAP (docs/recording-format.md). The MCAP records themselves, their
opcodes and byte layouts, are in `mcap_records`.
"""

from __future__ import annotations

PROFILE = ""  # no ROS profile: the messages are our own protobuf schemas
LIBRARY_PREFIX = "softbot-punctures"
FORMAT_VERSION = "2"  # of the layout described in docs/recording-format.md
# 1: log times on the rig clock; 2: on the wall clock, the rig clock kept alongside
# (`METADATA_CLOCK`). Readers take both to the rig clock (`McapScan.clock_offset_ns`).
READABLE_FORMAT_VERSIONS = ("1", "2")  # recording format versions this toolkit reads

TOPIC_IMU = "/imu"
TOPIC_VALVES = "/valves"
TOPIC_PRESSURE = "/pressure"
TOPIC_FORCE = "/tip_force"
TOPIC_EPISODES = "/episodes"
TOPIC_SETPOINTS = "/setpoints"  # closed-loop runs only (failure recovery)
TOPIC_EVENTS = "/events"  # closed-loop runs only

METADATA_SESSION = "punctures.session"
METADATA_RIG = "punctures.rig"
# The rig clock beside the wall-clock log times: log_time = rig clock + the offset, both
# in ns; written once, before the session's first chunk (format version 2).
METADATA_CLOCK = "punctures.clock"
CLOCK_OFFSET_KEY = "log_time_offset_ns"
ATTACHMENT_PLAN = "plan.yaml"
ATTACHMENT_RIG = "rig.json"

SESSION_GLOB = "session-*.mcap"
