"""Opening dataset splits by `NAME@VERSION[:split]` as the pipeline's `EpisodeSet`.

The catalog finds the split and checks its sha256 (`datasets.catalog.open_split`); this
only turns what the datasets' reader returns into episodes.
"""

from __future__ import annotations

from pathlib import Path

from punctures.datasets import catalog
from punctures.datasets.catalog import DatasetEntry
from punctures.pipeline.episodes import EpisodeSet, from_split


def open_episodes(
    ref: str, catalog_path: Path | None = None, default_split: str = "test"
) -> tuple[EpisodeSet, DatasetEntry]:
    """Read one split of a catalogued dataset version, refusing one whose bytes changed."""
    split, entry = catalog.open_split(ref, catalog_path, default_split)
    return from_split(split), entry
