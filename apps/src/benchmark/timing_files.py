"""The sweep-timing study's files: per-episode scores (CSV), the result (JSON), the front
(PNG). The JSON is recomputed from the CSV by `load_scores` + `timing.summarise`."""

from __future__ import annotations

import csv
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from punctures.apps.benchmark.timing import TimingResult, TimingSettings

SCORES = "episode_scores.csv"
RESULT = "timing.json"
FIGURE = "timing-front.png"


def write_outputs(
    out: Path, rows: list[dict[str, Any]], result: TimingResult, settings: TimingSettings
) -> dict[str, str]:
    """Write the three files into `out` (each written whole, then renamed into place)."""
    from punctures.apps.benchmark.timing import SCORE_COLUMNS, result_json

    tmp = out / (SCORES + ".partial")
    with tmp.open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(SCORE_COLUMNS))
        writer.writeheader()
        writer.writerows(rows)
    tmp.replace(out / SCORES)
    tmp = out / (RESULT + ".partial")
    tmp.write_text(result_json(result, settings))
    tmp.replace(out / RESULT)
    front_figure(result, settings, out / FIGURE)
    return {"scores": SCORES, "result": RESULT, "figure": FIGURE}


def load_scores(path: Path) -> list[dict[str, Any]]:
    """The rows of a stored `episode_scores.csv`."""
    with path.open(newline="") as f:
        return list(csv.DictReader(f))


def front_figure(result: TimingResult, settings: TimingSettings, path: Path) -> None:
    """Held-out accuracy against time to verdict, the front joined, the budget marked."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    for p in result.points:
        ax.scatter(
            p.sweep_s,
            100 * p.test_accuracy,
            color="tab:red" if p.timing == "paper" else ("tab:blue" if p.on_front else "0.6"),
            zorder=3,
        )
        if p.on_front:
            ax.annotate(p.timing, (p.sweep_s, 100 * p.test_accuracy), fontsize=6, xytext=(3, 2),
                        textcoords="offset points")  # fmt: skip
    front = sorted((result.point(k) for k in result.front), key=lambda p: p.sweep_s)
    ax.plot([p.sweep_s for p in front], [100 * p.test_accuracy for p in front], color="tab:blue")
    ax.axvline(settings.budget_s, color="0.3", linestyle="--", linewidth=0.8)
    if result.recommended is not None:
        r = result.point(result.recommended)
        ax.scatter(r.sweep_s, 100 * r.test_accuracy, s=120, facecolors="none", edgecolors="k")
    ax.set_xscale("log")
    ax.set_xlabel("time to verdict, 7 chambers (s)")
    ax.set_ylabel("held-out accuracy, Datasets 1-3 mean (%)")
    ax.set_title(f"sweep timing, {result.detector} (simulated rig: simulator results)", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
