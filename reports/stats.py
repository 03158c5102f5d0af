"""Comparisons across seeds for the report's verdicts and headline marks.

Two estimators run on the same seeds see the same data, so they are compared seed by seed:
the paired differences d_s = a_s - b_s over the seeds both have a finite value for, their mean
and a two-sided Student t confidence interval (the report's level is 1 - the suite's
chi-square alpha, so one knob sets every interval on the page; :data:`CONFIDENCE` when none is
given), and the counts of seeds
where each is lower (a sign test). "a is lower than b beyond the seed spread" means the whole
interval is below 0; with fewer than 2 paired seeds nothing is claimed.

:func:`rank` orders candidates by their mean and finds the leaders: the lowest-mean candidate
and every candidate whose difference from it is within the seed spread. The leaders are
``separated`` when each of them is lower than each other candidate beyond the spread; only
then does the report mark them best or name them in a verdict.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
from scipy import stats

from slamcmp.reports.text import coverage

CONFIDENCE = 0.95  # of the paired-difference interval


@dataclass(frozen=True)
class Paired:
    """a - b over the n seeds both have: mean difference and its CONFIDENCE interval
    (lo, hi; NaN below 2 seeds), in the unit of the values; a_lower / b_lower: the seeds
    where a (b) is strictly lower; p_sign: two-sided sign-test p-value of those counts."""

    n: int
    mean_diff: float
    lo: float
    hi: float
    a_lower: int
    b_lower: int
    p_sign: float

    @property
    def a_better(self) -> bool:
        """a is lower than b beyond the seed spread (the interval is below 0)."""
        return self.n >= 2 and self.hi < 0.0

    @property
    def b_better(self) -> bool:
        return self.n >= 2 and self.lo > 0.0


def paired(a: Mapping[int, float], b: Mapping[int, float],
           confidence: float = CONFIDENCE) -> Paired:
    """The paired comparison of per-seed values ``a`` and ``b`` (seed -> value)."""
    seeds = sorted(s for s in set(a) & set(b)
                   if math.isfinite(a[s]) and math.isfinite(b[s]))
    d = np.array([a[s] - b[s] for s in seeds], dtype=np.float64)
    n = len(d)
    if n == 0:
        return Paired(0, math.nan, math.nan, math.nan, 0, 0, math.nan)
    m = float(d.mean())
    if n >= 2:
        half = float(stats.t.ppf(0.5 + confidence / 2, n - 1) * d.std(ddof=1) / math.sqrt(n))
        lo, hi = m - half, m + half
    else:
        lo = hi = math.nan
    a_lo, b_lo = int((d < 0).sum()), int((d > 0).sum())
    k = a_lo + b_lo
    p = float(stats.binomtest(a_lo, k, 0.5).pvalue) if k else 1.0
    return Paired(n, m, lo, hi, a_lo, b_lo, p)


@dataclass(frozen=True)
class Ranking:
    """Candidates (name -> per-seed values) ordered by mean, lowest first (``order``, with
    ``means``); best: the first; vs_best[name]: paired(name, best); leaders: best and every
    candidate within the seed spread of it; separated: every leader is lower than every
    other candidate beyond the spread (False when all candidates lead, or below 2 seeds);
    n_seeds: the most seeds any candidate has; confidence: the level of the intervals."""

    order: tuple[str, ...]
    means: dict[str, float]
    best: str | None
    vs_best: dict[str, Paired]
    leaders: tuple[str, ...]
    separated: bool
    n_seeds: int
    confidence: float = CONFIDENCE

    @property
    def level(self) -> str:
        """The confidence level as the page prints it ("95%")."""
        return coverage(1.0 - self.confidence)

    @property
    def marked(self) -> tuple[str, ...]:
        """The candidates the report may call best: the leaders when separated, else none."""
        return self.leaders if self.separated else ()

    def beaten(self) -> tuple[str, ...]:
        """Candidates the best is lower than beyond the seed spread, in order."""
        return tuple(n for n in self.order if n in self.vs_best and self.vs_best[n].b_better)


def rank(values: Mapping[str, Mapping[int, float]], *, higher_is_better: bool = False,
         confidence: float = CONFIDENCE) -> Ranking:
    """Rank candidates by mean over their finite per-seed values (see the module docstring).
    ``higher_is_better`` ranks by the negated values: ``means`` are as given, ``vs_best``
    compares the negated values (its "lower" is "better")."""
    sign = -1.0 if higher_is_better else 1.0
    vals = {k: {s: sign * float(v) for s, v in d.items() if math.isfinite(float(v))}
            for k, d in values.items()}
    vals = {k: d for k, d in vals.items() if d}
    means = {k: float(np.mean(list(d.values()))) for k, d in vals.items()}
    order = tuple(sorted(means, key=lambda k: (means[k], k)))
    n_seeds = max((len(d) for d in vals.values()), default=0)
    shown = {k: sign * v for k, v in means.items()}
    if not order:
        return Ranking((), {}, None, {}, (), False, 0, confidence)
    best = order[0]
    vs = {k: paired(vals[k], vals[best], confidence) for k in order[1:]}
    leaders = (best,) + tuple(k for k in order[1:] if not vs[k].a_better and not vs[k].b_better)
    others = [k for k in order if k not in leaders]
    separated = bool(others) and all(
        paired(vals[lead], vals[o], confidence).a_better for lead in leaders for o in others)
    return Ranking(order, shown, best, vs, leaders, separated, n_seeds, confidence)


__all__ = ["CONFIDENCE", "Paired", "Ranking", "paired", "rank"]
