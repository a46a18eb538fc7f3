"""Pipeline, the learning core: features, puncture detectors, the severity model, evaluation."""
