"""Opening dataset splits by `NAME@VERSION[:split]` through the catalog, checksum first."""

from __future__ import annotations

from pathlib import Path

from punctures.datasets.catalog import DatasetEntry, default_catalog_path, load_catalog, sha256_file
from punctures.errors import DamagedData, InvalidInput
from punctures.pipeline.episodes import EpisodeSet, read_split


def parse_split_ref(ref: str, default_split: str = "test") -> tuple[str, str]:
    """`dataset1@1.0.0:train` -> ("dataset1@1.0.0", "train"); the split defaults to test."""
    dataset, sep, split = ref.partition(":")
    return dataset, (split if sep else default_split)


def open_split(
    ref: str, catalog_path: Path | None = None, default_split: str = "test"
) -> tuple[EpisodeSet, DatasetEntry]:
    """Read one split of a catalogued dataset version, refusing one whose bytes changed."""
    dataset, split = parse_split_ref(ref, default_split)
    catalog = load_catalog(catalog_path or default_catalog_path())
    entry = catalog.get(dataset)
    chosen = next((s for s in entry.splits if s.name == split), None)
    if chosen is None:
        have = ", ".join(s.name for s in entry.splits)
        raise InvalidInput(ref, f"{dataset} has no split {split!r}; it has {have}")
    path = catalog.split_path(entry, chosen)
    if not path.exists():
        raise DamagedData(f"{path}: split file missing; run `punctures datasets verify {dataset}`")
    if sha256_file(path) != chosen.sha256:
        raise DamagedData(
            f"{path}: changed since it was built (sha256 differs); run `punctures datasets verify {dataset}`"
        )
    return read_split(path, name=f"{dataset}:{split}"), entry
