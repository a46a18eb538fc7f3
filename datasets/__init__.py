"""Datasets: recipes that turn MCAP recordings into versioned Parquet splits (not built yet)."""
