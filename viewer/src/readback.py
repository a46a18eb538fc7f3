"""Reading a saved view back: entity path -> index times and component values.

Used by the tests to prove the `.rrd` holds the source's samples and timestamps, and
handy for a user checking a file without a viewer. Only what `columns.py` writes is
decoded (scalars, text); other components are returned as Python lists.
"""

from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np


@dataclass
class EntityData:
    """All rows of one entity, concatenated over its chunks (sorted by `sort_on` if given)."""

    times: dict[str, list[np.ndarray]] = field(default_factory=lambda: defaultdict(list))
    values: dict[str, list] = field(default_factory=lambda: defaultdict(list))

    def time(self, timeline: str) -> np.ndarray:
        return (
            np.concatenate(self.times[timeline]) if self.times[timeline] else np.zeros(0, np.int64)
        )

    def scalars(self) -> np.ndarray:
        rows = self.values.get("Scalars:scalars", [])
        return np.array([r[0] for r in rows], dtype=np.float64)

    def texts(self, component: str) -> list[str]:
        return [r[0] if isinstance(r, list) else r for r in self.values.get(component, [])]


def read_rrd(path: str | Path) -> dict[str, EntityData]:
    """Every temporal and static row of the file's (first) recording, by entity path."""
    import pyarrow as pa
    import rerun.chunk as rc

    out: dict[str, EntityData] = defaultdict(EntityData)
    for chunk in rc.RrdReader(path).stream().to_chunks():
        batch = chunk.to_record_batch()
        ent = out[chunk.entity_path]
        for i, f in enumerate(batch.schema):
            kind = (f.metadata or {}).get(b"rerun:kind", b"").decode()
            col = batch.column(i)
            if kind == "index":
                ent.times[f.name].append(col.cast(pa.int64()).to_numpy(zero_copy_only=False))
            elif kind == "data":
                ent.values[f.name] += col.to_pylist()
    return dict(out)
