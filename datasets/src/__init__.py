"""Datasets: recipes that turn MCAP recordings into versioned, checksummed Parquet splits.

`load_recipe` gives a `Recipe` (which episodes, the window kept, the split policy);
`build_dataset` reads the recordings and writes the splits and a catalog entry;
`load_catalog` opens catalog.yaml (immutable versions, checksums) and `verify_entry`
checks a version against its files; `import_csv` turns other labs' CSV files into a
campaign folder. `punctures.datasets.publish.publish` writes a Hugging Face loadable
folder. Modules, in the order data flows: `mcap_scan`, `reader`, `recipes`, `splits`,
`parquet_io`, `build`, `catalog`, `publish`, `csv_import`. Formats:
docs/dataset-format.md (the split contract) and docs/datasets.md.

Every name loads its module on first use (`punctures.lazy`): pyarrow only with the
modules that write or read Parquet.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from punctures.lazy import lazy_exports

__all__ = [
    "BuildResult",
    "Catalog",
    "DatasetEntry",
    "Recipe",
    "build_dataset",
    "import_csv",
    "load_catalog",
    "load_recipe",
    "verify_entry",
]

if TYPE_CHECKING:
    from punctures.datasets.build import BuildResult, build_dataset
    from punctures.datasets.catalog import Catalog, DatasetEntry, load_catalog, verify_entry
    from punctures.datasets.csv_import import import_csv
    from punctures.datasets.recipes import Recipe, load_recipe
else:
    __getattr__, __dir__ = lazy_exports(
        __name__,
        {
            "build": ["BuildResult", "build_dataset"],
            "catalog": ["Catalog", "DatasetEntry", "load_catalog", "verify_entry"],
            "csv_import": ["import_csv"],
            "recipes": ["Recipe", "load_recipe"],
        },
    )
