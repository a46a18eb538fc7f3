"""Datasets: recipes that turn MCAP recordings into versioned, checksummed Parquet splits.

Modules, in the order data flows: `mcap_scan` (streaming, vectorised MCAP reading),
`reader` (episodes with labels, signals and quality; what is left out and why),
`recipes` (selection, window, split policy, requirements), `splits` (stratified, seeded
assignment), `split_format` (the split schema, byte-stable writing, reading back),
`build` (the two streaming passes), `catalog` (catalog.yaml: immutable versions,
checksums, path safety, opening a split by NAME@VERSION:split), `publish` (a Hugging Face loadable folder), `csv_import` (other labs' CSV files into MCAP).
Formats: docs/dataset-format.md (the split contract) and docs/datasets.md.
"""
