"""The benchmark's leaderboard: computed from the stored per-episode scores alone.

    leaderboard/episode_scores.parquet   one row per (condition, seed, detector, episode):
                                         score, deployable threshold, decision, label; the
                                         suite as run in the schema metadata
    leaderboard/leaderboard.json         every metric per detector per condition: mean over
                                         seeds, 95 % t-interval, per-seed values
    leaderboard/leaderboard.md           the same as tables, labelled simulator results
    leaderboard/*.png                    figures

`leaderboard(scores)` is the one function from the table to the JSON, so
`punctures benchmark --recompute DIR` recomputes `leaderboard.json` from
`episode_scores.parquet` and finds the same bytes: nothing in the JSON comes from
anywhere else. Parquet keeps float64 exactly, and sklearn's metrics of the same arrays are
the same numbers.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from punctures.errors import DamagedData, InvalidInput

SCORES_FILE = "episode_scores.parquet"
JSON_FILE = "leaderboard.json"
MARKDOWN_FILE = "leaderboard.md"
FORMAT = "punctures-benchmark/1"
META_KEY = b"punctures.benchmark"
COLUMNS = (
    "condition",
    "seed",
    "detector",
    "episode_id",
    "chamber",
    "score",
    "threshold",
    "predicted_punctured",
    "is_punctured",
)
METRICS = ("accuracy", "precision", "recall", "roc_auc", "pr_auc")
METRIC_NAMES = {
    "accuracy": "accuracy",
    "precision": "precision",
    "recall": "recall",
    "roc_auc": "ROC AUC",
    "pr_auc": "PR AUC",
}
LEVEL = 0.95
CI_METHOD = (
    "Student t interval over seeds: mean +- t(0.975, n-1) * s / sqrt(n), s the sample "
    "standard deviation of the per-seed values, clipped to [0, 1]; none with one seed"
)
SIM_LABEL = "simulator results"
SIM_NOTE = (
    "Simulator results: every campaign was recorded on the simulated rig; these are not "
    "results of a real actuator."
)
THRESHOLD_RULE = (
    "deployable: one fixed threshold per detector and seed, the 0.99 quantile of "
    "out-of-fold scores of the nominal training data's working episodes; never set on a "
    "scored condition"
)
GOAL = 0.95  # the bar: at least this accuracy on every condition


@dataclass(frozen=True)
class Scores:
    """The stored table: each column as an array, and the run's facts (`meta`)."""

    columns: dict[str, np.ndarray]
    meta: dict[str, Any]


def write_scores(path: Path, columns: dict[str, list[Any]], meta: dict[str, Any]) -> None:
    import pyarrow as pa
    import pyarrow.parquet as pq

    types = {
        "condition": pa.string(),
        "seed": pa.int64(),
        "detector": pa.string(),
        "episode_id": pa.string(),
        "chamber": pa.int64(),
        "score": pa.float64(),
        "threshold": pa.float64(),
        "predicted_punctured": pa.bool_(),
        "is_punctured": pa.bool_(),
    }
    table = pa.table({k: pa.array(columns[k], type=types[k]) for k in COLUMNS})
    text = json.dumps(meta, sort_keys=True)
    pq.write_table(table.replace_schema_metadata({META_KEY: text.encode()}), path)


def read_scores(path: Path) -> Scores:
    """The table back; a file that is not one is refused saying what it lacks."""
    import pyarrow.parquet as pq

    if not path.is_file():
        raise InvalidInput(str(path), "no such file; give a benchmark folder (--out of a run)")
    try:
        table = pq.read_table(path)
    except Exception as err:  # pyarrow raises several kinds on a broken file
        raise DamagedData(f"{path}: not a readable Parquet file ({type(err).__name__})") from None
    missing = [c for c in COLUMNS if c not in table.column_names]
    meta_raw = (table.schema.metadata or {}).get(META_KEY)
    if missing or meta_raw is None:
        what = ", ".join(missing) if missing else "its benchmark metadata"
        raise DamagedData(f"{path}: not a benchmark's episode scores (lacks {what})")
    try:
        meta = json.loads(meta_raw)
    except ValueError:
        raise DamagedData(f"{path}: its benchmark metadata is not JSON") from None
    columns = {c: table.column(c).to_numpy(zero_copy_only=False) for c in COLUMNS}
    return Scores(columns, meta)


def group_metrics(labels: np.ndarray, scores: np.ndarray, predicted: np.ndarray) -> dict[str, Any]:
    """The five metrics of one (condition, seed, detector): sklearn's, on these arrays.
    The two AUCs need both classes; with one they are None. PR AUC is sklearn's average
    precision (the step-wise area under the precision-recall curve)."""
    from sklearn import metrics

    both = len(np.unique(labels)) == 2
    return {
        "accuracy": float(metrics.accuracy_score(labels, predicted)),
        "precision": float(metrics.precision_score(labels, predicted, zero_division=0)),
        "recall": float(metrics.recall_score(labels, predicted, zero_division=0)),
        "roc_auc": float(metrics.roc_auc_score(labels, scores)) if both else None,
        "pr_auc": float(metrics.average_precision_score(labels, scores)) if both else None,
    }


def t_interval(values: list[float]) -> list[float] | None:
    """The 95 % Student t interval of the mean of `values` (CI_METHOD), None for fewer
    than two."""
    if len(values) < 2:
        return None
    from scipy import stats

    x = np.asarray(values, dtype=float)
    half = (
        float(stats.t.ppf(0.5 + LEVEL / 2, len(x) - 1)) * float(x.std(ddof=1)) / math.sqrt(len(x))
    )
    mean = float(x.mean())
    return [max(0.0, mean - half), min(1.0, mean + half)]


def _summary(per_seed: dict[str, float | None]) -> dict[str, Any]:
    values = [v for v in per_seed.values() if v is not None]
    return {
        "mean": float(np.mean(values)) if values else None,
        "ci95": t_interval(values),
        "seeds": len(values),
        "per_seed": per_seed,
    }


def leaderboard(scores: Scores) -> dict[str, Any]:
    """The leaderboard's content, from the stored scores alone (module docstring)."""
    c = scores.columns
    meta = scores.meta
    conditions = list(meta["conditions"])
    detectors = list(meta["detector_keys"])
    seeds = [int(s) for s in meta["seeds"]]
    results = []
    thresholds: dict[str, dict[str, float]] = {d: {} for d in detectors}
    for cond in conditions:
        for det in detectors:
            in_group = (c["condition"] == cond) & (c["detector"] == det)
            per_seed: dict[str, dict[str, float | None]] = {m: {} for m in METRICS}
            episodes: dict[str, dict[str, int]] = {}
            for seed in seeds:
                sel = in_group & (c["seed"] == seed)
                if not sel.any():
                    continue
                labels = c["is_punctured"][sel].astype(bool)
                got = group_metrics(labels, c["score"][sel], c["predicted_punctured"][sel])
                for m in METRICS:
                    per_seed[m][str(seed)] = got[m]
                episodes[str(seed)] = {
                    "working": int((~labels).sum()),
                    "punctured": int(labels.sum()),
                }
                thresholds[det][str(seed)] = float(c["threshold"][sel][0])
            results.append(
                {
                    "condition": cond,
                    "detector": det,
                    "episodes": episodes,
                    "metrics": {m: _summary(per_seed[m]) for m in METRICS},
                }
            )
    return {
        "format": FORMAT,
        "label": SIM_LABEL,
        "note": SIM_NOTE,
        "suite": meta["suite"],
        "code_version": meta.get("code_version", ""),
        "seeds": seeds,
        "threshold_rule": THRESHOLD_RULE,
        "confidence_interval": {"level": LEVEL, "method": CI_METHOD},
        "conditions": conditions,
        "detectors": detectors,
        "thresholds": thresholds,
        "results": results,
        "best": _best(results, conditions),
        "at_least_95_percent_everywhere": _everywhere(results, detectors, conditions),
    }


def _mean(result: dict[str, Any], metric: str) -> float | None:
    value = result["metrics"][metric]["mean"]
    return None if value is None else float(value)


def _best(results: list[dict[str, Any]], conditions: list[str]) -> dict[str, Any]:
    """Per condition, the detector of the highest mean accuracy (first in order on ties)."""
    out = {}
    for cond in conditions:
        rows = [r for r in results if r["condition"] == cond and _mean(r, "accuracy") is not None]
        if rows:
            top = max(rows, key=lambda r: _mean(r, "accuracy") or 0.0)
            out[cond] = {"detector": top["detector"], "accuracy": _mean(top, "accuracy")}
    return out


def _everywhere(
    results: list[dict[str, Any]], detectors: list[str], conditions: list[str]
) -> list[str]:
    """The detectors whose mean accuracy reaches GOAL on every condition."""
    ok = []
    for det in detectors:
        accs = [_mean(r, "accuracy") for r in results if r["detector"] == det]
        if len(accs) == len(conditions) and all(a is not None and a >= GOAL for a in accs):
            ok.append(det)
    return ok


def to_json(board: dict[str, Any]) -> str:
    return json.dumps(board, indent=2, sort_keys=False) + "\n"


def _cell(summary: dict[str, Any]) -> str:
    mean = summary["mean"]
    if mean is None:
        return "n/a"
    ci = summary["ci95"]
    return f"{mean:.3f}" + (f" [{ci[0]:.3f}, {ci[1]:.3f}]" if ci else "")


def markdown(board: dict[str, Any]) -> str:
    """The leaderboard as markdown: one table of every metric per detector per condition,
    then the per-seed accuracies."""
    suite = board["suite"]
    seeds = ", ".join(str(s) for s in board["seeds"])
    lines = [
        f"# Benchmark `{suite['name']}`: {SIM_LABEL}",
        "",
        f"**{board['note']}**",
        "",
        suite.get("description") or "",
        "",
        f"- seeds: {seeds} (one training per detector and seed, on the nominal training "
        f"data `{suite['training']['plan']}` / `{suite['training']['recipe']}` only)",
        f"- threshold: {board['threshold_rule']}",
        f"- cells: mean over seeds [95 % interval]; {board['confidence_interval']['method']}",
        f"- fraction of every campaign recorded: {suite['fraction']:g}",
        "",
        "| condition | detector | " + " | ".join(METRIC_NAMES[m] for m in METRICS) + " |",
        "| --- | --- | " + " | ".join("---" for _ in METRICS) + " |",
    ]
    for r in board["results"]:
        cells = " | ".join(_cell(r["metrics"][m]) for m in METRICS)
        lines.append(f"| {r['condition']} | {r['detector']} | {cells} |")
    lines += ["", "## Best detector per condition (mean accuracy)", ""]
    lines += ["| condition | detector | accuracy |", "| --- | --- | --- |"]
    for cond, best in board["best"].items():
        lines.append(f"| {cond} | {best['detector']} | {best['accuracy']:.3f} |")
    everywhere = board["at_least_95_percent_everywhere"]
    lines += [
        "",
        "At least 95 % mean accuracy on every condition with the one fixed threshold: "
        + (", ".join(f"`{d}`" for d in everywhere) if everywhere else "no detector")
        + ".",
        "",
        "## Accuracy per seed",
        "",
        "| condition | detector | " + " | ".join(f"seed {s}" for s in board["seeds"]) + " |",
        "| --- | --- | " + " | ".join("---" for _ in board["seeds"]) + " |",
    ]
    for r in board["results"]:
        per = r["metrics"]["accuracy"]["per_seed"]
        cells = " | ".join(
            f"{per[str(s)]:.3f}" if per.get(str(s)) is not None else "n/a" for s in board["seeds"]
        )
        lines.append(f"| {r['condition']} | {r['detector']} | {cells} |")
    lines += ["", "## Conditions", ""]
    for cond in suite["conditions"]:
        lines.append(
            f"- `{cond['name']}`: {cond['description'] or cond['plan']} (plan `{cond['plan']}`, "
            f"rig `{cond['rig']}`, split `{cond['recipe']}:{cond['split']}`)"
        )
    return "\n".join(lines) + "\n"


def figures(board: dict[str, Any], out: Path) -> list[str]:
    """Accuracy with its interval per condition and detector; every metric's mean as a
    heat map."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    conditions, detectors = board["conditions"], board["detectors"]
    index = {(r["condition"], r["detector"]): r for r in board["results"]}
    names = []
    fig, ax = plt.subplots(
        figsize=(max(6.0, 1.2 * len(conditions) * max(1, len(detectors)) / 3), 4)
    )
    width = 0.8 / max(len(detectors), 1)
    x = np.arange(len(conditions))
    for k, det in enumerate(detectors):
        means, lo, hi = [], [], []
        for cond in conditions:
            s = index[(cond, det)]["metrics"]["accuracy"]
            m = s["mean"] if s["mean"] is not None else np.nan
            ci = s["ci95"] or [m, m]
            means.append(m)
            lo.append(m - ci[0])
            hi.append(ci[1] - m)
        ax.bar(
            x + (k - (len(detectors) - 1) / 2) * width,
            means,
            width,
            yerr=[lo, hi],
            capsize=2,
            label=det,
        )
    ax.axhline(GOAL, color="k", ls=":", lw=0.8)
    ax.set_xticks(x, conditions, rotation=30, ha="right", fontsize=7)
    ax.set_ylabel("accuracy (deployable threshold)")
    ax.set_ylim(0, 1.05)
    ax.set_title(
        f"{board['suite']['name']}: mean over seeds, 95 % t-interval ({SIM_LABEL})", fontsize=9
    )
    ax.legend(fontsize=6, loc="lower left", ncol=2)
    fig.tight_layout()
    fig.savefig(out / "accuracy.png", dpi=110)
    plt.close(fig)
    names.append("accuracy.png")

    fig, axes = plt.subplots(
        1,
        len(METRICS),
        figsize=(2.2 * len(METRICS) + 2, 0.35 * len(detectors) + 2.5),
        squeeze=False,
    )
    for ax, metric in zip(axes[0], METRICS, strict=True):
        grid = np.array(
            [
                [
                    np.nan if (v := index[(c, d)]["metrics"][metric]["mean"]) is None else v
                    for c in conditions
                ]
                for d in detectors
            ]
        )
        ax.imshow(grid, vmin=0.5, vmax=1.0, cmap="viridis", aspect="auto")
        for (i, j), v in np.ndenumerate(grid):
            ax.text(
                j,
                i,
                "" if np.isnan(v) else f"{v:.2f}",
                ha="center",
                va="center",
                fontsize=5,
                color="k" if v >= 0.8 else "w",
            )
        ax.set_xticks(range(len(conditions)), conditions, rotation=60, ha="right", fontsize=5)
        ax.set_yticks(
            range(len(detectors)),
            detectors if metric == METRICS[0] else [""] * len(detectors),
            fontsize=6,
        )
        ax.set_title(METRIC_NAMES[metric], fontsize=8)
    fig.suptitle(f"mean over seeds ({SIM_LABEL})", fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "metrics.png", dpi=110)
    plt.close(fig)
    names.append("metrics.png")
    return names


def write_leaderboard(
    folder: Path, columns: dict[str, list[Any]], meta: dict[str, Any]
) -> dict[str, Any]:
    """Write the scores, then the JSON, markdown and figures computed from them as read
    back, into `folder` (which the caller lands whole)."""
    write_scores(folder / SCORES_FILE, columns, meta)
    board = leaderboard(read_scores(folder / SCORES_FILE))
    (folder / JSON_FILE).write_text(to_json(board), encoding="utf-8")
    (folder / MARKDOWN_FILE).write_text(markdown(board), encoding="utf-8")
    figures(board, folder)
    return board


def leaderboard_folder(path: Path) -> Path:
    """A benchmark folder's leaderboard, or the leaderboard folder itself."""
    if (path / SCORES_FILE).is_file():
        return path
    return path / "leaderboard"


def recompute(path: Path) -> tuple[str, str]:
    """(the stored leaderboard.json, the one recomputed from the stored scores)."""
    folder = leaderboard_folder(path)
    board = leaderboard(read_scores(folder / SCORES_FILE))
    stored = folder / JSON_FILE
    if not stored.is_file():
        raise InvalidInput(str(stored), "no such file; the benchmark has no leaderboard yet")
    return stored.read_text(encoding="utf-8"), to_json(board)
