# The repository's dataset catalog: every dataset version built here, with its recipe,
# sources and checksums (DESIGN section 6). Empty until `punctures datasets build`.
datasets: []
