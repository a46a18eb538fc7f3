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
        # scikit-learn's score_samples is sum_i dual_i exp(-gamma |sv_i - z|^2); computed
        # here in numpy because libsvm's per-call overhead dominates for one episode.
        est = self.estimator_
        d2 = np.sum((Z[:, None, :] - est.support_vectors_[None, :, :]) ** 2, axis=-1)
        return -(np.exp(-est._gamma * d2) @ est.dual_coef_[0])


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
        self._forest = None

    def _score(self, Z: np.ndarray) -> np.ndarray:
        if getattr(self, "_forest", None) is None:
            self._forest = _PackedForest.of(self.estimator_)
        return self._forest.anomaly_score(Z)


class _PackedForest:
    """An isolation forest's trees as flat arrays, all walked at once with numpy.

    Same arithmetic as scikit-learn's `score_samples` (inputs compared in float32, as
    its trees do; path length = depth + c(n) at the leaf), without a Python loop over
    the 100 trees: one episode is scored in tens of microseconds instead of milliseconds.
    Leaves point to themselves, so every tree can take the forest's largest depth.
    """

    def __init__(
        self, feature, threshold, children, leaf_length, depth, denominator, width
    ) -> None:
        self.feature, self.threshold, self.children = feature, threshold, children
        self.leaf_length, self.depth, self.denominator, self.width = (
            leaf_length,
            depth,
            denominator,
            width,
        )

    @classmethod
    def of(cls, forest: IsolationForest) -> _PackedForest:
        from sklearn.ensemble._iforest import _average_path_length

        trees = [e.tree_ for e in forest.estimators_]
        width = max(t.node_count for t in trees)
        size = len(trees) * width
        feature, threshold, length = np.zeros(size, np.int64), np.zeros(size), np.zeros(size)
        children = np.zeros((size, 2), np.int64)  # [right, left] as flat node indices
        for i, (tree, cols) in enumerate(zip(trees, forest.estimators_features_, strict=True)):
            n, base = tree.node_count, i * width
            nodes = np.arange(n)
            leaf = tree.children_left < 0
            feature[base : base + n] = np.asarray(cols)[np.maximum(tree.feature, 0)]
            threshold[base : base + n] = tree.threshold
            children[base : base + n, 0] = base + np.where(leaf, nodes, tree.children_right)
            children[base : base + n, 1] = base + np.where(leaf, nodes, tree.children_left)
            length[base : base + n] = (
                forest._decision_path_lengths[i] + forest._average_path_length_per_tree[i] - 1.0
            )
        denominator = len(trees) * float(_average_path_length([forest.max_samples_])[0])
        depth = int(max(t.max_depth for t in trees))
        return cls(feature, threshold, children.ravel(), length, depth, denominator, width)

    def anomaly_score(self, Z: np.ndarray) -> np.ndarray:
        x = Z.astype(np.float32)
        n_trees = len(self.feature) // self.width
        row_base = (np.arange(len(x)) * x.shape[1])[None, :]  # flat index of each sample's row
        flat_x = x.ravel()
        node = np.repeat((np.arange(n_trees) * self.width)[:, None], len(x), axis=1)
        for _ in range(self.depth):
            go_left = flat_x[row_base + self.feature[node]] <= self.threshold[node]
            node = self.children[2 * node + go_left]
        return 2.0 ** (-self.leaf_length[node].sum(axis=0) / self.denominator)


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
        self._layers = None

    def _score(self, Z: np.ndarray) -> np.ndarray:
        # The trained net's forward pass in numpy: the same float64 arithmetic as torch,
        # without torch's per-call overhead (one episode: ~10 us instead of ~80 us).
        if getattr(self, "_layers", None) is None:
            self._layers = [
                (m.weight.detach().numpy().T.copy(), m.bias.detach().numpy().copy())
                for m in self.net_.layers
                if isinstance(m, torch.nn.Linear)
            ]
        h = Z
        for i, (w, b) in enumerate(self._layers):
            h = h @ w + b
            if i < len(self._layers) - 1:
                h = np.tanh(h)
        return np.sum((h - Z) ** 2, axis=1)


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
