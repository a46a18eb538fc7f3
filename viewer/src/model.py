"""What the viewer shows, independent of where it came from.

Every source (an MCAP recording, a dataset split, an evaluation report) is turned into
these plain dataclasses first, so logging and layout are written once and the tests can
compare what went into the `.rrd` file with what came out of the source.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np


@dataclass
class Episode:
    """One episode's labels and signals, times on the rig clock in nanoseconds.

    `key` is the dataset's episode id (`<campaign>/<session file stem>/<index>`), the
    same whichever source the episode comes from, so a report row, a dataset row and an
    MCAP episode land on the same entity path.
    """

    key: str
    chamber: int
    label: str  # "working" or "punctured" (the chamber under test)
    diameter_mm: float
    contact: bool
    protocol: str
    start_ns: int
    imu_t_ns: np.ndarray  # (n,) int64
    accel: np.ndarray  # (n, 3) m/s^2, sensor frame
    gyro: np.ndarray  # (n, 3) rad/s, sensor frame
    valve_t_ns: np.ndarray  # (k,) int64, when each valve switched
    valve_chamber: np.ndarray  # (k,) int
    valve_kind: np.ndarray  # (k,) str, "inlet" or "exhaust"
    valve_open: np.ndarray  # (k,) bool, True when the valve opened
    pressure_t_ns: np.ndarray | None = None  # (m,) int64
    pressure_kpa: np.ndarray | None = None  # (m, chambers) kPa gauge
    force_t_ns: np.ndarray | None = None  # (f,) int64
    force_n: np.ndarray | None = None  # (f,) N
    labels: dict[str, Any] = field(default_factory=dict)  # every label, shown as text

    @property
    def is_punctured(self) -> bool:
        return self.label == "punctured"


@dataclass
class ScoreSeries:
    """One detector under one threshold rule on one dataset: a score per test episode."""

    dataset: str
    detector: str
    rule: str
    episode_id: np.ndarray  # (n,) str
    chamber: np.ndarray  # (n,) int
    score: np.ndarray  # (n,) float
    threshold: np.ndarray  # (n,) float
    predicted: np.ndarray  # (n,) bool, predicted punctured
    is_punctured: np.ndarray  # (n,) bool

    @property
    def misclassified(self) -> np.ndarray:
        return self.predicted != self.is_punctured


@dataclass
class SeveritySeries:
    """The severity model's test episodes: alpha label (from pressure) and prediction."""

    dataset: str
    episode_id: np.ndarray
    diameter_mm: np.ndarray
    alpha: np.ndarray
    predicted: np.ndarray


@dataclass
class Report:
    """An evaluation report folder's per-episode results (`episode_scores.parquet`)."""

    folder: str
    scores: list[ScoreSeries]
    severity: SeveritySeries | None
    # dataset name -> episode id -> position on the `test_episode` timeline
    order: dict[str, dict[str, int]] = field(default_factory=dict)
    # severity episode id -> position, sorted by diameter then alpha label
    severity_order: dict[str, int] = field(default_factory=dict)


@dataclass
class ViewData:
    """Everything one `punctures view` shows."""

    kind: str  # "recording" | "dataset" | "report"
    title: str
    episodes: list[Episode]
    report: Report | None = None
    notes: list[str] = field(default_factory=list)  # said to the user (skipped data, ...)
