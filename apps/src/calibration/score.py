"""A rig profile scored against a calibration target over several campaigns.

One campaign's statistics are one draw: its seed draws the rig unit (each chamber's
cast spread) as well as every episode's variation, and on the paper's Dataset 1 one
profile's autoencoder error ratio ranges over a factor of two from seed to seed
(docs/simulator.md, section 11). The paper's own numbers are one such draw of its rig.
`score_profile` runs the calibration's chain (`chain.run_job`, what `calibrate`
evaluates) once per seed and keeps each campaign's statistics and objective, their
pool (as `calibrate --campaigns` pools them) and their spread, so a profile is judged
on what it does on average and on how far one campaign strays from that.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from punctures.apps.calibration.chain import (
    ChainJob,
    Mapper,
    pooled,
    run_in_process,
    run_job,
)
from punctures.apps.calibration.objective import Scored, score
from punctures.apps.calibration.targets import Statistic, get_target
from punctures.errors import InvalidInput
from punctures.recorder.sim.params import SimParams


@dataclass(frozen=True)
class ProfileScore:
    """A profile's statistics on each campaign, pooled, and their spread."""

    target: str
    seeds: tuple[int, ...]
    campaigns: tuple[Scored, ...]  # in the order of `seeds`
    pooled: Scored

    def spread(self) -> dict[str, float]:
        """Each target statistic's standard deviation across the campaigns (ddof 1; the
        error ratio's of its natural log, a ratio's spread being a factor); NaN for one
        campaign."""
        kinds = {s.name: s.statistic for s in get_target(self.target).statistics}
        out: dict[str, float] = {}
        for name, kind in kinds.items():
            values = np.array(
                [t.measured for c in self.campaigns for t in c.terms if t.name == name]
            )
            if kind == Statistic.ERROR_RATIO:
                values = np.log(values)
            out[name] = float(np.std(values, ddof=1)) if len(values) > 1 else math.nan
        return out


def score_profile(
    target: str,
    params: SimParams,
    seeds: Sequence[int],
    *,
    mapper: Mapper | None = None,
    fraction: float = 1.0,
    workdir: str | None = None,
) -> ProfileScore:
    """Run the target's chain on `params` for each seed (through `mapper`, default in this
    process) and score every campaign and their pool."""
    spec = get_target(target)  # an unknown or blind target is refused before anything runs
    if not seeds:
        raise InvalidInput("--seeds", "no seed given; give at least one, e.g. 0-4")
    values = params.to_dict()
    jobs = [ChainJob(target, values, seed, fraction, workdir) for seed in seeds]
    results = list((mapper or run_in_process)(run_job, jobs))
    return ProfileScore(
        target,
        tuple(seeds),
        tuple(score(spec, r) for r in results),
        score(spec, pooled(spec, results)),
    )
