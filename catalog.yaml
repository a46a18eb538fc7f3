# The repository's dataset catalog: every dataset version built here, with its recipe,
# sources and checksums (docs/datasets.md). Empty until `punctures datasets build`.
datasets: []
