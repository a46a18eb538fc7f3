"""Puncture detectors behind one interface, in the manner of PyOD.

Every detector is fitted on working (normal) episodes only and then scores episodes:
`decision_function(X)` returns an anomaly score, higher meaning more likely punctured
(PyOD's convention; for the autoencoder it is the reconstruction error). Each detector
standardises its inputs with statistics of the training data.

Learned state ends in `_`. `boundary_` is the detector's own decision boundary where it
has one (the one-class SVM's and the isolation forest's offset, as their `predict` uses
it); the threshold rules that turn scores into decisions live in `thresholds.py`.
"""

from __future__ import annotations

import itertools
from abc import ABC, abstractmethod

import numpy as np
import torch
from sklearn.ensemble import IsolationForest
from sklearn.svm import OneClassSVM

from punctures.errors import InvalidInput


class Detector(ABC):
    """fit on working episodes, score, decide."""

    name: str = "detector"

    def fit(self, X: np.ndarray, punctured: np.ndarray | None = None) -> Detector:
        """Fit on working episodes. `punctured` (if given) must be all false: a detector
        that saw a punctured episode while fitting would not be a one-class detector."""
        X = np.asarray(X, dtype=np.float64)
        if punctured is not None and np.asarray(punctured, dtype=bool).any():
            raise ValueError(
                f"{self.name}: fit received {int(np.sum(punctured))} punctured episodes; fit on working ones only"
            )
        if X.ndim != 2 or len(X) < 2:
            raise InvalidInput(
                "training data", f"{self.name} needs a 2-D array of at least 2 working episodes"
            )
        self.mean_ = X.mean(axis=0)
        scale = X.std(axis=0)
        self.scale_ = np.where(scale > 0, scale, 1.0)
        self._fit(self._standardise(X))
        self.n_features_in_ = X.shape[1]
        self.decision_scores_ = self.decision_function(X)
        return self

    def decision_function(self, X: np.ndarray) -> np.ndarray:
        """Anomaly scores, higher = more likely punctured."""
        X = np.asarray(X, dtype=np.float64)
        if hasattr(self, "n_features_in_") and X.shape[1] != self.n_features_in_:
            raise InvalidInput(
                "features",
                f"{self.name} was fitted on {self.n_features_in_} features, got {X.shape[1]}",
            )
        return self._score(self._standardise(X))

    def _standardise(self, X: np.ndarray) -> np.ndarray:
        return (X - self.mean_) / self.scale_

    @abstractmethod
    def _fit(self, Z: np.ndarray) -> None: ...

    @abstractmethod
    def _score(self, Z: np.ndarray) -> np.ndarray: ...


class OneClassSVMDetector(Detector):
    """scikit-learn's one-class SVM (RBF kernel); score = minus its `score_samples`."""

    name = "ocsvm"

    def __init__(self, nu: float = 0.05, gamma: str | float = "scale") -> None:
        self.nu = nu
        self.gamma = gamma

    def _fit(self, Z: np.ndarray) -> None:
        self.estimator_ = OneClassSVM(nu=self.nu, gamma=self.gamma).fit(Z)
        self.boundary_ = float(-self.estimator_.offset_[0])

    def _score(self, Z: np.ndarray) -> np.ndarray:
        return -self.estimator_.score_samples(Z)


class IsolationForestDetector(Detector):
    """scikit-learn's isolation forest, 100 trees by default (the paper's)."""

    name = "iforest"

    def __init__(self, n_estimators: int = 100, random_state: int = 0) -> None:
        self.n_estimators = n_estimators
        self.random_state = random_state

    def _fit(self, Z: np.ndarray) -> None:
        self.estimator_ = IsolationForest(
            n_estimators=self.n_estimators, random_state=self.random_state
        ).fit(Z)
        self.boundary_ = float(-self.estimator_.offset_)

    def _score(self, Z: np.ndarray) -> np.ndarray:
        return -self.estimator_.score_samples(Z)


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
        return self.layers(x)


class AutoencoderDetector(Detector):
    """FCN autoencoder in torch; score = squared reconstruction error summed over the
    standardised features (the paper's "reconstruction error in feature space").

    Training: full batch, Adam, MSE, `epochs` steps from `seed`, one CPU thread and
    torch's deterministic algorithms, so the same data and seed give the same weights.
    """

    name = "autoencoder"

    def __init__(
        self,
        hidden: tuple[int, ...] = (16, 8, 16),
        epochs: int = 1500,
        learning_rate: float = 3e-3,
        weight_decay: float = 1e-4,
        seed: int = 0,
    ) -> None:
        self.hidden = tuple(hidden)
        self.epochs = epochs
        self.learning_rate = learning_rate
        self.weight_decay = weight_decay
        self.seed = seed

    def _fit(self, Z: np.ndarray) -> None:
        threads = torch.get_num_threads()
        deterministic = torch.are_deterministic_algorithms_enabled()
        try:
            torch.set_num_threads(1)
            torch.use_deterministic_algorithms(True)
            gen = torch.Generator().manual_seed(self.seed)
            torch.manual_seed(self.seed)
            net = AutoencoderNet(Z.shape[1], self.hidden).double()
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
        self.boundary_ = None

    def _score(self, Z: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            x = torch.from_numpy(np.ascontiguousarray(Z))
            return torch.sum((self.net_(x) - x) ** 2, dim=1).numpy()


DETECTORS: dict[str, type[Detector]] = {
    OneClassSVMDetector.name: OneClassSVMDetector,
    IsolationForestDetector.name: IsolationForestDetector,
    AutoencoderDetector.name: AutoencoderDetector,
}


class ResponseRatioDetector(Detector):
    """One-sided robust z-score on the response ratios (`response.py`); beyond the paper.

    A punctured chamber's deflation moves the tip far less than its inflation, so its
    log ratios fall below the working episodes'. Score: the largest of
    (median - x) / (1.4826 MAD) over the ratio features, from working training data.
    """

    name = "response-ratio"

    def _standardise(self, X: np.ndarray) -> np.ndarray:
        return X  # the robust statistics below are the scaling

    def _fit(self, Z: np.ndarray) -> None:
        self.median_ = np.median(Z, axis=0)
        mad = 1.4826 * np.median(np.abs(Z - self.median_), axis=0)
        self.spread_ = np.where(mad > 0, mad, 1.0)
        self.boundary_ = None

    def _score(self, Z: np.ndarray) -> np.ndarray:
        return np.max((self.median_ - Z) / self.spread_, axis=1)


DETECTORS[ResponseRatioDetector.name] = ResponseRatioDetector
