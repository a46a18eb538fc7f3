"""Trained models on disk, loadable without pickle.

A models folder holds `manifest.json` (what was trained, on which dataset version and
split checksums, with which configuration and code version) and, per model, a JSON card
plus its weights: scikit-learn estimators as skops files (loaded with an explicit list
of trusted types), torch and array state as safetensors. Nothing here calls pickle.
"""

from __future__ import annotations

import json
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import skops.io as sio
from safetensors.numpy import load_file as load_arrays
from safetensors.numpy import save_file as save_arrays
from safetensors.torch import load_file as load_tensors
from safetensors.torch import save_file as save_tensors

from punctures import __version__
from punctures.errors import InvalidInput
from punctures.pipeline.detectors import (
    AutoencoderDetector,
    AutoencoderNet,
    Detector,
    IsolationForestDetector,
    OneClassSVMDetector,
    ResponseRatioDetector,
)
from punctures.pipeline.features import FEATURE_NAMES, FeatureConventions
from punctures.pipeline.response import RESPONSE_FEATURE_NAMES
from punctures.pipeline.selection import Selection
from punctures.pipeline.severity import SeverityModel
from punctures.pipeline.signals import Preparation
from punctures.pipeline.training import TrainConfig, TrainedDetector

FORMAT_VERSION = 1
# The only non-builtin types the skops files may contain (the isolation forest's trees).
TRUSTED_SKOPS_TYPES = ["sklearn.tree._tree.Tree"]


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


def _write_json(path: Path, data: Any) -> None:
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps(data, indent=2, sort_keys=False) + "\n", encoding="utf-8")
    tmp.replace(path)


def save_models(models: ModelSet, out: Path) -> None:
    out.mkdir(parents=True, exist_ok=True)
    cards = []
    for t in models.detectors:
        stem = _file_stem(t.key)
        det = t.detector
        arrays = {"mean": det.mean_, "scale": det.scale_}
        card: dict[str, Any] = {
            "key": t.key,
            "type": det.name,
            "feature_set": t.feature_set,
            "features": list(t.selection.names) if t.selection else list(RESPONSE_FEATURE_NAMES),
            "selection": t.selection.to_dict() if t.selection else None,
            "thresholds": {"deployable": t.threshold, "boundary": getattr(det, "boundary_", None)},
            "params": {
                k: v for k, v in vars(det).items() if not k.endswith("_") and not k.startswith("_")
            },
            "training_scores": {
                "mean": float(det.decision_scores_.mean()),
                "max": float(det.decision_scores_.max()),
            },
            "dataset": models.dataset,
            "code_version": models.code_version,
            "weights": [],
        }
        if isinstance(det, (OneClassSVMDetector, IsolationForestDetector)):
            sio.dump(det.estimator_, out / f"{stem}.skops")
            card["weights"].append(f"{stem}.skops")
        elif isinstance(det, AutoencoderDetector):
            state = {k: v.contiguous() for k, v in det.net_.state_dict().items()}
            save_tensors(state, str(out / f"{stem}.net.safetensors"))
            card["weights"].append(f"{stem}.net.safetensors")
        elif isinstance(det, ResponseRatioDetector):
            arrays |= {"median": det.median_, "spread": det.spread_}
        save_arrays(
            {k: np.ascontiguousarray(v, dtype=np.float64) for k, v in arrays.items()},
            str(out / f"{stem}.state.safetensors"),
        )
        card["weights"].append(f"{stem}.state.safetensors")
        _write_json(out / f"{stem}.json", card)
        cards.append(f"{stem}.json")
    severity_card = None
    if models.severity is not None:
        s = models.severity
        save_arrays(
            {
                "mean": s.mean_,
                "scale": s.scale_,
                "coef": s.coef_,
                "intercept": np.array([s.intercept_]),
            },
            str(out / "severity.state.safetensors"),
        )
        severity_card = "severity.json"
        _write_json(
            out / severity_card,
            {
                "type": "tanh-perceptron",
                "features": list(s.selection.names),
                "selection": s.selection.to_dict(),
                "t0": {
                    "tolerance_kpa": s.tolerance_kpa,
                    "t_min_s": s.t_min_,
                    "t_max_s": s.t_max_,
                    "medians_s": {f"{k:g}": v for k, v in s.t0_medians_.items()},
                },
                "params": {"n_features": s.n_features, "ridge": s.ridge},
                "dataset": models.dataset,
                "code_version": models.code_version,
                "weights": ["severity.state.safetensors"],
            },
        )
    manifest = {
        "format_version": FORMAT_VERSION,
        "code_version": models.code_version,
        "feature_names": list(FEATURE_NAMES),
        "config": models.config.to_dict(),
        "dataset": models.dataset,
        "detectors": cards,
        "severity": severity_card,
    }
    _write_json(out / "manifest.json", manifest)


def _read_json(path: Path) -> dict[str, Any]:
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise InvalidInput(
            str(path), "missing; is this a folder written by `punctures train`?"
        ) from None
    except (json.JSONDecodeError, UnicodeDecodeError):
        raise InvalidInput(str(path), "is not valid JSON") from None


def _load_skops(path: Path) -> Any:
    try:
        untrusted = sio.get_untrusted_types(file=path)
    except (zipfile.BadZipFile, OSError, ValueError, KeyError):
        raise InvalidInput(
            str(path), "is not a skops model file (pickles are never loaded)"
        ) from None
    unexpected = [t for t in untrusted if t not in TRUSTED_SKOPS_TYPES]
    if unexpected:
        raise InvalidInput(
            str(path), f"contains types this toolkit does not trust: {', '.join(unexpected)}"
        )
    return sio.load(path, trusted=TRUSTED_SKOPS_TYPES)


def _load_safetensors(path: Path, torch_tensors: bool = False) -> dict[str, Any]:
    try:
        return load_tensors(str(path)) if torch_tensors else load_arrays(str(path))
    except FileNotFoundError:
        raise InvalidInput(str(path), "missing from the models folder") from None
    except Exception:  # safetensors raises its own error types for a foreign file
        raise InvalidInput(
            str(path), "is not a safetensors file (pickles are never loaded)"
        ) from None


def _config_from(data: dict[str, Any]) -> TrainConfig:
    return TrainConfig(
        preparation=Preparation(**data["preparation"]),
        conventions=FeatureConventions(**data["conventions"]),
        **{
            k: (tuple(v) if isinstance(v, list) else v)
            for k, v in data.items()
            if k not in ("preparation", "conventions")
        },
    )


def load_models(folder: Path) -> ModelSet:
    """Read a models folder; a folder from another feature set or format is refused."""
    folder = Path(folder)
    if not folder.is_dir():
        raise InvalidInput(str(folder), "models folder not found")
    manifest = _read_json(folder / "manifest.json")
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
    detectors = []
    for name in manifest["detectors"]:
        card = _read_json(folder / name)
        stem = _file_stem(card["key"])
        state = _load_safetensors(folder / f"{stem}.state.safetensors")
        det: Detector
        params = card.get("params", {})
        if card["type"] in ("ocsvm", "iforest"):
            det = (OneClassSVMDetector if card["type"] == "ocsvm" else IsolationForestDetector)(
                **params
            )
            det.estimator_ = _load_skops(folder / f"{stem}.skops")
            det.boundary_ = card["thresholds"]["boundary"]
        elif card["type"] == "autoencoder":
            det = AutoencoderDetector(**{**params, "hidden": tuple(params.get("hidden", ()))})
            net = AutoencoderNet(len(state["mean"]), det.hidden).double()
            try:
                net.load_state_dict(
                    _load_safetensors(folder / f"{stem}.net.safetensors", torch_tensors=True)
                )
            except RuntimeError:
                raise InvalidInput(
                    str(folder / f"{stem}.net.safetensors"),
                    "weights do not match the autoencoder's architecture",
                ) from None
            det.net_ = net.eval()
            det.boundary_ = None
        elif card["type"] == "response-ratio":
            det = ResponseRatioDetector()
            det.median_, det.spread_ = state["median"], state["spread"]
            det.boundary_ = None
        else:
            raise InvalidInput(str(folder / name), f"unknown model type {card['type']!r}")
        det.mean_, det.scale_ = state["mean"], state["scale"]
        det.n_features_in_ = len(state["mean"])
        selection = Selection.from_dict(card["selection"]) if card.get("selection") else None
        detectors.append(
            TrainedDetector(
                card["key"],
                det,
                card["feature_set"],
                selection,
                float(card["thresholds"]["deployable"]),
            )
        )
    severity = None
    if manifest.get("severity"):
        card = _read_json(folder / manifest["severity"])
        state = _load_safetensors(folder / "severity.state.safetensors")
        severity = SeverityModel(tolerance_kpa=card["t0"]["tolerance_kpa"], **card["params"])
        severity.selection_ = Selection.from_dict(card["selection"])
        severity.mean_, severity.scale_, severity.coef_ = (
            state["mean"],
            state["scale"],
            state["coef"],
        )
        severity.intercept_ = float(state["intercept"][0])
        severity.t_min_, severity.t_max_ = card["t0"]["t_min_s"], card["t0"]["t_max_s"]
        severity.t0_medians_ = {float(k): v for k, v in card["t0"]["medians_s"].items()}
    return ModelSet(
        config,
        detectors,
        severity,
        manifest.get("dataset", {}),
        manifest.get("code_version", "unknown"),
    )


__all__ = ["ModelSet", "load_models", "save_models"]
