"""The innovation-ratio detector: the response-ratio detector's rule on the innovation
ratio (`innovation.py`), the deflation pulse's own response relative to the inflation's.

Beyond the paper. It is kept apart from `detectors.py` only for that module's size; it
registers itself there like the others (`detectors` imports it last).
"""

from __future__ import annotations

from punctures.pipeline.detectors import ResponseRatioDetector, register
from punctures.pipeline.kinds import DetectorKind, FeatureSet


@register
class InnovationRatioDetector(ResponseRatioDetector):
    """One-sided robust z-score on the innovation ratio; beyond the paper.

    A punctured chamber has leaked its air before its deflation pulse, so what the tip
    does after the exhaust opens is the inflation's ringing running on, which
    `innovation.free_continuation` predicts and removes: the innovation is noise and
    the log ratio falls far below the working episodes'. Anomaly score:
    (median - x) / (1.4826 MAD) from working training data, as `ResponseRatioDetector`.
    """

    kind = DetectorKind.INNOVATION_RATIO
    feature_set = FeatureSet.INNOVATION
