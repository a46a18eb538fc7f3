"""Trained models on disk, loadable without pickle.

A models folder holds `manifest.json` (what was trained, on which dataset version and
split checksums, with which configuration and code version), README.md (the model card
for people and model hubs, `model_card`) and, per model, a JSON card plus its weights. Each model writes and reads its own weights (`Detector.save_state`,
`load_state`, and the same pair on `SeverityModel`: scikit-learn estimators as skops files
loaded with an explicit list of trusted types, torch and array state as safetensors); a
detector card's `kind` names the class that reads it, so this module knows no model type's
state. Nothing here calls pickle.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from punctures import __version__
from punctures.errors import InvalidInput
from punctures.pipeline.detectors import detector_class
from punctures.pipeline.features import FEATURE_NAMES, FeatureConventions
from punctures.pipeline.kinds import FeatureSet
from punctures.pipeline.model_card import README, model_card
from punctures.pipeline.selection import Selection
from punctures.pipeline.severity import SeverityModel
from punctures.pipeline.signals import Preparation
from punctures.pipeline.state_files import read_json, write_json
from punctures.pipeline.training import (
    OWN_FEATURES,
    TrainConfig,
    TrainedDetector,
    deployable_thresholds,
)
from punctures.validate import path_inside

# 2: detector cards name their `kind`; every detector's state holds its `offset_` and
# training scores (written by the detector itself)
FORMAT_VERSION = 2
SEVERITY_STEM = "severity"


@dataclass
class ModelSet:
    """Everything `punctures train` writes and `evaluate` / `diagnose` read."""

    config: TrainConfig
    detectors: list[TrainedDetector]
    severity: SeverityModel | None = None
    dataset: dict[str, Any] = field(default_factory=dict)  # name, version, split sha256s
    code_version: str = __version__

    def detector(self, key: str) -> TrainedDetector:
        for d in self.detectors:
            if d.key == key:
                return d
        raise InvalidInput(
            "detector",
            f"{key!r} not in the models; have {', '.join(d.key for d in self.detectors)}",
        )


def _file_stem(key: str) -> str:
    return key.replace("/", "__")


def _detector_card(t: TrainedDetector, models: ModelSet, out: Path) -> dict[str, Any]:
    """Write one detector's state (the detector does) and return its card."""
    stem = _file_stem(t.key)
    det = t.detector
    weights = det.save_state(out, stem)
    training = -det.train_scores_  # the training episodes' anomaly scores
    return {
        "key": t.key,
        "kind": str(det.kind),
        "feature_set": t.feature_set,
        "features": list(t.feature_names),
        "selection": t.selection.to_dict() if t.selection else None,
        # scikit-learn's `feature_names_in_`, when the detector was fitted with names
        "feature_names_in": (
            list(det.feature_names_in_) if hasattr(det, "feature_names_in_") else None
        ),
        "thresholds": {
            "deployable": t.threshold,
            "boundary": det.anomaly_threshold() if det.own_boundary else None,
        },
        "params": det.get_params(),
        "training_scores": {"mean": float(training.mean()), "max": float(training.max())},
        "training_metrics": t.metrics,
        "dataset": models.dataset,
        "code_version": models.code_version,
        "weights": weights,
    }


def save_models(models: ModelSet, out: Path) -> None:
    deployable_thresholds(models.detectors)  # refused before anything is written
    out.mkdir(parents=True, exist_ok=True)
    cards = []
    for t in models.detectors:
        name = f"{_file_stem(t.key)}.json"
        write_json(out / name, _detector_card(t, models, out))
        cards.append(name)
    severity_card = None
    if models.severity is not None:
        severity_card = f"{SEVERITY_STEM}.json"
        card = models.severity.save_state(out, SEVERITY_STEM) | {
            "dataset": models.dataset,
            "code_version": models.code_version,
            "weights": [f"{SEVERITY_STEM}.state.safetensors"],
        }
        write_json(out / severity_card, card)
    manifest = {
        "format_version": FORMAT_VERSION,
        "code_version": models.code_version,
        "feature_names": list(FEATURE_NAMES),
        "config": models.config.to_dict(),
        "dataset": models.dataset,
        "detectors": cards,
        "severity": severity_card,
    }
    write_json(out / "manifest.json", manifest)
    tmp = out / f"{README}.tmp"
    tmp.write_text(model_card(models), encoding="utf-8")
    tmp.replace(out / README)


def _config_from(data: dict[str, Any]) -> TrainConfig:
    rest: dict[str, Any] = {
        k: (tuple(v) if isinstance(v, list) else v)
        for k, v in data.items()
        if k not in ("preparation", "conventions")
    }
    return TrainConfig(
        preparation=Preparation(**data["preparation"]),
        conventions=FeatureConventions(**data["conventions"]),
        **rest,
    )


def _card_path(folder: Path, name: Any) -> Path:
    """A card the manifest names, which must lie in the models folder."""
    return path_inside(
        folder, name, str(folder / "manifest.json"), "models folder", "retrain the models"
    )


def _load_detector(folder: Path, card_name: str) -> TrainedDetector:
    """One detector from its card: the class its `kind` names loads its own state."""
    card = read_json(_card_path(folder, card_name))
    where = str(folder / card_name)
    try:
        key, kind, feature_set = card["key"], card["kind"], card["feature_set"]
        threshold = float(card["thresholds"]["deployable"])
        params, selection = card.get("params", {}), card.get("selection")
        fitted_names = card.get("feature_names_in")
        names = None if fitted_names is None else [str(n) for n in fitted_names]
        metrics = {
            str(k): None if v is None else float(v)
            for k, v in card.get("training_metrics", {}).items()
        }
    except (KeyError, TypeError, ValueError, AttributeError) as err:
        raise InvalidInput(where, f"detector card unreadable ({err})") from None
    if not isinstance(key, str) or not math.isfinite(threshold):
        raise InvalidInput(where, "detector card unreadable (its key or threshold)")
    detector = detector_class(kind, where).load_state(folder, _file_stem(key), params, names)
    if feature_set not in {str(f) for f in FeatureSet}:
        raise InvalidInput(where, f"unknown feature set {feature_set!r}; retrain the models")
    feature_set = FeatureSet(feature_set)
    chosen = Selection.from_dict(selection) if selection else None
    if chosen is None and feature_set == FeatureSet.PAPER60:
        raise InvalidInput(where, "a detector on the sixty features has no selection in its card")
    n = len(chosen.indices) if chosen else len(OWN_FEATURES[feature_set])
    if detector.n_features_in_ != n:
        raise InvalidInput(
            where,
            f"the state reads {detector.n_features_in_} features, the card selects {n}; "
            "retrain the models",
        )
    return TrainedDetector(key, detector, feature_set, chosen, threshold, metrics)


def load_models(folder: Path) -> ModelSet:
    """Read a models folder; a folder from another feature set or format is refused."""
    folder = Path(folder)
    if not folder.is_dir():
        raise InvalidInput(str(folder), "models folder not found")
    manifest = read_json(folder / "manifest.json")
    if manifest.get("format_version") != FORMAT_VERSION:
        raise InvalidInput(
            str(folder),
            f"models format {manifest.get('format_version')!r}, this toolkit reads {FORMAT_VERSION}",
        )
    if manifest.get("feature_names") != list(FEATURE_NAMES):
        raise InvalidInput(
            str(folder),
            "the models were trained on another feature set; retrain them with `punctures train`",
        )
    try:
        config = _config_from(manifest["config"])
    except (KeyError, TypeError) as err:
        raise InvalidInput(
            str(folder / "manifest.json"), f"configuration unreadable ({err})"
        ) from None
    names = manifest.get("detectors")
    if not isinstance(names, list):
        raise InvalidInput(str(folder / "manifest.json"), "has no list of detector cards")
    detectors = [_load_detector(folder, name) for name in names]
    severity = None
    if manifest.get("severity"):
        card = read_json(_card_path(folder, manifest["severity"]))
        severity = SeverityModel.load_state(folder, SEVERITY_STEM, card)
    return ModelSet(
        config,
        detectors,
        severity,
        manifest.get("dataset", {}),
        manifest.get("code_version", "unknown"),
    )


__all__ = ["ModelSet", "load_models", "save_models"]
