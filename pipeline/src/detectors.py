"""Puncture detectors under scikit-learn's outlier-detector contract.

Every detector is fitted on working (normal) episodes only and behaves as scikit-learn's
`OneClassSVM` and `IsolationForest` do:

- its parameters are exactly its `__init__` keywords, stored as given (`get_params`,
  `set_params` and `sklearn.base.clone` work); nothing is computed in `__init__`;
- learned state ends in `_` and is set by `fit` (and restored by `load_state`);
  `feature_names_in_` when fitted with names (a DataFrame's string columns, or
  `feature_names=`), and a DataFrame scored later must have those columns;
- `score_samples(X)`: higher = more normal; `decision_function(X)` = `score_samples(X)`
  minus the learned `offset_`, positive for inliers; `predict(X)`: +1 inlier, -1 outlier
  (a decision of 0 or below is an outlier, as libsvm's).

The pipeline works with anomaly scores (higher = more likely punctured; for the
autoencoder the reconstruction error, the paper's score) and takes them from one place,
`anomaly_score(X)` = `-score_samples(X)`; `anomaly_threshold()` = `-offset_` is the
anomaly score from which `predict` says outlier. The threshold rules that turn anomaly
scores into decisions live in `thresholds.py`.

`offset_` is the one-class SVM's and the isolation forest's own decision boundary (the
underlying estimator's `offset_`; `own_boundary` is true and the paper's rule uses it);
the other detectors take the `contamination` quantile of their training scores.

Inputs are standardised with the training data's mean and standard deviation. Each
detector saves and loads its own state (`save_state`, `load_state`): its parameters are
`get_params()`, kept as JSON in the card the model store writes; arrays and torch
weights go to safetensors, scikit-learn estimators to skops. `DETECTORS` maps each
`DetectorKind` to its class: a new detector is a class and its `@register`.
"""

from __future__ import annotations

import itertools
from abc import ABC, abstractmethod
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, ClassVar, Self, TypeVar

import numpy as np
import torch
from sklearn.base import BaseEstimator, OutlierMixin
from sklearn.ensemble import IsolationForest
from sklearn.exceptions import NotFittedError
from sklearn.svm import OneClassSVM

from punctures.errors import InvalidInput
from punctures.pipeline.kinds import DetectorKind, FeatureSet
from punctures.pipeline.packed_forest import PackedForest
from punctures.pipeline.state_files import (
    check_shapes,
    load_arrays,
    load_skops,
    load_tensors,
    save_arrays,
    save_skops,
    save_tensors,
)


class Detector(OutlierMixin, BaseEstimator, ABC):
    """fit on working episodes, score, decide; subclasses give the method."""

    kind: ClassVar[DetectorKind]
    # True when `offset_` is the method's own decision boundary (the paper's rule uses it)
    own_boundary: ClassVar[bool] = False
    # the features it reads: training and evaluation choose its inputs by this
    feature_set: ClassVar[FeatureSet] = FeatureSet.PAPER60
    # the arrays of `<stem>.state.safetensors` every detector writes, then its own
    _COMMON_STATE: ClassVar[tuple[str, ...]] = ("mean", "scale", "offset", "train_scores")
    state_arrays: ClassVar[tuple[str, ...]] = ()
    feature_arrays: ClassVar[tuple[str, ...]] = ()  # of `state_arrays`: one value per feature

    mean_: np.ndarray
    scale_: np.ndarray
    offset_: float
    train_scores_: np.ndarray  # score_samples of the training episodes
    n_features_in_: int
    feature_names_in_: np.ndarray  # object array of str, only when fitted with names

    def fit(
        self,
        X: np.ndarray,
        punctured: np.ndarray | None = None,
        *,
        feature_names: Sequence[str] | None = None,
    ) -> Self:
        """Fit on working episodes. `punctured` (if given) must be all false: a detector
        that saw a punctured episode while fitting would not be a one-class detector.
        The features' names are X's columns when X is a DataFrame with string column
        names (scikit-learn's rule), else `feature_names`."""
        names = _column_names(X) if feature_names is None else [str(n) for n in feature_names]
        X = np.asarray(X, dtype=np.float64)
        if punctured is not None and np.asarray(punctured, dtype=bool).any():
            raise ValueError(
                f"{self.kind}: fit received {int(np.sum(punctured))} punctured episodes; fit on working ones only"
            )
        if X.ndim != 2 or len(X) < 2:
            raise InvalidInput(
                "training data", f"{self.kind} needs a 2-D array of at least 2 working episodes"
            )
        self.n_features_in_ = X.shape[1]
        self._set_feature_names(names)
        self.mean_ = X.mean(axis=0)
        scale = X.std(axis=0)
        self.scale_ = np.where(scale > 0, scale, 1.0)
        Z = self._standardise(X)
        self.offset_ = self._fit(Z)
        self.train_scores_ = self._score_samples(Z)
        return self

    def score_samples(self, X: np.ndarray) -> np.ndarray:
        """Normality, higher = more like the working training episodes."""
        return self._score_samples(self._standardise(self._checked(X)))

    def decision_function(self, X: np.ndarray) -> np.ndarray:
        """`score_samples` minus `offset_`: positive for inliers, 0 or below for outliers."""
        return self.score_samples(X) - self.offset_

    def predict(self, X: np.ndarray) -> np.ndarray:
        """+1 for an inlier (working), -1 for an outlier (punctured)."""
        return np.where(self.decision_function(X) > 0, 1, -1)

    def anomaly_score(self, X: np.ndarray) -> np.ndarray:
        """The pipeline's score, higher = more likely punctured: `-score_samples(X)`."""
        return -self.score_samples(X)

    def anomaly_threshold(self) -> float:
        """The anomaly score at and above which `predict` says outlier: `-offset_`."""
        self._check_fitted()
        return -self.offset_

    def _check_fitted(self) -> None:
        if not hasattr(self, "offset_"):
            raise NotFittedError(f"{self.kind}: not fitted; call fit (or load_state) first")

    def _set_feature_names(self, names: Sequence[str] | None) -> None:
        if names is None:
            self.__dict__.pop("feature_names_in_", None)
            return
        if len(names) != self.n_features_in_:
            raise InvalidInput(
                "feature names", f"{len(names)} names for {self.n_features_in_} features"
            )
        self.feature_names_in_ = np.asarray(list(names), dtype=object)

    def _checked(self, X: np.ndarray) -> np.ndarray:
        self._check_fitted()
        names = _column_names(X)
        known = getattr(self, "feature_names_in_", None)
        if names is not None and known is not None and names != known.tolist():
            raise InvalidInput(
                "features",
                f"{self.kind} was fitted on the columns {', '.join(known)}; got {', '.join(names)}",
            )
        X = np.asarray(X, dtype=np.float64)
        if X.ndim != 2 or X.shape[1] != self.n_features_in_:
            raise InvalidInput(
                "features",
                f"{self.kind} was fitted on {self.n_features_in_} features, got shape {X.shape}",
            )
        return X

    def _standardise(self, X: np.ndarray) -> np.ndarray:
        Z: np.ndarray = (X - self.mean_) / self.scale_
        return Z

    @abstractmethod
    def _fit(self, Z: np.ndarray) -> float:
        """Learn from standardised working episodes; return `offset_`."""

    @abstractmethod
    def _score_samples(self, Z: np.ndarray) -> np.ndarray: ...

    # -- on disk -------------------------------------------------------------------------

    def save_state(self, folder: Path, stem: str) -> list[str]:
        """Write the learned state as `<stem>.*` files in `folder`; returns their names.
        The parameters are not among them: they are `get_params()`, for the card."""
        self._check_fitted()
        written = self._save_weights(folder, stem)
        name = f"{stem}.state.safetensors"
        common = {
            "mean": self.mean_,
            "scale": self.scale_,
            "offset": np.array([self.offset_]),
            "train_scores": self.train_scores_,
        }
        save_arrays(folder / name, common | self._state())
        return [*written, name]

    @classmethod
    def load_state(
        cls,
        folder: Path,
        stem: str,
        params: Mapping[str, Any],
        feature_names: Sequence[str] | None = None,
    ) -> Self:
        """The detector `save_state` wrote as `<stem>.*`, with parameters `params` (and
        `feature_names_in_`, kept in the card beside them)."""
        card = folder / f"{stem}.json"
        known = sorted(cls().get_params())
        if not isinstance(params, Mapping) or set(params) - set(known):
            raise InvalidInput(
                str(card), f"parameters are not {cls.kind}'s (it has {', '.join(known) or 'none'})"
            )
        det = cls(**cls._params_from_json(params))
        path = folder / f"{stem}.state.safetensors"
        arrays = load_arrays(path, (*cls._COMMON_STATE, *cls.state_arrays))
        n = len(arrays["mean"]) if arrays["mean"].ndim == 1 else -2
        check_shapes(
            path,
            arrays,
            {"mean": (-1,), "scale": (n,), "offset": (1,), "train_scores": (-1,)}
            | {name: (n,) for name in cls.feature_arrays},
        )
        det.mean_, det.scale_ = arrays["mean"], arrays["scale"]
        det.offset_ = float(arrays["offset"][0])
        det.train_scores_ = arrays["train_scores"]
        det.n_features_in_ = n
        try:
            det._set_feature_names(feature_names)
        except InvalidInput as err:
            raise InvalidInput(str(card), f"features: {err.message}") from None
        det._restore(arrays, folder, stem)
        det._probe(str(card))
        return det

    def _probe(self, where: str) -> None:
        """Score the training mean once: state that loads but cannot score (an estimator
        fitted on other features, NaN inside a skops file) is refused here, not midway
        through an evaluation."""
        try:
            score = self.score_samples(self.mean_[None, :])
        except (ValueError, TypeError, IndexError):
            score = np.array([np.nan])
        if score.shape != (1,) or not np.all(np.isfinite(score)):
            raise InvalidInput(
                where,
                f"the {self.kind} state does not score {self.n_features_in_} features; "
                "retrain the models",
            )

    @classmethod
    def _params_from_json(cls, params: Mapping[str, Any]) -> dict[str, Any]:
        return dict(params)

    def _state(self) -> dict[str, np.ndarray]:
        """The detector's own arrays, named as in `state_arrays`."""
        return {}

    def _save_weights(self, folder: Path, stem: str) -> list[str]:
        """Files beyond the state arrays (skops, torch weights); returns their names."""
        return []

    def _restore(self, arrays: dict[str, np.ndarray], folder: Path, stem: str) -> None:
        """Set the detector's own learned state from what `_state` / `_save_weights` wrote."""


def _column_names(X: Any) -> list[str] | None:
    """A DataFrame's column names when all are strings (scikit-learn's rule), else None."""
    columns = getattr(X, "columns", None)
    if columns is None or not all(isinstance(c, str) for c in columns):
        return None
    return list(columns)


DETECTORS: dict[DetectorKind, type[Detector]] = {}


D = TypeVar("D", bound=Detector)


def register(cls: type[D]) -> type[D]:
    """Make a detector class known by its `kind` to training and the model store."""
    DETECTORS[cls.kind] = cls
    return cls


def detector_class(kind: Any, where: str = "detector") -> type[Detector]:
    """The class of a detector kind; an unknown kind is refused, naming the known ones."""
    known = {str(k) for k in DETECTORS}
    cls = DETECTORS.get(DetectorKind(kind)) if isinstance(kind, str) and kind in known else None
    if cls is None:
        raise InvalidInput(where, f"unknown detector {kind!r}; known: {', '.join(DETECTORS)}")
    return cls


def _quantile_offset(scores: np.ndarray, contamination: float) -> float:
    """The offset leaving `contamination` of the training scores at or below it."""
    if not 0.0 <= contamination < 0.5:
        raise InvalidInput("contamination", f"{contamination!r} is not in [0, 0.5)")
    return float(np.quantile(scores, contamination))


def _rbf_gamma(gamma: str | float, Z: np.ndarray) -> float:
    """The kernel width scikit-learn's SVMs resolve `gamma` to (its documented rule):
    "scale" = 1 / (n_features * Z.var()), "auto" = 1 / n_features, a number as given."""
    if gamma == "scale":
        var = Z.var()
        return float(1.0 / (Z.shape[1] * var)) if var != 0 else 1.0
    if gamma == "auto":
        return 1.0 / int(Z.shape[1])
    return float(gamma)


@register
class OneClassSVMDetector(Detector):
    """scikit-learn's one-class SVM (RBF kernel), its own boundary as `offset_`."""

    kind = DetectorKind.OCSVM
    own_boundary = True

    estimator_: Any  # sklearn.svm.OneClassSVM
    gamma_: float

    def __init__(self, nu: float = 0.05, gamma: str | float = "scale") -> None:
        self.nu = nu
        self.gamma = gamma

    def _fit(self, Z: np.ndarray) -> float:
        # resolved here and handed to libsvm, so both scorers use the one number
        self.gamma_ = _rbf_gamma(self.gamma, Z)
        self.estimator_ = OneClassSVM(nu=self.nu, gamma=self.gamma_).fit(Z)
        return float(self.estimator_.offset_[0])

    def _score_samples(self, Z: np.ndarray) -> np.ndarray:
        # scikit-learn's score_samples is sum_i dual_i exp(-gamma |sv_i - z|^2); computed
        # here in numpy because libsvm's per-call overhead dominates for one episode.
        est = self.estimator_
        d2 = np.sum((Z[:, None, :] - est.support_vectors_[None, :, :]) ** 2, axis=-1)
        score: np.ndarray = np.exp(-self.gamma_ * d2) @ est.dual_coef_[0]
        return score

    def _save_weights(self, folder: Path, stem: str) -> list[str]:
        save_skops(folder / f"{stem}.skops", self.estimator_)
        return [f"{stem}.skops"]

    def _restore(self, arrays: dict[str, np.ndarray], folder: Path, stem: str) -> None:
        self.estimator_ = load_skops(folder / f"{stem}.skops", trusted=())
        self.gamma_ = float(self.estimator_.get_params()["gamma"])


@register
class IsolationForestDetector(Detector):
    """scikit-learn's isolation forest, 100 trees by default (the paper's), its own
    boundary as `offset_`; scored through its trees packed into arrays."""

    kind = DetectorKind.IFOREST
    own_boundary = True
    # the only non-default type in its skops file: the trees
    TRUSTED_SKOPS_TYPES: ClassVar[tuple[str, ...]] = ("sklearn.tree._tree.Tree",)

    estimator_: Any  # sklearn.ensemble.IsolationForest
    forest_: PackedForest

    def __init__(self, n_estimators: int = 100, random_state: int = 0) -> None:
        self.n_estimators = n_estimators
        self.random_state = random_state

    def _fit(self, Z: np.ndarray) -> float:
        self.estimator_ = IsolationForest(
            n_estimators=self.n_estimators, random_state=self.random_state
        ).fit(Z)
        self.forest_ = PackedForest.of(self.estimator_)
        return float(self.estimator_.offset_)

    def _score_samples(self, Z: np.ndarray) -> np.ndarray:
        return -self.forest_.anomaly_score(Z)

    def _save_weights(self, folder: Path, stem: str) -> list[str]:
        save_skops(folder / f"{stem}.skops", self.estimator_)
        return [f"{stem}.skops"]

    def _restore(self, arrays: dict[str, np.ndarray], folder: Path, stem: str) -> None:
        self.estimator_ = load_skops(folder / f"{stem}.skops", trusted=self.TRUSTED_SKOPS_TYPES)
        self.forest_ = PackedForest.of(self.estimator_)


class AutoencoderNet(torch.nn.Module):
    """A fully connected autoencoder: n -> hidden... -> n, tanh between layers."""

    def __init__(self, n_features: int, hidden: tuple[int, ...]) -> None:
        super().__init__()
        sizes = (n_features, *hidden, n_features)
        layers: list[torch.nn.Module] = []
        for i, (a, b) in enumerate(itertools.pairwise(sizes)):
            layers.append(torch.nn.Linear(a, b))
            if i < len(sizes) - 2:
                layers.append(torch.nn.Tanh())
        self.layers = torch.nn.Sequential(*layers)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        out: torch.Tensor = self.layers(x)
        return out

    def numpy_layers(self) -> list[tuple[np.ndarray, np.ndarray]]:
        """(weight transposed, bias) of each linear layer, as numpy copies."""
        return [
            (m.weight.detach().numpy().T.copy(), m.bias.detach().numpy().copy())
            for m in self.layers
            if isinstance(m, torch.nn.Linear)
        ]


@register
class AutoencoderDetector(Detector):
    """FCN autoencoder in torch; anomaly score = squared reconstruction error summed over
    the standardised features (the paper's "reconstruction error in feature space").

    Training: full batch, Adam, MSE, `epochs` steps from `random_state`, one CPU thread
    and torch's deterministic algorithms, so the same data and seed give the same weights.
    """

    kind = DetectorKind.AUTOENCODER
    state_arrays = ("loss_curve",)

    net_: AutoencoderNet
    layers_: list[tuple[np.ndarray, np.ndarray]]  # net_'s linear layers for numpy scoring
    loss_curve_: list[float]

    def __init__(
        self,
        hidden: tuple[int, ...] = (16, 8, 16),
        epochs: int = 1500,
        learning_rate: float = 3e-3,
        weight_decay: float = 1e-4,
        random_state: int = 0,
        contamination: float = 0.01,
    ) -> None:
        self.hidden = hidden
        self.epochs = epochs
        self.learning_rate = learning_rate
        self.weight_decay = weight_decay
        self.random_state = random_state
        self.contamination = contamination

    @classmethod
    def _params_from_json(cls, params: Mapping[str, Any]) -> dict[str, Any]:
        out = dict(params)
        if "hidden" in out:  # JSON has no tuples
            out["hidden"] = tuple(out["hidden"])
        return out

    def _fit(self, Z: np.ndarray) -> float:
        threads = torch.get_num_threads()
        deterministic = torch.are_deterministic_algorithms_enabled()
        try:
            torch.set_num_threads(1)
            torch.use_deterministic_algorithms(True)
            gen = torch.Generator().manual_seed(self.random_state)
            torch.manual_seed(self.random_state)
            net = AutoencoderNet(Z.shape[1], tuple(self.hidden)).double()
            with torch.no_grad():  # initialise from our own generator, not the global one
                for p in net.parameters():
                    bound = 1.0 / np.sqrt(p.shape[-1]) if p.ndim > 1 else 0.1
                    p.copy_(
                        torch.empty(p.shape, dtype=torch.float64).uniform_(
                            -bound, bound, generator=gen
                        )
                    )
            x = torch.from_numpy(Z)
            opt = torch.optim.Adam(
                net.parameters(), lr=self.learning_rate, weight_decay=self.weight_decay
            )
            self.loss_curve_ = []
            for _ in range(self.epochs):
                opt.zero_grad()
                loss = torch.mean((net(x) - x) ** 2)
                loss.backward()
                opt.step()
                self.loss_curve_.append(loss.item())
        finally:
            torch.set_num_threads(threads)
            torch.use_deterministic_algorithms(deterministic)
        self.net_ = net.eval()
        self.layers_ = net.numpy_layers()
        return _quantile_offset(self._score_samples(Z), self.contamination)

    def _score_samples(self, Z: np.ndarray) -> np.ndarray:
        # The trained net's forward pass in numpy: the same float64 arithmetic as torch,
        # without torch's per-call overhead (one episode: ~10 us instead of ~80 us).
        h = Z
        for i, (w, b) in enumerate(self.layers_):
            h = h @ w + b
            if i < len(self.layers_) - 1:
                h = np.tanh(h)
        error: np.ndarray = np.sum((h - Z) ** 2, axis=1)
        return -error

    def _state(self) -> dict[str, np.ndarray]:
        return {"loss_curve": np.asarray(self.loss_curve_)}

    def _save_weights(self, folder: Path, stem: str) -> list[str]:
        save_tensors(folder / f"{stem}.net.safetensors", self.net_.state_dict())
        return [f"{stem}.net.safetensors"]

    def _restore(self, arrays: dict[str, np.ndarray], folder: Path, stem: str) -> None:
        path = folder / f"{stem}.net.safetensors"
        net = AutoencoderNet(self.n_features_in_, tuple(self.hidden)).double()
        try:
            net.load_state_dict(load_tensors(path))
        except RuntimeError:
            raise InvalidInput(
                str(path), "weights do not match the autoencoder's architecture"
            ) from None
        self.net_ = net.eval()
        self.layers_ = net.numpy_layers()
        self.loss_curve_ = arrays["loss_curve"].tolist()


@register
class ResponseRatioDetector(Detector):
    """One-sided robust z-score on the response ratios (`response.py`); beyond the paper.

    A punctured chamber's deflation moves the tip far less than its inflation, so its
    log ratios fall below the working episodes'. Anomaly score: the largest of
    (median - x) / (1.4826 MAD) over the ratio features, from working training data.
    """

    kind = DetectorKind.RESPONSE_RATIO
    feature_set = FeatureSet.RESPONSE
    state_arrays = ("median", "spread")
    feature_arrays = ("median", "spread")

    median_: np.ndarray
    spread_: np.ndarray

    def __init__(self, contamination: float = 0.01) -> None:
        self.contamination = contamination

    def _standardise(self, X: np.ndarray) -> np.ndarray:
        return X  # the robust statistics below are the scaling

    def _fit(self, Z: np.ndarray) -> float:
        self.median_ = np.median(Z, axis=0)
        mad = 1.4826 * np.median(np.abs(Z - self.median_), axis=0)
        self.spread_ = np.where(mad > 0, mad, 1.0)
        return _quantile_offset(self._score_samples(Z), self.contamination)

    def _score_samples(self, Z: np.ndarray) -> np.ndarray:
        z: np.ndarray = np.max((self.median_ - Z) / self.spread_, axis=1)
        return -z

    def _state(self) -> dict[str, np.ndarray]:
        return {"median": self.median_, "spread": self.spread_}

    def _restore(self, arrays: dict[str, np.ndarray], folder: Path, stem: str) -> None:
        self.median_, self.spread_ = arrays["median"], arrays["spread"]


__all__ = [
    "DETECTORS",
    "AutoencoderDetector",
    "AutoencoderNet",
    "Detector",
    "DetectorKind",
    "IsolationForestDetector",
    "OneClassSVMDetector",
    "ResponseRatioDetector",
    "detector_class",
    "register",
]

# the detectors kept in their own modules register themselves on import
from punctures.pipeline import innovation_detector  # noqa: E402, F401
