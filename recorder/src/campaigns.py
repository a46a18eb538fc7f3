"""The paper's campaigns as blocks of identical episodes (paper III-C; docs/design.md, "Datasets").

Counts are the paper's: Dataset 1 has 1388 episodes (682 working, 706 punctured) over
chambers 1-7, about 100 per chamber and case; Dataset 2 has 99 (49 + 50) on chamber 4
with chambers 3 and 5 punctured; Dataset 3 has 103 (53 + 50) on chamber 3 with the tip
on a fixed object; the severity set has 50 per diameter on chamber 3. The paper does not
give Dataset 1-3's hole size: we use 1.06 mm, the middle of its severity needles.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

from punctures.recorder.conditions import Condition
from punctures.recorder.protocols import LOCALISATION, SEVERITY, Protocol
from punctures.recorder.rig import EpisodeRequest

LOCALISATION_DIAMETER_MM = 1.06
SEVERITY_DIAMETERS_MM = (0.0, 0.51, 1.06, 1.30, 2.00)
# 682 = 4 x 97 + 3 x 98 working, 706 = 6 x 101 + 100 punctured.
DATASET1_WORKING = (97, 98, 97, 98, 97, 98, 97)
DATASET1_PUNCTURED = (101, 101, 101, 101, 101, 101, 100)


@dataclass(frozen=True)
class Block:
    """`count` episodes of one protocol on one chamber under one condition."""

    dataset: str
    protocol: Protocol
    chamber: int
    condition: Condition
    count: int

    def requests(self) -> list[EpisodeRequest]:
        return [EpisodeRequest(self.protocol, self.chamber, self.condition)] * self.count


def _paper_blocks() -> Iterator[Block]:
    d = LOCALISATION_DIAMETER_MM
    for chamber, (working, punctured) in enumerate(
        zip(DATASET1_WORKING, DATASET1_PUNCTURED, strict=True), 1
    ):
        yield Block("dataset1", LOCALISATION, chamber, Condition(), working)
        yield Block("dataset1", LOCALISATION, chamber, Condition({chamber: d}), punctured)
    yield Block("dataset2", LOCALISATION, 4, Condition({3: d, 5: d}), 49)
    yield Block("dataset2", LOCALISATION, 4, Condition({3: d, 4: d, 5: d}), 50)
    yield Block("dataset3", LOCALISATION, 3, Condition(contact=True), 53)
    yield Block("dataset3", LOCALISATION, 3, Condition({3: d}, contact=True), 50)
    for diameter in SEVERITY_DIAMETERS_MM:
        condition = Condition({3: diameter}) if diameter else Condition()
        yield Block("severity", SEVERITY, 3, condition, 50)


PAPER_CAMPAIGN: tuple[Block, ...] = tuple(_paper_blocks())
