"""How far a candidate's statistics are from the paper's: a sum of squared z-scores.

Each statistic's difference from the paper's value is divided by the standard error of
that difference, so no weight is chosen by hand and the objective is a chi-square: about
one per statistic is as close as the data can tell. Both sides are measured: the paper's
value on one campaign's test split, the candidate's as the mean over C campaigns (`chain.
pooled`) of test splits of the same size, so with s the standard error of one such split
the difference has sqrt(s^2 + s^2 / C) = s sqrt(1 + 1/C). Pooling campaigns thus averages
the simulator's draw away but never makes the paper's own number more certain than its
one campaign made it, and every statistic keeps its weight relative to the others for
any C (with the counts summed instead, a published 1.0 would gain weight faster than the
rest, its binomial error shrinking as 1/n rather than 1/sqrt(n)).

s, on one campaign's test split (the pooled counts over C):

- accuracy, precision and recall: binomial, with the paper's value as the proportion
  (Agresti-Coull: two successes and two failures added, so a published 1.0 still has
  an error); over the test episodes for accuracy, the punctured test episodes for
  recall and precision (a detector near the paper's flags about that many).
- the autoencoder's punctured:working error ratio, on a log scale: reconstruction
  errors are taken as exponential (coefficient of variation 1), so the log of a mean
  over n episodes has a standard error of 1/sqrt(n) and the log ratio the sum of both.

A detector setting the paper does not publish is a nuisance parameter, profiled out as
in a profile likelihood: the one-class SVM's statistics are taken at the setting (`nu`
and kernel width) of `chain.OCSVM_SETTINGS` whose terms sum lowest (`profiled_setting`),
so the fit moves the rig for what the rig changes, not for a false-alarm rate those
settings fix.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from punctures.apps.calibration.chain import ChainResult, OcsvmSetting
from punctures.apps.calibration.targets import CalibrationTarget, Statistic, TargetStatistic
from punctures.pipeline.kinds import DetectorKind

# what a candidate whose statistics cannot be computed scores: worse than any real one
FAILED = 1e12


@dataclass(frozen=True)
class Term:
    """One statistic's part of the objective."""

    name: str
    paper: float
    measured: float
    z: float


def standard_error(statistic: TargetStatistic, result: ChainResult) -> float:
    """The standard error of the difference between the paper's `statistic` and
    `result`'s: s sqrt(1 + 1/C), s on one of `result`'s C campaigns (module doc)."""
    c = max(result.campaigns, 1)
    episodes, punctured = result.episodes / c, result.punctured / c
    if statistic.statistic == Statistic.ERROR_RATIO:
        one = math.sqrt(1 / max(episodes - punctured, 1) + 1 / max(punctured, 1))
    else:
        n = episodes if statistic.statistic == Statistic.ACCURACY else punctured
        p = (n * statistic.paper + 2) / (n + 4)
        one = math.sqrt(p * (1 - p) / (n + 4))
    return one * math.sqrt(1 + 1 / c)


def _term(s: TargetStatistic, measured: float, result: ChainResult) -> Term:
    if s.statistic == Statistic.ERROR_RATIO:
        ok = math.isfinite(measured) and measured > 0
        diff = math.log(measured) - math.log(s.paper) if ok else math.nan
    else:
        diff = measured - s.paper
    return Term(s.name, s.paper, measured, diff / standard_error(s, result))


def _chi2(terms: list[Term]) -> float:
    value = sum(t.z**2 for t in terms)
    return value if math.isfinite(value) else FAILED


def profiled_setting(target: CalibrationTarget, result: ChainResult) -> OcsvmSetting | None:
    """The one-class SVM setting whose statistics come closest to the paper's, the
    smallest `nu` and `gamma` among equals (None: the result has no alternatives, and
    the trained detector's own statistics stand)."""
    ocsvm = [s for s in target.statistics if s.detector == DetectorKind.OCSVM]
    by_setting = result.ocsvm_by_setting
    if not by_setting or not ocsvm:
        return None
    return min(
        by_setting,
        key=lambda setting: (
            _chi2([_term(s, by_setting[setting][s.name], result) for s in ocsvm]),
            setting,
        ),
    )


@dataclass(frozen=True)
class Scored:
    """A result with its terms, their objective and the profiled one-class SVM setting."""

    result: ChainResult
    objective: float
    terms: list[Term]
    ocsvm: OcsvmSetting | None  # `profiled_setting`


def score(target: CalibrationTarget, result: ChainResult) -> Scored:
    """Every target statistic's term (the one-class SVM's at `profiled_setting`, found
    once) and their sum of squared z-scores (`FAILED` when a statistic could not be
    computed)."""
    measured = dict(result.statistics)
    setting = profiled_setting(target, result)
    if setting is not None:
        measured |= result.ocsvm_by_setting[setting]
    found = [_term(s, measured[s.name], result) for s in target.statistics]
    return Scored(result, _chi2(found), found, setting)


def terms(target: CalibrationTarget, result: ChainResult) -> list[Term]:
    """Every target statistic: the paper's value, the candidate's, the z-score (`score`)."""
    return score(target, result).terms


def objective(target: CalibrationTarget, result: ChainResult) -> float:
    """The sum of squared z-scores (`score`)."""
    return score(target, result).objective


_DETECTION = ("accuracy", "precision", "recall")


def describe_terms(measured: list[Term], ocsvm: OcsvmSetting | None) -> str:
    """The measured statistics in one line: the autoencoder's error ratio, then each
    detector's accuracy, precision and recall (the one-class SVM's at `ocsvm`)."""
    m = {t.name: t.measured for t in measured}

    def detection(kind: str) -> str:
        acc, prec, rec = (m.get(f"{kind} {s}", math.nan) for s in _DETECTION)
        setting = f" at {ocsvm.describe()}" if kind == "ocsvm" and ocsvm else ""
        return f"{kind}{setting} {100 * acc:.2f} % (P {prec:.2f}, R {rec:.2f})"

    return f"autoencoder error ratio 1:{m.get('autoencoder error_ratio', math.nan):.1f}; " + (
        "; ".join(detection(k) for k in ("autoencoder", "ocsvm", "iforest"))
    )
