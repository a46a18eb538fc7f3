"""`report.md`, `metrics.json` and the figures of an evaluation.

The report opens with the side-by-side table (docs/design.md): the paper's numbers,
then this run's by the paper's threshold rule and by the deployable one. Runs on the
simulated rig say so beside the table.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from punctures import __version__
from punctures.apps import figures, paper
from punctures.apps.score_table import COLUMNS as SCORE_COLUMNS
from punctures.apps.score_table import FILE_NAME as EPISODE_SCORES
from punctures.apps.score_table import write_score_table
from punctures.datasets.recipes import BUILTIN_RECIPES
from punctures.pipeline.evaluation import DetectionResult, SeverityResult
from punctures.pipeline.kinds import DetectorKind
from punctures.pipeline.model_store import ModelSet
from punctures.pipeline.selection import SelectionMethod
from punctures.pipeline.thresholds import Rule
from punctures.pipeline.training import detector_key
from punctures.validate import folder_in_place

# a rig profile's provenance method when `punctures sim calibrate` made it
CALIBRATION_METHOD = "paper calibration (punctures sim calibrate)"
SIMULATED_NOTE = (
    "**Numbers measured on the simulated rig are results of the simulator, not of a real "
    "actuator.** The paper's numbers were measured on its physical actuator."
)
NOT_EVALUATED = "not evaluated"

# The paper's datasets are found by the recipe their catalog entry was built from (the
# built-in recipes), never by the dataset's name: `--name mine` of the dataset1 recipe
# fills the Dataset 1 rows.
PAPER, DEPLOYABLE = Rule.PAPER, Rule.DEPLOYABLE
DATASET1, DATASET2, DATASET3, _SEVERITY = BUILTIN_RECIPES
DETECTION_RECIPES = {1: DATASET1, 2: DATASET2, 3: DATASET3}  # the paper's numbering
TTEST, WORKING_ONLY = SelectionMethod.TTEST, SelectionMethod.WORKING_ONLY
SIDE_BY_SIDE_KEYS = ("result", "paper", "paper_rule", "deployable_rule")  # metrics.json's


@dataclass
class Evaluation:
    """What `punctures evaluate` computed, ready to be written."""

    models: ModelSet
    detection: list[DetectionResult]
    severity: SeverityResult | None = None
    datasets: dict[str, str] = field(default_factory=dict)  # name -> name@version:split
    simulated: bool = True
    caveat: str = ""  # said under the title, e.g. that a quick run is a smoke test
    # dataset name -> the name of the recipe its catalog entry was built from
    recipes: dict[str, str] = field(default_factory=dict)
    # the simulated rig's profiles the evaluated recordings were made on: name -> sha256
    rig_profiles: dict[str, str] = field(default_factory=dict)

    def find(self, key: str, dataset: str, rule: str) -> DetectionResult | None:
        for r in self.detection:
            if r.key == key and r.dataset == dataset and r.rule == rule:
                return r
        return None

    def built_from(self, recipe: str) -> str | None:
        """The first evaluated detection dataset built from `recipe`, else None."""
        detected = {r.dataset for r in self.detection}
        return next((d for d, r in self.recipes.items() if r == recipe and d in detected), None)

    def find_by_recipe(self, key: str, recipe: str, rule: str) -> DetectionResult | None:
        """`find` on the dataset built from `recipe` (the paper's datasets are recipes)."""
        dataset = self.built_from(recipe)
        return None if dataset is None else self.find(key, dataset, rule)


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


def side_by_side(ev: Evaluation, selection: str = TTEST) -> list[tuple[str, str, str, str]]:
    """Rows of (result, paper, this run: paper rule, this run: deployable rule)."""
    ae = detector_key(DetectorKind.AUTOENCODER, selection)
    svm, forest = (
        detector_key(DetectorKind.OCSVM, selection),
        detector_key(DetectorKind.IFOREST, selection),
    )
    f = ev.find_by_recipe
    rows = [
        (
            "autoencoder, Dataset 1, thresh 0.4",
            paper.AUTOENCODER_DATASET1.text(),
            _acc_p_r(f(ae, DATASET1, PAPER)),
            _acc_p_r(f(ae, DATASET1, DEPLOYABLE)),
        ),
    ]
    d1 = f(ae, DATASET1, DEPLOYABLE)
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
            paper.AUTOENCODER_MEAN_ERRORS_DATASET1.text(),
            errors,
            "(same scores)",
        )
    )
    rows.append(
        (
            "autoencoder, Dataset 2, thresh 0.4",
            f"accuracy {paper.AUTOENCODER_DATASET2_ACCURACY_PCT:g} %",
            _acc(f(ae, DATASET2, PAPER)),
            _acc(f(ae, DATASET2, DEPLOYABLE)),
        )
    )
    d3_04, d3_16 = f(ae, DATASET3, Rule.PAPER_AT_DEFAULT_THRESH), f(ae, DATASET3, PAPER)
    d3 = (
        NOT_EVALUATED
        if d3_16 is None
        else f"{_pct(d3_04.accuracy) if d3_04 else '?'} at thresh 0.4; {_pct(d3_16.accuracy)} at thresh 1.6"
    )
    rows.append(
        (
            "autoencoder, Dataset 3",
            paper.AUTOENCODER_DATASET3_TEXT,
            d3,
            _acc(f(ae, DATASET3, DEPLOYABLE)),
        )
    )
    for key, label, published in (
        (svm, "one-class SVM", paper.OCSVM_DATASET1),
        (forest, "isolation forest (100 learners)", paper.IFOREST_DATASET1),
    ):
        paper_cell, deployable_cell = (
            _acc_p_r(f(key, DATASET1, rule)) + _others(ev, key, rule)
            for rule in (PAPER, DEPLOYABLE)
        )
        rows.append(
            (
                f"{label}, Dataset 1",
                f"{published.text()}; {paper.OTHERS_DATASETS_2_3_TEXT}",
                paper_cell,
                deployable_cell,
            )
        )
    mse = NOT_EVALUATED if ev.severity is None else f"MSE {ev.severity.summary()['mse']:.4f}"
    rows.append(("severity perceptron (tanh)", f"MSE {paper.SEVERITY_MSE}", mse, "(no threshold)"))
    for kind, label in (
        (DetectorKind.RESPONSE_RATIO, "response ratio"),
        (DetectorKind.INNOVATION_RATIO, "innovation ratio"),
    ):
        ours = "; ".join(
            f"Dataset {n}: {_pct(r.accuracy)}"
            for n, recipe in DETECTION_RECIPES.items()
            if (r := f(kind, recipe, DEPLOYABLE)) is not None
        )
        rows.append(
            (
                f"{label} (ours, beyond the paper)",
                "not in the paper",
                "(no batch rule)",
                ours or NOT_EVALUATED,
            )
        )
    rows.append(
        (
            "recovery",
            paper.RECOVERY_TEXT,
            "see `punctures recover` (docs/recovery.md)",
            "see `punctures recover` (docs/recovery.md)",
        )
    )
    return rows


def side_by_side_records(rows: list[tuple[str, str, str, str]]) -> list[dict[str, str]]:
    """The side-by-side rows as metrics.json (and `punctures evaluate --json`) write them."""
    return [dict(zip(SIDE_BY_SIDE_KEYS, row, strict=True)) for row in rows]


def _others(ev: Evaluation, key: str, rule: str) -> str:
    """'; Dataset 2: x %; Dataset 3: y %' for the datasets beyond the first that have results."""
    others = "; ".join(
        f"Dataset {n}: {_pct(r.accuracy)}"
        for n in (2, 3)
        if (r := ev.find_by_recipe(key, DETECTION_RECIPES[n], rule)) is not None
    )
    return f"; {others}" if others else ""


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
        return f" ({len(sev.alpha)} episodes)" if sev is not None and hit else ""
    punctured = int(np.sum(r.labels))
    return (
        f" ({len(r.labels)} episodes: {len(r.labels) - punctured} working, {punctured} punctured)"
    )


def write_report(ev: Evaluation, out: Path) -> Path:
    """`report.md`, `metrics.json`, `episode_scores.parquet` and the figures, into `out`
    (new or empty): written beside it and moved into place once whole, so a failure
    midway leaves no half report."""
    with folder_in_place(out, "report") as tmp:
        _write_report_files(ev, tmp)
    return out / "report.md"


def _write_report_files(ev: Evaluation, out: Path) -> None:
    figs = out / "figures"
    figs.mkdir()
    lines = _heading(ev) + _detector_table(ev) + _selections(ev)
    names = _detection_figures(ev, figs)
    severity_summary = None
    if ev.severity is not None:
        names += figures.severity_figures(ev.severity, figs)
        severity_summary = ev.severity.summary()
        lines += _severity_section(ev.severity, severity_summary)
    lines += ["## Figures", ""] + [f"![{n}](figures/{n})" for n in names] + [""]
    (out / "report.md").write_text("\n".join(lines), encoding="utf-8")
    _write_metrics(ev, out / "metrics.json", names, severity_summary)
    write_episode_scores(ev, out / EPISODE_SCORES)


def _heading(ev: Evaluation) -> list[str]:
    """The title, the simulated-rig note, the side-by-side table and what it compares."""
    lines = ["# Puncture detection: this run beside the paper", ""]
    if ev.simulated:
        lines += [SIMULATED_NOTE, ""]
    if ev.rig_profiles:
        named = ", ".join(f"`{n}` (sha256 `{h}`)" for n, h in ev.rig_profiles.items())
        lines += [f"Simulated rig profile: {named} (docs/simulator.md, section 9).", ""]
    lines += _calibration_note(ev)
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
    ]
    return lines


def calibrations(ev: Evaluation) -> dict[str, dict[str, float]]:
    """The statistics each calibrated rig profile of the run was fitted to, by profile
    name: for the built-in profiles (the sha256 the data names must be the built-in
    file's) whose provenance is a paper calibration (`punctures sim calibrate`)."""
    from punctures.recorder.sim.profiles import builtin_profiles, load_profile

    out: dict[str, dict[str, float]] = {}
    for name, sha256 in ev.rig_profiles.items():
        if name not in builtin_profiles():
            continue
        profile = load_profile(name)
        prov = profile.provenance
        if profile.sha256 == sha256 and prov is not None and prov.method == CALIBRATION_METHOD:
            out[name] = {str(k): float(v) for k, v in prov.targets.items()}
    return out


def _calibration_note(ev: Evaluation) -> list[str]:
    """Which numbers the rig was fitted to and which are its blind predictions."""
    lines: list[str] = []
    for name, targets in calibrations(ev).items():
        fitted = ", ".join(f"{k} {v:.4g}" for k, v in targets.items())
        lines += [
            f"**Calibration:** the rig profile `{name}` was fitted (`punctures sim calibrate`) "
            f"to the paper's Dataset 1 statistics only: {fitted} (accuracy, precision and "
            "recall by the paper's rule on Dataset 1's test split; the error ratio is "
            "punctured over working). The Dataset 1 rows of the paper's rule are therefore "
            "fits. Every other number (Datasets 2 and 3, the severity MSE, the deployable "
            "threshold's column and the detectors beyond the paper) is a **blind "
            "prediction** of the calibrated simulator: the calibration never read them. "
            "All are one campaign's, this run's seed: the seed draws the rig unit as well "
            "as the episodes, and one profile's Dataset 1 statistics move from seed to seed "
            f"by more than their test split's error; `punctures sim score --profile {name} "
            "--seeds 0-4` gives each seed's, their pool and their spread.",
            "",
        ]
    return lines


def _detector_table(ev: Evaluation) -> list[str]:
    """Every detector on every dataset under both rules, and what the extra detectors are."""
    lines = ["## Every detector, both rules", ""]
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
        f"`{DetectorKind.RESPONSE_RATIO}` is beyond the paper: a one-class detector on the ratio of the tip's motion after the "
        "deflation pulse to its motion after the inflation pulse (`pipeline/response.py`); "
        f"`/{WORKING_ONLY}` detectors use features selected from working episodes alone.",
        "",
    ]
    return lines


def _selections(ev: Evaluation) -> list[str]:
    """The features each selection method kept, once per method."""
    lines = ["## Feature selections", ""]
    seen = set()
    for t in ev.models.detectors:
        if t.selection is not None and t.selection.method not in seen:
            seen.add(t.selection.method)
            lines.append(
                f"- {t.selection.method}: " + ", ".join(f"`{n}`" for n in t.selection.names)
            )
    lines.append("")
    return lines


def _detection_figures(ev: Evaluation, figs: Path) -> list[str]:
    """The detection figures that have results, written into `figs`; their file names."""
    names: list[str] = []
    ae = detector_key(DetectorKind.AUTOENCODER, TTEST)

    def per_paper_dataset(key: str, rule: Rule) -> list[DetectionResult]:
        found = (ev.find_by_recipe(key, recipe, rule) for recipe in DETECTION_RECIPES.values())
        return [r for r in found if r is not None]

    confusion = per_paper_dataset(ae, PAPER)
    if confusion:
        names.append(
            figures.confusion_matrices(confusion, figs, "confusion_autoencoder_paper_rule.png")
        )
    confusion = per_paper_dataset(DetectorKind.RESPONSE_RATIO, DEPLOYABLE)
    if confusion:
        names.append(figures.confusion_matrices(confusion, figs, "confusion_response_ratio.png"))
    dataset1 = ev.built_from(DATASET1)
    d1 = [
        r
        for r in ev.detection
        if r.dataset == dataset1
        and r.rule == DEPLOYABLE
        and r.key.partition("/")[2] != WORKING_ONLY
    ]
    if d1:
        names.append(figures.accuracy_per_chamber(d1, figs, "accuracy_per_chamber_dataset1.png"))
    ae_d1 = ev.find_by_recipe(ae, DATASET1, DEPLOYABLE)
    if ae_d1 is not None:
        names.append(figures.score_distributions(ae_d1, figs, "reconstruction_errors_dataset1.png"))
    if ev.detection:
        names.append(figures.roc_curves(ev.detection, figs, "roc_curves.png"))
    return names


def _severity_section(severity: SeverityResult, summary: dict[str, Any]) -> list[str]:
    """The severity model's test MSE and its mean prediction per diameter."""
    lines = [
        "## Severity",
        "",
        f"Test MSE {summary['mse']:.4f} on `{severity.dataset}`.",
        "",
    ]
    lines += _table(
        ("diameter (mm)", "alpha label (mean)", "predicted (mean)"),
        [
            (d, f"{v['alpha_mean']:.3f}", f"{v['predicted_mean']:.3f}")
            for d, v in summary["per_diameter"].items()
        ],
    )
    lines.append("")
    return lines


def _write_metrics(
    ev: Evaluation, path: Path, names: list[str], severity_summary: dict[str, Any] | None
) -> None:
    """`metrics.json`: the side-by-side rows, every detection summary, severity, figures."""
    metrics_doc = {
        "code_version": __version__,
        "simulated": ev.simulated,
        "datasets": ev.datasets,
        "models": ev.models.dataset,
        "side_by_side": side_by_side_records(side_by_side(ev)),
        "calibration": {
            name: {"fitted": targets, "blind": "every other number"}
            for name, targets in calibrations(ev).items()
        },
        "detection": [r.summary() for r in ev.detection],
        "severity": severity_summary,
        "figures": [f"figures/{n}" for n in names],
    }
    path.write_text(json.dumps(metrics_doc, indent=2) + "\n", encoding="utf-8")


def write_episode_scores(ev: Evaluation, path: Path) -> None:
    """One row per (episode, detector, rule): score, threshold, decision, label; and the
    severity test episodes (alpha label and prediction) in the metadata. The viewer reads
    this to show each episode's error against its threshold (`score_table`)."""
    rows: dict[str, list[Any]] = {column: [] for column in SCORE_COLUMNS}
    for r in ev.detection:
        n = len(r.scores)
        rows["dataset"] += [r.dataset] * n
        rows["episode_id"] += list(r.episode_id)
        rows["chamber"] += r.chamber.tolist()
        rows["detector"] += [r.key] * n
        rows["rule"] += [r.rule] * n
        rows["score"] += r.scores.tolist()
        rows["threshold"] += [r.threshold] * n
        rows["predicted_punctured"] += r.predicted.tolist()
        rows["is_punctured"] += r.labels.tolist()
    severity = None
    if ev.severity is not None:
        s = ev.severity
        severity = {
            "dataset": s.dataset,
            "episode_id": list(map(str, s.episode_id)),
            "diameter_mm": s.diameter_mm.tolist(),
            "alpha": s.alpha.tolist(),
            "predicted": s.predicted.tolist(),
        }
    write_score_table(path, rows, __version__, severity)
