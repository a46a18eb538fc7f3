"""Episodes out of a catalogued dataset split (`NAME@VERSION:split`) or a split file.

The split is opened with the pipeline's `open_split`, so the catalog decides where it
lives and its sha256 is checked before anything is shown. The pipeline's `EpisodeSet`
keeps only the chamber under test's valves, so the valve, label and force columns are
read again from the same verified file: the viewer shows every valve as executed.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from punctures.datasets.catalog import default_catalog_path, load_catalog
from punctures.errors import InvalidInput
from punctures.pipeline.data import open_split, parse_split_ref
from punctures.pipeline.episodes import EpisodeSet, read_split
from punctures.viewer.model import Episode

EXTRA_COLUMNS = (
    "episode_id",
    "campaign",
    "label",
    "failed_chambers",
    "rig_id",
    "rig_kind",
    "repetition",
    "source",
    "start_ns",
    "valve_t_s",
    "valve_chamber",
    "valve_kind",
    "valve_open",
    "force_t_s",
    "force_n",
)


def _ns(t_s: np.ndarray, start_ns: int) -> np.ndarray:
    """Seconds from the episode start back to the rig clock in ns (exact to 1 ns)."""
    return start_ns + np.rint(np.asarray(t_s, dtype=np.float64) * 1e9).astype(np.int64)


def read_dataset_ref(ref: str, catalog_path: Path | None) -> tuple[list[Episode], str]:
    """Resolve `NAME@VERSION[:split]` through the catalog; (episodes, shown name)."""
    dataset, split = parse_split_ref(ref)
    catalog_path = catalog_path or default_catalog_path()
    episodes, _entry = open_split(ref, catalog_path)
    catalog = load_catalog(catalog_path)
    entry = catalog.get(dataset)
    chosen = next(s for s in entry.splits if s.name == split)
    return to_episodes(episodes, catalog.split_path(entry, chosen)), f"{dataset}:{split}"


def read_split_file(path: Path) -> tuple[list[Episode], str]:
    """A Parquet split given by its path (no catalog, so no checksum to compare)."""
    return to_episodes(read_split(path), path), path.name


def to_episodes(es: EpisodeSet, path: Path) -> list[Episode]:
    import pyarrow.parquet as pq

    names = pq.read_schema(path).names
    table = pq.read_table(path, columns=[c for c in EXTRA_COLUMNS if c in names]).to_pydict()
    out: list[Episode] = []
    for i in range(len(es)):
        start = int(table["start_ns"][i]) if "start_ns" in table else 0
        labels = {
            c: table[c][i]
            for c in ("campaign", "failed_chambers", "rig_id", "rig_kind", "repetition", "source")
            if c in table
        }
        ep = Episode(
            key=str(es.episode_id[i]),
            chamber=int(es.chamber[i]),
            label="punctured" if es.is_punctured[i] else "working",
            diameter_mm=round(float(es.diameter_mm[i]), 4),
            contact=bool(es.contact[i]),
            protocol=str(es.protocol[i]),
            start_ns=start,
            imu_t_ns=_ns(es.t_s[i], start),
            accel=np.asarray(es.imu[i][:, :3], dtype=np.float64),
            gyro=np.asarray(es.imu[i][:, 3:], dtype=np.float64),
            valve_t_ns=_ns(table["valve_t_s"][i], start),
            valve_chamber=np.asarray(table["valve_chamber"][i], dtype=int),
            valve_kind=np.asarray(table["valve_kind"][i], dtype=object),
            valve_open=np.asarray(table["valve_open"][i], dtype=bool),
            labels={"episode_id": str(es.episode_id[i]), **labels, "dataset": es.name},
        )
        if es.pressure_t_s is not None and es.pressure_kpa is not None:
            ep.pressure_t_ns = _ns(es.pressure_t_s[i], start)
            ep.pressure_kpa = np.asarray(es.pressure_kpa[i], dtype=np.float64)
        force_t = table.get("force_t_s", [None] * len(es))[i]
        if force_t is not None and len(force_t):
            ep.force_t_ns = _ns(force_t, start)
            ep.force_n = np.asarray(table["force_n"][i], dtype=np.float64)
        out.append(ep)
    return out


def check_ref_shape(ref: str) -> None:
    """`NAME@VERSION[:split]` with a version like 1.0.0; anything else is a usage error."""
    name, _, rest = ref.partition("@")
    version = rest.partition(":")[0]
    if not name or not version:
        raise InvalidInput(ref, "not NAME@VERSION[:split], for example dataset1@1.0.0:test")
