"""Pipeline: features, puncture detectors, the severity model and evaluation (not built yet)."""
