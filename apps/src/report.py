"""`report.md`, `metrics.json` and the figures of an evaluation.

The report opens with the side-by-side table (docs/design.md): the paper's numbers,
then this run's by the paper's threshold rule and by the deployable one. Runs on the
simulated rig say so beside the table.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from punctures import __version__
from punctures.apps import figures
from punctures.pipeline.evaluation import DetectionResult, SeverityResult
from punctures.pipeline.model_store import ModelSet

SIMULATED_NOTE = (
    "**Numbers measured on the simulated rig are results of the simulator, not of a real "
    "actuator.** The paper's numbers were measured on its physical actuator."
)
NOT_EVALUATED = "not evaluated"
EPISODE_SCORES = "episode_scores.parquet"
# The columns of EPISODE_SCORES, one row per (episode, detector, rule); the viewer reads them.
EPISODE_SCORE_COLUMNS = (
    "dataset",
    "episode_id",
    "chamber",
    "detector",
    "rule",
    "score",
    "threshold",
    "predicted_punctured",
    "is_punctured",
)


@dataclass
class Evaluation:
    """What `punctures evaluate` computed, ready to be written."""

    models: ModelSet
    detection: list[DetectionResult]
    severity: SeverityResult | None = None
    datasets: dict[str, str] = field(default_factory=dict)  # role -> name@version:split
    simulated: bool = True
    caveat: str = ""  # said under the title, e.g. that a quick run is a smoke test

    def find(self, key: str, dataset: str, rule: str) -> DetectionResult | None:
        for r in self.detection:
            if r.key == key and r.dataset == dataset and r.rule == rule:
                return r
        return None


def _pct(x: float) -> str:
    return f"{100 * x:.2f} %"


def _acc_p_r(r: DetectionResult | None) -> str:
    if r is None:
        return NOT_EVALUATED
    s = r.summary()
    return (
        f"accuracy {_pct(s['accuracy'])}, precision {s['precision']:.2f}, recall {s['recall']:.2f}"
    )


def _acc(r: DetectionResult | None) -> str:
    return NOT_EVALUATED if r is None else f"accuracy {_pct(r.accuracy)}"


def side_by_side(ev: Evaluation, selection: str = "ttest") -> list[tuple[str, str, str, str]]:
    """Rows of (result, paper, this run: paper rule, this run: deployable rule)."""
    ae, svm, forest = f"autoencoder/{selection}", f"ocsvm/{selection}", f"iforest/{selection}"
    f = ev.find
    rows = [
        (
            "autoencoder, Dataset 1, thresh 0.4",
            "accuracy 96.85 %, precision 0.97, recall 0.96",
            _acc_p_r(f(ae, "dataset1", "paper")),
            _acc_p_r(f(ae, "dataset1", "deployable")),
        ),
    ]
    d1 = f(ae, "dataset1", "deployable")
    errors = (
        NOT_EVALUATED
        if d1 is None
        else (
            f"working {d1.scores[~d1.labels].mean():.2f}, punctured {d1.scores[d1.labels].mean():.2f}"
        )
    )
    rows.append(
        (
            "autoencoder, mean reconstruction error, Dataset 1 test",
            "working 1.76, punctured 20.42",
            errors,
            "(same scores)",
        )
    )
    rows.append(
        (
            "autoencoder, Dataset 2, thresh 0.4",
            "accuracy 99 %",
            _acc(f(ae, "dataset2", "paper")),
            _acc(f(ae, "dataset2", "deployable")),
        )
    )
    d3_04, d3_16 = f(ae, "dataset3", "paper-0.4"), f(ae, "dataset3", "paper")
    d3 = (
        NOT_EVALUATED
        if d3_16 is None
        else f"{_pct(d3_04.accuracy) if d3_04 else '?'} at thresh 0.4; {_pct(d3_16.accuracy)} at thresh 1.6"
    )
    rows.append(
        (
            "autoencoder, Dataset 3",
            "below 80 % at thresh 0.4; 91 % at thresh 1.6",
            d3,
            _acc(f(ae, "dataset3", "deployable")),
        )
    )
    for key, label, paper in (
        (
            svm,
            "one-class SVM",
            "accuracy 99.03 %, precision 1.0, recall 0.98; Datasets 2 and 3 below 80 %",
        ),
        (
            forest,
            "isolation forest (100 learners)",
            "accuracy 89.59 %, precision 0.83, recall 1.0; Datasets 2 and 3 below 80 %",
        ),
    ):
        cells = []
        for rule in ("paper", "deployable"):
            others = "; ".join(
                f"Dataset {n}: {_pct(r.accuracy)}"
                for n in (2, 3)
                if (r := f(key, f"dataset{n}", rule)) is not None
            )
            cells.append(_acc_p_r(f(key, "dataset1", rule)) + (f"; {others}" if others else ""))
        rows.append((f"{label}, Dataset 1", paper, *cells))
    mse = NOT_EVALUATED if ev.severity is None else f"MSE {ev.severity.summary()['mse']:.4f}"
    rows.append(("severity perceptron (tanh)", "MSE 0.0015", mse, "(no threshold)"))
    ours = "; ".join(
        f"Dataset {n}: {_pct(r.accuracy)}"
        for n in (1, 2, 3)
        if (r := f("response-ratio", f"dataset{n}", "deployable")) is not None
    )
    rows.append(
        (
            "response ratio (ours, beyond the paper)",
            "not in the paper",
            "(no batch rule)",
            ours or NOT_EVALUATED,
        )
    )
    rows.append(
        (
            "recovery",
            "chambers with severity below 0.3 keep working; intact chambers restore f_ref",
            "see `punctures recover` (docs/recovery.md)",
            "see `punctures recover` (docs/recovery.md)",
        )
    )
    return rows


def _table(header: tuple[str, ...], rows: list[tuple]) -> list[str]:
    lines = ["| " + " | ".join(header) + " |", "| " + " | ".join("---" for _ in header) + " |"]
    lines += ["| " + " | ".join(str(c) for c in row) + " |" for row in rows]
    return lines


def _counts(ev: Evaluation, dataset: str) -> str:
    """' (413 episodes: 203 working, 210 punctured)' for a detection dataset, else ''."""
    r = next((r for r in ev.detection if r.dataset == dataset), None)
    if r is None:
        sev = ev.severity
        hit = sev is not None and sev.dataset == ev.datasets[dataset]
        return f" ({len(sev.alpha)} episodes)" if hit else ""
    punctured = int(np.sum(r.labels))
    return (
        f" ({len(r.labels)} episodes: {len(r.labels) - punctured} working, {punctured} punctured)"
    )


def write_report(ev: Evaluation, out: Path) -> Path:
    out.mkdir(parents=True, exist_ok=True)
    figs = out / "figures"
    figs.mkdir(exist_ok=True)
    lines = ["# Puncture detection: this run beside the paper", ""]
    if ev.simulated:
        lines += [SIMULATED_NOTE, ""]
    if ev.caveat:
        lines += [f"**{ev.caveat}**", ""]
    lines += _table(
        (
            "result",
            "paper",
            "this run, paper's rule (OCSVM, IF: own boundary)",
            "this run, deployable threshold",
        ),
        side_by_side(ev),
    )
    lines += [
        "",
        "The paper's rule flags an episode whose score is at or above `thresh` times the mean score of the "
        "test batch (autoencoder; the one-class SVM and isolation forest use their own decision boundary). "
        "The deployable threshold is fixed from the training data alone (the "
        f"{ev.models.config.quantile:g} quantile of out-of-fold scores of working training episodes).",
        "",
        "Datasets: "
        + ", ".join(f"{k} = `{v}`{_counts(ev, k)}" for k, v in ev.datasets.items())
        + f". Models trained on `{ev.models.dataset.get('ref', '?')}`, code {__version__}.",
        "",
        "## Every detector, both rules",
        "",
    ]
    rows = []
    for r in ev.detection:
        s = r.summary()
        auc = "-" if s["roc_auc"] is None else f"{s['roc_auc']:.3f}"
        rows.append(
            (
                r.key,
                r.dataset,
                f"{r.rule} ({r.rule_detail})",
                _pct(s["accuracy"]),
                f"{s['precision']:.2f}",
                f"{s['recall']:.2f}",
                f"{s['f1']:.2f}",
                auc,
            )
        )
    lines += _table(
        ("detector", "dataset", "rule", "accuracy", "precision", "recall", "F1", "ROC AUC"), rows
    )
    lines += [
        "",
        "`response-ratio` is beyond the paper: a one-class detector on the ratio of the tip's motion after the "
        "deflation pulse to its motion after the inflation pulse (`pipeline/response.py`); "
        "`/working-only` detectors use features selected from working episodes alone.",
        "",
        "## Feature selections",
        "",
    ]
    seen = set()
    for t in ev.models.detectors:
        if t.selection is not None and t.selection.method not in seen:
            seen.add(t.selection.method)
            lines.append(
                f"- {t.selection.method}: " + ", ".join(f"`{n}`" for n in t.selection.names)
            )
    lines.append("")

    names: list[str] = []
    by = {(r.key, r.dataset, r.rule): r for r in ev.detection}
    confusion = [
        by[k] for k in (("autoencoder/ttest", f"dataset{n}", "paper") for n in (1, 2, 3)) if k in by
    ]
    if confusion:
        names.append(
            figures.confusion_matrices(confusion, figs, "confusion_autoencoder_paper_rule.png")
        )
    confusion = [
        by[k]
        for k in (("response-ratio", f"dataset{n}", "deployable") for n in (1, 2, 3))
        if k in by
    ]
    if confusion:
        names.append(figures.confusion_matrices(confusion, figs, "confusion_response_ratio.png"))
    d1 = [
        r
        for r in ev.detection
        if r.dataset == "dataset1" and r.rule == "deployable" and "/working-only" not in r.key
    ]
    if d1:
        names.append(figures.accuracy_per_chamber(d1, figs, "accuracy_per_chamber_dataset1.png"))
    ae = by.get(("autoencoder/ttest", "dataset1", "deployable"))
    if ae is not None:
        names.append(figures.score_distributions(ae, figs, "reconstruction_errors_dataset1.png"))
    if ev.detection:
        names.append(figures.roc_curves(ev.detection, figs, "roc_curves.png"))
    severity_summary = None
    if ev.severity is not None:
        names += figures.severity_figures(ev.severity, figs)
        severity_summary = ev.severity.summary()
        lines += [
            "## Severity",
            "",
            f"Test MSE {severity_summary['mse']:.4f} on `{ev.severity.dataset}`.",
            "",
        ]
        lines += _table(
            ("diameter (mm)", "alpha label (mean)", "predicted (mean)"),
            [
                (d, f"{v['alpha_mean']:.3f}", f"{v['predicted_mean']:.3f}")
                for d, v in severity_summary["per_diameter"].items()
            ],
        )
        lines.append("")
    lines += ["## Figures", ""] + [f"![{n}](figures/{n})" for n in names] + [""]
    (out / "report.md").write_text("\n".join(lines), encoding="utf-8")

    metrics_doc = {
        "code_version": __version__,
        "simulated": ev.simulated,
        "datasets": ev.datasets,
        "models": ev.models.dataset,
        "side_by_side": [
            dict(zip(("result", "paper", "paper_rule", "deployable_rule"), r, strict=True))
            for r in side_by_side(ev)
        ],
        "detection": [r.summary() for r in ev.detection],
        "severity": severity_summary,
        "figures": [f"figures/{n}" for n in names],
    }
    (out / "metrics.json").write_text(json.dumps(metrics_doc, indent=2) + "\n", encoding="utf-8")
    write_episode_scores(ev, out / EPISODE_SCORES)
    return out / "report.md"


def write_episode_scores(ev: Evaluation, path: Path) -> None:
    """One row per (episode, detector, rule): score, threshold, decision, label; and one
    per severity test episode (detector "severity": score = predicted, threshold = alpha
    label). The viewer reads this to show each episode's error against its threshold."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    rows: dict[str, list] = {k: [] for k in EPISODE_SCORE_COLUMNS}
    for r in ev.detection:
        n = len(r.scores)
        for k, v in (
            ("dataset", [r.dataset] * n),
            ("episode_id", list(r.episode_id)),
            ("chamber", r.chamber.tolist()),
            ("detector", [r.key] * n),
            ("rule", [r.rule] * n),
            ("score", r.scores.tolist()),
            ("threshold", [r.threshold] * n),
            ("predicted_punctured", r.predicted.tolist()),
            ("is_punctured", r.labels.tolist()),
        ):
            rows[k] += v
    table = pa.table({k: pa.array(v) for k, v in rows.items()})
    meta = {"punctures.kind": "episode-scores", "punctures.code_version": __version__}
    if ev.severity is not None:
        s = ev.severity
        meta["punctures.severity"] = json.dumps(
            {
                "dataset": s.dataset,
                "episode_id": list(map(str, s.episode_id)),
                "diameter_mm": s.diameter_mm.tolist(),
                "alpha": s.alpha.tolist(),
                "predicted": s.predicted.tolist(),
            }
        )
    pq.write_table(table.replace_schema_metadata(meta), path)
