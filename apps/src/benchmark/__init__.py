"""Benchmarks of the detectors beyond the paper's conditions (docs/benchmark.md).

`punctures benchmark SUITE --out DIR`: `suite` reads and validates suites (`load_suite`,
the built-in `robustness`), `run` records or reuses each condition's campaign, trains
every detector once per seed on the nominal training data and scores every condition at
the deployable threshold (`run_benchmark`), `leaderboard` turns the stored per-episode
scores into the leaderboard's JSON, markdown and figures (`recompute` checks a stored one).

`timing` is the sweep-timing study: accuracy against the perturbation's timing, the
front of time to verdict against accuracy, and the recommended fast protocol.
"""
