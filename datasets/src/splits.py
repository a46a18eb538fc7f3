"""Assigning episodes to splits: stratified, seeded, the same every time.

Episodes are grouped into strata by the recipe's `stratify` fields (chamber and label by
default), strata are taken in sorted order, and within each the episodes (in reading
order) are permuted by one `numpy.random.default_rng(seed)` drawn stratum after stratum.
Each split gets `round(ratio * n)` of a stratum by the largest-remainder rule (ties to
the split listed first), so every stratum is split in the recipe's proportions and the
totals cannot drift by more than one episode per stratum.

The assignment depends only on the seed, the strata and the reading order of episodes,
never on the wall clock, the host or dict ordering: same inputs, same splits.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from typing import Any

import numpy as np


def stratum_counts(n: int, ratios: dict[str, float]) -> list[int]:
    """How many of `n` episodes each split gets (largest remainder, ties in order)."""
    exact = [n * r for r in ratios.values()]
    counts = [math.floor(x) for x in exact]
    short = n - sum(counts)
    order = sorted(range(len(exact)), key=lambda i: (-(exact[i] - counts[i]), i))
    for i in order[:short]:
        counts[i] += 1
    return counts


def assign(keys: Sequence[tuple[Any, ...]], ratios: dict[str, float], seed: int) -> list[str]:
    """The split name of every episode, given each episode's stratum key."""
    strata: dict[str, list[int]] = {}
    for i, key in enumerate(keys):
        strata.setdefault(json.dumps(list(key)), []).append(i)
    rng = np.random.default_rng(seed)
    names = list(ratios)
    out = [""] * len(keys)
    for stratum in sorted(strata):
        members = strata[stratum]
        perm = rng.permutation(len(members))
        start = 0
        for name, count in zip(names, stratum_counts(len(members), ratios), strict=True):
            for j in perm[start : start + count]:
                out[members[j]] = name
            start += count
    return out
