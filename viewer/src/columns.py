"""Logging: every series goes in as whole columns with `send_columns`.

One `send_columns` call carries all samples of one series of one episode (a few
hundred to a few thousand rows), where `rr.log` would need one call per sample; the
benchmark (`bench/bench_viewer.py`) measures the difference. Per-entity styling (names
with units, colours, step interpolation for valves) is logged once, as static data.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import rerun as rr

from punctures.recorder.kinds import Valve
from punctures.viewer import paths as vp
from punctures.viewer.model import Episode, Report, ScoreSeries, SeveritySeries

WORKING = (31, 119, 180)
PUNCTURED = (214, 39, 40)
AXIS_COLORS = {"x": (228, 26, 28), "y": (77, 175, 74), "z": (55, 126, 184)}
INLET = (44, 160, 44)
EXHAUST = (255, 127, 14)
THRESHOLD_COLORS = [(90, 90, 90), (148, 103, 189), (140, 86, 75), (23, 190, 207)]
MISCLASSIFIED = (0, 0, 0)


def label_color(label: str) -> tuple[int, int, int]:
    return PUNCTURED if label == "punctured" else WORKING


def _times(t_ns: np.ndarray, start_ns: int) -> list[rr.TimeColumn]:
    t = np.asarray(t_ns, dtype=np.int64)
    return [
        rr.TimeColumn(vp.EPISODE_TIME, duration=(t - start_ns).astype("timedelta64[ns]")),
        rr.TimeColumn(vp.RIG_TIME, duration=t.astype("timedelta64[ns]")),
    ]


def _series(rec: rr.RecordingStream, path: str, name: str, color, **style) -> None:
    rec.log(path, rr.SeriesLines(names=name, colors=[color], **style), static=True)


def log_episode(rec: rr.RecordingStream, ep: Episode) -> None:
    """One episode: IMU axes, valves as executed, pressure, tip force, labels."""
    color = label_color(ep.label)
    idx = _times(ep.imu_t_ns, ep.start_ns)
    for i, axis in enumerate(vp.AXES):
        for path, data, sym, unit in (
            (vp.accel(ep.key, axis), ep.accel, "a", "m/s²"),
            (vp.gyro(ep.key, axis), ep.gyro, "g", "rad/s"),
        ):
            _series(rec, path, f"{sym}{axis} ({unit}) {ep.label}", color, widths=[1.0])
            rec.send_columns(path, indexes=idx, columns=rr.Scalars.columns(scalars=data[:, i]))
    for chamber in sorted(set(ep.valve_chamber.tolist())):
        for kind, vcolor in ((Valve.INLET.label, INLET), (Valve.EXHAUST.label, EXHAUST)):
            m = (ep.valve_chamber == chamber) & (ep.valve_kind == kind)
            if not m.any():
                continue
            path = vp.valve(ep.key, chamber, kind)
            _series(
                rec,
                path,
                f"chamber {chamber} {kind} (1 open)",
                vcolor,
                widths=[2.0],
                interpolation_mode="StepAfter",
            )
            rec.send_columns(
                path,
                indexes=_times(ep.valve_t_ns[m], ep.start_ns),
                columns=rr.Scalars.columns(scalars=ep.valve_open[m].astype(np.float64)),
            )
    if ep.pressure_t_ns is not None and ep.pressure_kpa is not None:
        pidx = _times(ep.pressure_t_ns, ep.start_ns)
        for c in range(ep.pressure_kpa.shape[1]):
            path = vp.pressure(ep.key, c + 1)
            width = 2.5 if c + 1 == ep.chamber else 1.0
            _series(
                rec,
                path,
                f"chamber {c + 1} (kPa)",
                _CHAMBER_COLORS[c % len(_CHAMBER_COLORS)],
                widths=[width],
            )
            rec.send_columns(
                path, indexes=pidx, columns=rr.Scalars.columns(scalars=ep.pressure_kpa[:, c])
            )
    if ep.force_t_ns is not None and ep.force_n is not None:
        path = vp.tip_force(ep.key)
        _series(rec, path, "tip force (N)", color, widths=[1.5])
        rec.send_columns(
            path,
            indexes=_times(ep.force_t_ns, ep.start_ns),
            columns=rr.Scalars.columns(scalars=ep.force_n),
        )
    rec.log(
        vp.labels(ep.key),
        rr.TextDocument(labels_markdown(ep), media_type="text/markdown"),
        static=True,
    )


_CHAMBER_COLORS = [
    (31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40),
    (148, 103, 189), (140, 86, 75), (227, 119, 194),
]  # fmt: skip


def labels_markdown(ep: Episode) -> str:
    """The episode's labels as a table; the first rows are the ones a look starts with."""
    rows = [
        ("episode", ep.key),
        ("chamber under test", str(ep.chamber)),
        ("state", ep.label),
        ("puncture diameter (mm)", f"{ep.diameter_mm:g}"),
        ("tip contact", "yes" if ep.contact else "no"),
        ("protocol", ep.protocol),
        ("IMU samples", str(len(ep.imu_t_ns))),
        ("valve events", str(len(ep.valve_t_ns))),
    ]
    skip = {
        "protocol_json",
        "episode_id",
        "chamber",
        "state",
        "puncture_diameter_mm",
        "contact",
        "protocol",
    }
    rows += [(k, str(v)) for k, v in ep.labels.items() if k not in skip]
    return "| label | value |\n| --- | --- |\n" + "\n".join(f"| {k} | {v} |" for k, v in rows)


def _seq(positions: np.ndarray) -> list[rr.TimeColumn]:
    return [rr.TimeColumn(vp.TEST_EPISODE, sequence=np.asarray(positions, dtype=np.int64))]


def _points(
    rec: rr.RecordingStream,
    path: str,
    name: str,
    color: Any,
    marker: rr.components.MarkerShapeLike,
    size: float,
) -> None:
    rec.log(
        path,
        rr.SeriesPoints(names=name, colors=[color], markers=marker, marker_sizes=[size]),
        static=True,
    )


def log_report(rec: rr.RecordingStream, report: Report) -> None:
    """Scores against thresholds per detector, misclassified marked; severity; episode list."""
    by_detector: dict[tuple[str, str], list[ScoreSeries]] = {}
    for s in report.scores:
        by_detector.setdefault((s.dataset, s.detector), []).append(s)
    for (dataset, detector), series in by_detector.items():
        order = report.order[dataset]
        first = series[0]
        pos = np.array([order[str(e)] for e in first.episode_id])
        for label, m in (("working", ~first.is_punctured), ("punctured", first.is_punctured)):
            if m.any():
                path = vp.score(dataset, detector, label)
                _points(rec, path, f"score, {label}", label_color(label), "Circle", 3.0)
                rec.send_columns(
                    path, indexes=_seq(pos[m]), columns=rr.Scalars.columns(scalars=first.score[m])
                )
        for k, s in enumerate(series):
            spos = np.array([order[str(e)] for e in s.episode_id])
            o = np.argsort(spos, kind="stable")
            path = vp.threshold(dataset, detector, s.rule)
            _series(rec, path, f"threshold, {s.rule} rule", THRESHOLD_COLORS[k % 4], widths=[1.5])
            rec.send_columns(
                path, indexes=_seq(spos[o]), columns=rr.Scalars.columns(scalars=s.threshold[o])
            )
            wrong = s.misclassified
            path = vp.misclassified(dataset, detector, s.rule)
            _points(
                rec, path, f"misclassified, {s.rule} rule", THRESHOLD_COLORS[k % 4], "Cross", 8.0
            )
            if wrong.any():
                rec.send_columns(
                    path,
                    indexes=_seq(spos[wrong]),
                    columns=rr.Scalars.columns(scalars=s.score[wrong]),
                )
    for dataset, order in report.order.items():
        _log_episode_list(rec, dataset, order, report)
    if report.severity is not None:
        _log_severity(rec, report.severity, report.severity_order)


def _log_episode_list(
    rec: rr.RecordingStream, dataset: str, order: dict[str, int], report: Report
) -> None:
    """Which episode sits at position k, with every rule that got it wrong."""
    wrong: dict[str, list[str]] = {}
    info: dict[str, str] = {}
    for s in report.scores:
        if s.dataset != dataset:
            continue
        for e, c, p, bad in zip(
            s.episode_id, s.chamber, s.is_punctured, s.misclassified, strict=True
        ):
            info.setdefault(str(e), f"chamber {c}, {'punctured' if p else 'working'}")
            if bad:
                wrong.setdefault(str(e), []).append(f"{s.detector} ({s.rule})")
    ids = [e for e in sorted(order, key=lambda e: order[e]) if e in info]
    if not ids:
        return
    text = [
        f"{order[e]}: {e}, {info[e]}"
        + (f"; misclassified by {', '.join(wrong[e])}" if e in wrong else "")
        for e in ids
    ]
    levels = ["WARN" if e in wrong else "INFO" for e in ids]
    rec.send_columns(
        vp.report_episodes(dataset),
        indexes=_seq(np.array([order[e] for e in ids])),
        columns=rr.TextLog.columns(text=text, level=levels),
    )


def _log_severity(rec: rr.RecordingStream, sev: SeveritySeries, order: dict[str, int]) -> None:
    pos = np.array([order[str(e)] for e in sev.episode_id])
    o = np.argsort(pos, kind="stable")
    path = vp.severity(sev.dataset, "alpha")
    _series(
        rec,
        path,
        "alpha label (from pressure)",
        (90, 90, 90),
        widths=[2.0],
        interpolation_mode="StepMid",
    )
    rec.send_columns(path, indexes=_seq(pos[o]), columns=rr.Scalars.columns(scalars=sev.alpha[o]))
    path = vp.severity(sev.dataset, "predicted")
    _points(rec, path, "predicted severity (IMU)", PUNCTURED, "Diamond", 4.0)
    rec.send_columns(
        path, indexes=_seq(pos[o]), columns=rr.Scalars.columns(scalars=sev.predicted[o])
    )
