"""The learning core's kinds that other layers name: which detector, which features.

Here, apart from `detectors` (torch, scikit-learn), so the command line can name its
defaults without importing them. Each detector class declares the features it reads
(`Detector.feature_set`): training and evaluation choose its inputs by that, never by
the detector's name.
"""

from __future__ import annotations

from enum import StrEnum


class DetectorKind(StrEnum):
    """Which detector; the value is the name in configurations, cards and model keys."""

    OCSVM = "ocsvm"
    IFOREST = "iforest"
    AUTOENCODER = "autoencoder"
    RESPONSE_RATIO = "response-ratio"
    INNOVATION_RATIO = "innovation-ratio"


class FeatureSet(StrEnum):
    """Which features a detector reads; the value is the name in detector cards."""

    PAPER60 = "paper60"  # the paper's sixty features (`features.FEATURE_NAMES`), then a selection
    RESPONSE = "response"  # the two response ratios (`response.RESPONSE_FEATURE_NAMES`)
    INNOVATION = "innovation"  # the innovation ratio (`innovation.INNOVATION_FEATURE_NAMES`)
