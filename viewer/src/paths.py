"""Entity paths and timelines of a view: the layout the blueprint and the tests rely on.

Episode-first tree, so one episode is one subtree (`$origin` of its views):

    /episodes/<campaign>/<session>/<index>/imu/accel/{x,y,z}     m/s^2
    /episodes/.../imu/gyro/{x,y,z}                              rad/s
    /episodes/.../valves/chamber_<c>/{inlet,exhaust}            1 open, 0 closed, as executed
    /episodes/.../pressure/chamber_<c>                          kPa gauge (when recorded)
    /episodes/.../tip_force                                     N (when recorded)
    /episodes/.../labels                                        text (static)
    /report/<dataset>/<detector>/score/{working,punctured}      score per test episode
    /report/<dataset>/<detector>/threshold/<rule>               its threshold
    /report/<dataset>/<detector>/misclassified/<rule>           score of the wrong decisions
    /report/<dataset>/episodes                                  text log: which episode is k
    /severity/<dataset>/{alpha,predicted}                       severity label and prediction

Timelines: `episode_time` (duration since the episode's start, so episodes overlay),
`rig_time` (the rig clock as recorded, ns), and `test_episode` (sequence: position of an
episode in its report dataset, x axis of the score plots).
"""

from __future__ import annotations

import re

EPISODE_TIME = "episode_time"
RIG_TIME = "rig_time"
TEST_EPISODE = "test_episode"
AXES = ("x", "y", "z")
_SAFE = re.compile(r"[^A-Za-z0-9_.\-]")


def part(text: str) -> str:
    """One path part: characters rerun would need escaped are replaced by `_`."""
    return _SAFE.sub("_", text) or "_"


def parts(key: str) -> str:
    """A slash-separated id as path parts (`a/b/3` -> `a/b/3`, each part made safe)."""
    return "/".join(part(p) for p in key.split("/") if p)


def episode_root(key: str) -> str:
    return f"/episodes/{parts(key)}"


def accel(key: str, axis: str) -> str:
    return f"{episode_root(key)}/imu/accel/{axis}"


def gyro(key: str, axis: str) -> str:
    return f"{episode_root(key)}/imu/gyro/{axis}"


def valve(key: str, chamber: int, kind: str) -> str:
    return f"{episode_root(key)}/valves/chamber_{chamber}/{kind}"


def pressure(key: str, chamber: int) -> str:
    return f"{episode_root(key)}/pressure/chamber_{chamber}"


def tip_force(key: str) -> str:
    return f"{episode_root(key)}/tip_force"


def labels(key: str) -> str:
    return f"{episode_root(key)}/labels"


def detector_root(dataset: str, detector: str) -> str:
    return f"/report/{part(dataset)}/{parts(detector)}"


def score(dataset: str, detector: str, label: str) -> str:
    return f"{detector_root(dataset, detector)}/score/{label}"


def threshold(dataset: str, detector: str, rule: str) -> str:
    return f"{detector_root(dataset, detector)}/threshold/{part(rule)}"


def misclassified(dataset: str, detector: str, rule: str) -> str:
    return f"{detector_root(dataset, detector)}/misclassified/{part(rule)}"


def report_episodes(dataset: str) -> str:
    return f"/report/{part(dataset)}/episodes"


def severity(dataset: str, what: str) -> str:
    return f"/severity/{part(dataset)}/{what}"
