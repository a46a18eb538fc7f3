"""The report's PNG figures (matplotlib, no display needed)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from sklearn import metrics

from punctures.pipeline.evaluation import DetectionResult, SeverityResult
from punctures.pipeline.thresholds import Rule

SIM_NOTE = "simulated rig: simulator results"


def _save(fig, path: Path) -> str:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path.name


def confusion_matrices(results: list[DetectionResult], out: Path, name: str) -> str:
    fig, axes = plt.subplots(1, len(results), figsize=(3.2 * len(results), 3.2), squeeze=False)
    for ax, r in zip(axes[0], results, strict=True):
        cm = metrics.confusion_matrix(r.labels, r.predicted, labels=[False, True])
        ax.imshow(cm, cmap="Blues")
        for (i, j), v in np.ndenumerate(cm):
            ax.text(j, i, str(v), ha="center", va="center", color="black")
        ax.set_xticks([0, 1], ["working", "punctured"])
        ax.set_yticks([0, 1], ["working", "punctured"])
        ax.set_xlabel("predicted")
        ax.set_ylabel("true")
        ax.set_title(f"{r.dataset}\n{r.key}, {r.rule}", fontsize=8)
    fig.suptitle(SIM_NOTE, fontsize=7)
    return _save(fig, out / name)


def accuracy_per_chamber(results: list[DetectionResult], out: Path, name: str) -> str:
    fig, ax = plt.subplots(figsize=(7, 3.5))
    width = 0.8 / max(len(results), 1)
    for k, r in enumerate(results):
        chambers = np.unique(r.chamber)
        acc = [
            metrics.accuracy_score(r.labels[r.chamber == c], r.predicted[r.chamber == c])
            for c in chambers
        ]
        ax.bar(chambers + (k - len(results) / 2) * width, acc, width, label=f"{r.key} ({r.rule})")
    ax.set_xlabel("chamber")
    ax.set_ylabel("accuracy")
    ax.set_ylim(0, 1.05)
    ax.set_title(f"accuracy per chamber, {results[0].dataset} ({SIM_NOTE})", fontsize=9)
    ax.legend(fontsize=6, loc="lower left")
    return _save(fig, out / name)


def score_distributions(result: DetectionResult, out: Path, name: str) -> str:
    fig, ax = plt.subplots(figsize=(6, 3.5))
    s = np.maximum(result.scores, 1e-6)
    bins = np.logspace(np.log10(s.min()), np.log10(s.max()), 40).tolist()  # edges, as typed
    ax.hist(
        s[~result.labels],
        bins=bins,
        alpha=0.6,
        label=f"working (mean {s[~result.labels].mean():.2f})",
    )
    ax.hist(
        s[result.labels],
        bins=bins,
        alpha=0.6,
        label=f"punctured (mean {s[result.labels].mean():.2f})",
    )
    ax.set_xscale("log")
    ax.set_xlabel("reconstruction error (standardised feature space)")
    ax.set_ylabel("episodes")
    ax.set_title(f"{result.key}, {result.dataset} ({SIM_NOTE})", fontsize=9)
    ax.legend(fontsize=8)
    return _save(fig, out / name)


def roc_curves(results: list[DetectionResult], out: Path, name: str) -> str:
    datasets = sorted({r.dataset for r in results})
    fig, axes = plt.subplots(1, len(datasets), figsize=(4 * len(datasets), 3.8), squeeze=False)
    for ax, ds in zip(axes[0], datasets, strict=True):
        for r in (r for r in results if r.dataset == ds and r.rule == Rule.DEPLOYABLE):
            if len(np.unique(r.labels)) < 2:
                continue
            fpr, tpr, _ = metrics.roc_curve(r.labels, r.scores)
            ax.plot(fpr, tpr, label=f"{r.key} (AUC {metrics.auc(fpr, tpr):.3f})")
        ax.plot([0, 1], [0, 1], "k:", lw=0.8)
        ax.set_xlabel("false positive rate")
        ax.set_ylabel("true positive rate")
        ax.set_title(ds, fontsize=9)
        ax.legend(fontsize=6, loc="lower right")
    fig.suptitle(SIM_NOTE, fontsize=7)
    return _save(fig, out / name)


def severity_figures(result: SeverityResult, out: Path) -> list[str]:
    names = []
    fig, ax = plt.subplots(figsize=(5, 3.5))
    diameters = np.unique(result.diameter_mm)
    ax.boxplot(
        [result.alpha[result.diameter_mm == d] for d in diameters], positions=range(len(diameters))
    )
    ax.set_xticks(range(len(diameters)), [f"{d:g}" for d in diameters])
    ax.set_xlabel("puncture diameter (mm)")
    ax.set_ylabel("alpha (from pressure)")
    ax.set_title(f"severity label against diameter ({SIM_NOTE})", fontsize=9)
    names.append(_save(fig, out / "alpha_vs_diameter.png"))

    fig, ax = plt.subplots(figsize=(4.2, 4))
    sc = ax.scatter(result.alpha, result.predicted, c=result.diameter_mm, cmap="viridis", s=14)
    ax.plot([0, 1], [0, 1], "k:", lw=0.8)
    ax.set_xlabel("alpha (label)")
    ax.set_ylabel("predicted severity (IMU)")
    ax.set_title(f"MSE {np.mean((result.predicted - result.alpha) ** 2):.4f}", fontsize=9)
    fig.colorbar(sc, label="diameter (mm)")
    names.append(_save(fig, out / "severity_predicted_vs_true.png"))

    z = result.features - result.features.mean(axis=0)
    _, _, vt = np.linalg.svd(z, full_matrices=False)
    pcs = z @ vt[:2].T
    fig, ax = plt.subplots(figsize=(4.6, 4))
    for d in diameters:
        sel = result.diameter_mm == d
        ax.scatter(pcs[sel, 0], pcs[sel, 1], s=12, label=f"{d:g} mm")
    ax.set_xlabel("PC 1")
    ax.set_ylabel("PC 2")
    ax.set_title(f"severity features, first two principal components ({SIM_NOTE})", fontsize=8)
    ax.legend(fontsize=7)
    names.append(_save(fig, out / "severity_pca.png"))
    return names
