"""An isolation forest's trees as flat arrays, all walked at once with numpy.

Scoring one episode through scikit-learn's `IsolationForest.score_samples` loops over
the 100 trees in Python (milliseconds); walking them together here takes tens of
microseconds, which the online diagnosis needs. The arithmetic is scikit-learn's, read
from the fitted forest's public attributes only (`estimators_`, `estimators_features_`,
`max_samples_` and each tree's `tree_` arrays):

- inputs are compared in float32, as scikit-learn's trees do;
- a sample's path length in a tree is the depth of the leaf it reaches (the root is 1)
  plus c(n) - 1, c(n) being the average path length of an unsuccessful search in a
  binary search tree of the n training samples left at that leaf (Liu, Ting and Zhou,
  "Isolation Forest", ICDM 2008);
- the anomaly score is 2 ** (-(sum of path lengths) / (n_trees * c(max_samples))).

Leaves point to themselves, so every tree can take the forest's largest depth.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np


def average_path_length(n_samples: Any) -> np.ndarray:
    """c(n): 0 for n <= 1, 1 for n = 2, else 2 (ln(n - 1) + Euler's gamma) - 2 (n - 1) / n."""
    n = np.asarray(n_samples)
    shape = n.shape
    n = n.reshape((1, -1))
    out = np.zeros(n.shape)
    one, two = n <= 1, n == 2
    rest = ~np.logical_or(one, two)
    out[one] = 0.0
    out[two] = 1.0
    out[rest] = 2.0 * (np.log(n[rest] - 1.0) + np.euler_gamma) - 2.0 * (n[rest] - 1.0) / n[rest]
    return out.reshape(shape)


def node_depths(children_left: np.ndarray, children_right: np.ndarray) -> np.ndarray:
    """Each node's depth, the root's being 1; walked level by level from the root."""
    left, right = np.asarray(children_left), np.asarray(children_right)
    depth = np.zeros(len(left), dtype=np.int64)
    depth[0] = 1
    level = np.array([0])
    while level.size:
        parents = level[left[level] >= 0]
        level = np.concatenate([left[parents], right[parents]])
        depth[level] = np.tile(depth[parents] + 1, 2)
    return depth


@dataclass(frozen=True)
class PackedForest:
    feature: np.ndarray  # (n_trees * width,) the input column each node compares
    threshold: np.ndarray  # (n_trees * width,)
    children: np.ndarray  # (n_trees * width * 2,) flat [right, left] node indices
    leaf_length: np.ndarray  # (n_trees * width,) depth + c(n) - 1 at each node
    depth: int  # the forest's largest depth: steps every walk takes
    denominator: float  # n_trees * c(max_samples)
    width: int  # nodes per tree slot (the largest tree's node count)

    @classmethod
    def of(cls, forest: Any) -> PackedForest:
        """Pack a fitted `sklearn.ensemble.IsolationForest`."""
        trees = [e.tree_ for e in forest.estimators_]
        width = max(t.node_count for t in trees)
        size = len(trees) * width
        feature, threshold, length = np.zeros(size, np.int64), np.zeros(size), np.zeros(size)
        children = np.zeros((size, 2), np.int64)
        for i, (tree, cols) in enumerate(zip(trees, forest.estimators_features_, strict=True)):
            n, base = tree.node_count, i * width
            nodes = np.arange(n)
            leaf = tree.children_left < 0
            feature[base : base + n] = np.asarray(cols)[np.maximum(tree.feature, 0)]
            threshold[base : base + n] = tree.threshold
            children[base : base + n, 0] = base + np.where(leaf, nodes, tree.children_right)
            children[base : base + n, 1] = base + np.where(leaf, nodes, tree.children_left)
            length[base : base + n] = (
                node_depths(tree.children_left, tree.children_right)
                + average_path_length(tree.n_node_samples)
                - 1.0
            )
        denominator = len(trees) * float(average_path_length([forest.max_samples_])[0])
        depth = int(max(t.max_depth for t in trees))
        return cls(feature, threshold, children.ravel(), length, depth, denominator, width)

    def anomaly_score(self, Z: np.ndarray) -> np.ndarray:
        """scikit-learn's `-score_samples(Z)`: in (0, 1], higher = more anomalous."""
        x = Z.astype(np.float32)
        n_trees = len(self.feature) // self.width
        row_base = (np.arange(len(x)) * x.shape[1])[None, :]  # flat index of each sample's row
        flat_x = x.ravel()
        node = np.repeat((np.arange(n_trees) * self.width)[:, None], len(x), axis=1)
        for _ in range(self.depth):
            go_left = flat_x[row_base + self.feature[node]] <= self.threshold[node]
            node = self.children[2 * node + go_left]
        score: np.ndarray = 2.0 ** (-self.leaf_length[node].sum(axis=0) / self.denominator)
        return score


__all__ = ["PackedForest", "average_path_length", "node_depths"]
