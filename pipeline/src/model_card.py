"""The model card of a models folder: README.md, in the form Hugging Face and skops use.

`punctures train` writes one folder of several detectors (and the severity model) trained
on one dataset version; its README.md says, for people and for a model hub: which data
(dataset version, split, each split's sha256, the rig kind: results on simulated data are
simulator results), which features each detector reads, its deployable threshold, the
training split's metrics at that threshold, the intended use and the limits. The sections
and tables are built with skops' card support (`skops.card.Card`, a pinned dependency);
the YAML header for a hub is added here, since skops writes none without
`huggingface_hub`. Test-set results are `punctures evaluate`'s, not the card's: they
depend on the evaluation set-up, which training does not know.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from skops.card import Card

from punctures.pipeline.features import FEATURE_NAMES
from punctures.pipeline.training import TRAINING_METRICS, TrainedDetector
from punctures.yamlio import dump_yaml

if TYPE_CHECKING:
    from punctures.pipeline.model_store import ModelSet

README = "README.md"


def _rig_note(kinds: list[str] | None) -> str:
    if not kinds:
        return (
            "The rig the training data came from is not recorded in these models: treat "
            "every number here as a simulator result until shown otherwise."
        )
    if "sim" in kinds:
        return (
            "The training data include episodes recorded on the **simulated rig** (rig kind "
            f"{', '.join(kinds)}): every number on this card is a simulator result, not a "
            "result on a real actuator."
        )
    return f"The training data were recorded on rig kinds {', '.join(kinds)}."


def _data_section(models: ModelSet) -> str:
    info = models.dataset
    lines = [
        f"Dataset version `{info.get('ref', 'unknown')}`, split `{info.get('split', 'unknown')}`; "
        f"IMU rate {info.get('imu_rate_hz', 'unknown')} Hz (a rig must match it to use "
        "these models online).",
        "",
    ]
    for split, sha in sorted(info.get("splits_sha256", {}).items()):
        lines.append(f"- split `{split}`: sha256 `{sha}`")
    severity = info.get("severity")
    if isinstance(severity, dict):
        lines.append(f"- severity model: `{severity.get('ref')}`, split `{severity.get('split')}`")
        for split, sha in sorted(severity.get("splits_sha256", {}).items()):
            lines.append(f"  - split `{split}`: sha256 `{sha}`")
    lines += ["", _rig_note(info.get("rig_kinds"))]
    return "\n".join(lines)


def _fmt(value: float | None) -> str:
    return "-" if value is None else f"{value:.4g}"


def _detector_table(detectors: list[TrainedDetector]) -> dict[str, list[str]]:
    table: dict[str, list[str]] = {
        "detector": [],
        "kind": [],
        "features": [],
        "deployable threshold": [],
        **{name: [] for name in TRAINING_METRICS},
    }
    for t in detectors:
        names = list(getattr(t.detector, "feature_names_in_", []))
        table["detector"].append(f"`{t.key}`")
        table["kind"].append(str(t.detector.kind))
        table["features"].append(f"{len(names)}: {', '.join(names)}")
        threshold = "-" if t.threshold is None else f"{t.threshold:.6g}"
        table["deployable threshold"].append(threshold)
        for name in TRAINING_METRICS:
            table[name].append(_fmt(t.metrics.get(name)))
    return table


def model_card(models: ModelSet) -> str:
    """The README.md text of a models folder."""
    info = models.dataset
    header: dict[str, Any] = {
        "library_name": "scikit-learn",
        "tags": ["anomaly-detection", "puncture-detection", "soft-robotics", "skops", "torch"],
        "datasets": [info["ref"]] if "ref" in info else [],
        "model_format": "skops and safetensors (no pickle)",
    }
    card = Card(model=None, template=None, model_diagram=False)
    card.add(
        **{
            "Model description": (
                f"Puncture detectors for a multi-chamber pneumatic soft actuator, trained by "
                f"softbot-punctures `{models.code_version}` (models format, `manifest.json`). "
                "Each detector is fitted on working episodes only (one-class) and scores an "
                "episode's IMU response to one chamber's inflation: higher means more likely "
                "punctured; at or above its deployable threshold the chamber is called "
                "punctured."
            ),
            "Model description/Training data": _data_section(models),
            "Model description/Features": (
                f"Detectors on the paper's features pick {models.config.n_features} of the "
                f"{len(FEATURE_NAMES)} window features (their names are each detector's "
                "`feature_names_in_`, below and in its JSON card); the response-ratio "
                "detector reads its own two. Signals are low-pass filtered and segmented "
                "from the executed valve events (configuration in `manifest.json`)."
            ),
            "Model description/Thresholds": (
                f"The deployable threshold is the {models.config.quantile:g} quantile of the "
                f"out-of-fold scores ({models.config.folds} folds, stratified by chamber) of "
                "the working training episodes: fixed, from training data alone. The paper's "
                "batch-relative rule is applied by `punctures evaluate`, not stored here."
            ),
        }
    )
    card.add_table(
        folded=False,
        description="Per detector: its features, threshold and the training split's metrics.",
        **{"Model description/Detectors": _detector_table(models.detectors)},
    )
    card.add_metrics(
        description=(
            "Metrics on the training split, at each detector's deployable threshold: "
            + "; ".join(f"`{k}`: {v}" for k, v in TRAINING_METRICS.items())
            + ". Test-set results: `punctures evaluate` writes them to metrics.json."
        ),
        **{
            f"{t.key} {name}": _fmt(t.metrics.get(name))
            for t in models.detectors
            for name in TRAINING_METRICS
        },
    )
    card.add(
        **{
            "Intended uses & limitations": (
                "For research on puncture detection with this toolkit's rig and recordings: "
                "`punctures evaluate` on held-out dataset versions, `punctures diagnose` on "
                "a rig of the same IMU rate and actuator."
            ),
            "Intended uses & limitations/Limits": (
                "- Trained on one actuator design, one IMU placement and one rig profile; "
                "another actuator, mounting or rate needs new training data.\n"
                "- One-class: the thresholds assume the working episodes of training look "
                "like the working episodes in use; a changed load, contact or supply "
                "pressure raises false alarms.\n"
                "- Not a safety function: a missed puncture is possible at any threshold.\n"
                f"- {_rig_note(info.get('rig_kinds'))}"
            ),
            "How to load": (
                "`punctures.pipeline.load_models(FOLDER)` (the command line: `punctures "
                "evaluate FOLDER --on NAME@VERSION`). scikit-learn estimators are skops files "
                "loaded with an explicit list of trusted types, torch and array state "
                "safetensors; nothing is unpickled."
            ),
        }
    )
    if models.severity is not None:
        sev = models.severity
        card.add(
            **{
                "Severity model": (
                    "Estimates a punctured chamber's hole size (its severity, from the "
                    f"pressure return time t0) from {len(sev.selection.names)} IMU features "
                    f"({', '.join(sev.selection.names)}); trained on "
                    f"`{(info.get('severity') or {}).get('ref', 'unknown')}`."
                )
            }
        )
    return "---\n" + dump_yaml(header) + "---\n" + card.render() + "\n"


__all__ = ["README", "model_card"]
