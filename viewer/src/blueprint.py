"""The default layout, so a first look needs no clicking.

- Recording: a tab for the first working and the first punctured episode (accelerometer,
  gyroscope, valves as executed, pressure and tip force when recorded, labels), then a
  tab per chamber with its working (blue) and punctured (red) episodes overlaid axis by
  axis on `episode_time` (the paper's Fig. 4).
- Dataset split: the same tabs, the overlay first.
- Report: a tab per dataset with one plot per detector (score of every test episode on
  `test_episode`, each threshold rule as a line, misclassified episodes crossed) and the
  list of episodes; a severity tab (alpha label against prediction); then the episode
  tabs of the test episodes, reached by switching the timeline to `episode_time`.
"""

from __future__ import annotations

from collections.abc import Sequence

import rerun as rr
import rerun.blueprint as rrb

from punctures.viewer import paths as vp
from punctures.viewer.columns import AXIS_COLORS
from punctures.viewer.model import Episode, Report, ViewData

OVERLAY_PER_CLASS = 25  # episodes of each class overlaid per chamber: readable and quick


def _episode_span(ep: Episode) -> rrb.TimeAxis:
    """The whole episode on `episode_time`, so that a plot whose samples cover only part of
    it (the valves switch a few times) lines up with the IMU plots above it."""
    last = int(ep.imu_t_ns[-1]) if len(ep.imu_t_ns) else ep.start_ns
    return rrb.TimeAxis(
        view_range=rr.TimeRange(
            start=rr.TimeRangeBoundary.absolute(nanos=0),
            end=rr.TimeRangeBoundary.absolute(nanos=last - ep.start_ns),
        )
    )


def episode_tab(ep: Episode, title: str) -> rrb.Container:
    root = vp.episode_root(ep.key)
    span = _episode_span(ep)
    axis_colors = {
        fn(ep.key, axis): rr.SeriesLines(
            colors=[AXIS_COLORS[axis]], names=f"{sym}{axis} ({unit})"
        ).visualizer()
        for fn, sym, unit in ((vp.accel, "a", "m/s²"), (vp.gyro, "g", "rad/s"))
        for axis in vp.AXES
    }
    plots: list[rrb.View] = [
        rrb.TimeSeriesView(
            origin=f"{root}/imu/accel",
            name="accelerometer ax ay az (m/s², sensor frame)",
            overrides={k: v for k, v in axis_colors.items() if "/accel/" in k},
        ),
        rrb.TimeSeriesView(
            origin=f"{root}/imu/gyro",
            name="gyroscope gx gy gz (rad/s, sensor frame)",
            overrides={k: v for k, v in axis_colors.items() if "/gyro/" in k},
        ),
        rrb.TimeSeriesView(
            origin=f"{root}/valves",
            name="valves as executed, per chamber inlet/exhaust (1 open, 0 closed)",
            axis_x=span,
            axis_y=rrb.ScalarAxis(range=(-0.1, 1.1)),
        ),
    ]
    if ep.pressure_t_ns is not None:
        plots.append(
            rrb.TimeSeriesView(
                origin=f"{root}/pressure", name="chamber pressure (kPa gauge)", axis_x=span
            )
        )
    if ep.force_t_ns is not None:
        plots.append(
            rrb.TimeSeriesView(origin=vp.tip_force(ep.key), name="tip force (N)", axis_x=span)
        )
    return rrb.Horizontal(
        rrb.Vertical(*plots),
        rrb.TextDocumentView(origin=vp.labels(ep.key), name="labels"),
        column_shares=[4, 1],
        name=title,
    )


def overlay_tab(chamber: int, episodes: Sequence[Episode], per_class: int) -> rrb.Container:
    """Working and punctured episodes of one chamber on one plot per IMU axis."""
    chosen = [e for e in episodes if not e.is_punctured][:per_class]
    chosen += [e for e in episodes if e.is_punctured][:per_class]
    views = []
    for fn, sym, unit in ((vp.accel, "a", "m/s²"), (vp.gyro, "g", "rad/s")):
        for axis in vp.AXES:
            views.append(
                rrb.TimeSeriesView(
                    origin="/episodes",
                    contents=[f"+ {fn(e.key, axis)}" for e in chosen],
                    name=f"{sym}{axis} ({unit}): working blue, punctured red",
                    plot_legend=rrb.PlotLegend(visible=False),
                )
            )
    n_w = sum(not e.is_punctured for e in chosen)
    return rrb.Grid(
        *views,
        grid_columns=3,
        name=f"chamber {chamber}: {n_w} working vs {len(chosen) - n_w} punctured",
    )


def report_tabs(report: Report) -> list[rrb.Container | rrb.View]:
    tabs: list[rrb.Container | rrb.View] = []
    datasets = list(dict.fromkeys(s.dataset for s in report.scores))
    for ds in datasets:
        detectors = list(dict.fromkeys(s.detector for s in report.scores if s.dataset == ds))
        views = [
            rrb.TimeSeriesView(
                origin=vp.detector_root(ds, det),
                name=f"{ds}: {det} score vs threshold (x marks misclassified)",
            )
            for det in detectors
        ]
        tabs.append(
            rrb.Vertical(
                rrb.Grid(*views),
                rrb.TextLogView(origin=vp.report_episodes(ds), name=f"{ds}: test episodes (k: id)"),
                row_shares=[4, 1],
                name=f"{ds} scores",
            )
        )
    if report.severity is not None:
        tabs.append(
            rrb.TimeSeriesView(
                origin=f"/severity/{vp.part(report.severity.dataset)}",
                name=f"{report.severity.dataset}: alpha label vs predicted severity (episodes by diameter)",
                axis_y=rrb.ScalarAxis(range=(-0.1, 1.1)),
                plot_legend=rrb.PlotLegend(visible=True),
            )
        )
    return tabs


def first_look(episodes: Sequence[Episode], report: Report | None) -> list[Episode]:
    """Episodes worth a tab: a misclassified one (report), else first working and punctured."""
    if report is not None:
        by_key = {e.key: e for e in episodes}
        for s in report.scores:
            for eid, wrong in zip(s.episode_id, s.misclassified, strict=True):
                if wrong and str(eid) in by_key:
                    return [by_key[str(eid)]]
    picks = []
    for want in (False, True):
        ep = next((e for e in episodes if e.is_punctured == want), None)
        if ep is not None:
            picks.append(ep)
    return picks


def build_blueprint(view: ViewData, per_class: int = OVERLAY_PER_CLASS) -> rrb.Blueprint:
    episode_tabs = [
        episode_tab(ep, f"episode {ep.key} ({ep.label}, chamber {ep.chamber})")
        for ep in first_look(view.episodes, view.report)
    ]
    chambers = sorted({e.chamber for e in view.episodes})
    overlays = [
        overlay_tab(c, [e for e in view.episodes if e.chamber == c], per_class)
        for c in chambers
        if len({e.label for e in view.episodes if e.chamber == c}) == 2 or len(view.episodes) > 1
    ]
    tabs: list[rrb.Container | rrb.View]
    if view.kind == "report" and view.report is not None:
        tabs = [*report_tabs(view.report), *episode_tabs, *overlays]
        timeline = vp.TEST_EPISODE
    elif view.kind == "dataset":
        tabs = [*overlays, *episode_tabs]
        timeline = vp.EPISODE_TIME
    else:
        tabs = [*episode_tabs, *overlays]
        timeline = vp.EPISODE_TIME
    return rrb.Blueprint(
        rrb.Tabs(*tabs, active_tab=0),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        rrb.TimePanel(timeline=timeline, state="collapsed"),
    )
