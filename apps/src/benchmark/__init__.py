"""Benchmarks of the detectors beyond the paper's conditions (docs/benchmark.md).

`timing` is the sweep-timing study: accuracy against the perturbation's timing, the
front of time to verdict against accuracy, and the recommended fast protocol.
"""
