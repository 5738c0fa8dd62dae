"""Statistics over seeds: mean J with a t-interval, win probabilities, a paired test.

* :func:`mean_interval`: the mean of J over seeds with a two-sided Student-t
  interval (scipy.stats.t). One seed gives no interval (reported as such). A
  diverged run has J = inf, which makes the mean inf: a controller that
  diverges on some seed is reported as diverging, not averaged away.
* :func:`win_fractions`: per seed, the controller with the lowest J wins (ties
  share the win); the fraction of seeds each wins.
* :func:`paired_test`: the Wilcoxon signed-rank test (two-sided,
  scipy.stats.wilcoxon, exact null distribution for n <= 50 without ties) of the
  winner's J against the runner-up's on their common seeds. The test uses only
  the signs and the ranks of the differences, so a diverged run (inf) enters as
  the largest difference. With n paired seeds the smallest two-sided p is
  2 / 2^n: at alpha = 0.05 it takes at least 6 seeds to declare any winner
  significant.
* :func:`near_test`: whether a controller is within a factor (1.1: within 10 %) of
  the cell's best, by the one-sided Wilcoxon signed-rank test of
  ``factor * J_best - J_candidate > 0`` on their common seeds (one controller
  best or within 10 % of the best everywhere). With n seeds the smallest one-sided p
  is 1 / 2^n (1e-3 at 10 seeds).
* :func:`nees` and :func:`anees_band`: a filter's normalized estimation error squared,
  e^T P^-1 e, per sample, and the two-sided chi-square interval of its average over M runs
  (Bar-Shalom, Li, Kirubarajan, *Estimation with Applications to Tracking and Navigation*,
  Sec. 5.4): a consistent filter's average NEES of an n-vector is n, inside the interval
  at the interval's rate.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Mapping, Sequence

import numpy as np

ALPHA = 0.05
"""Significance level of the paired test."""
CONFIDENCE = 0.95
"""Level of the interval on the mean."""
PAIRED_TEST = "Wilcoxon signed-rank, two-sided, winner vs runner-up on common seeds (scipy.stats.wilcoxon)"


@dataclass(frozen=True)
class Interval:
    """Mean of a sample with its two-sided t-interval; ``low``/``high`` NaN when n < 2."""

    mean: float
    low: float
    high: float
    n: int
    n_inf: int
    """How many values were inf (diverged runs)."""

    @property
    def half_width(self) -> float:
        return (self.high - self.low) / 2.0

    def as_dict(self) -> dict:
        return {"mean": self.mean, "low": self.low, "high": self.high, "n": self.n, "n_diverged": self.n_inf}


def mean_interval(values: Sequence[float], confidence: float = CONFIDENCE) -> Interval:
    """Mean and t-interval of ``values`` (the seeds' J)."""
    from scipy import stats

    x = np.asarray(values, dtype=float)
    n = int(x.size)
    n_inf = int(np.isinf(x).sum())
    if n == 0:
        return Interval(math.nan, math.nan, math.nan, 0, 0)
    if n_inf:
        return Interval(math.inf, math.inf, math.inf, n, n_inf)
    mean = float(x.mean())
    if n < 2:
        return Interval(mean, math.nan, math.nan, n, 0)
    sem = float(x.std(ddof=1)) / math.sqrt(n)
    half = float(stats.t.ppf(0.5 + confidence / 2.0, n - 1)) * sem
    return Interval(mean, mean - half, mean + half, n, 0)


def win_fractions(costs: Mapping[str, Sequence[float]]) -> dict[str, float]:
    """Fraction of seeds each controller has the lowest J; ``costs[name][i]`` is seed i's J.

    Ties (including all-inf) share the seed's win equally.
    """
    names = list(costs)
    m = np.array([np.asarray(costs[n], dtype=float) for n in names])  # (controllers, seeds)
    n_seeds = m.shape[1]
    wins = np.zeros(len(names))
    for j in range(n_seeds):
        col = m[:, j]
        best = np.flatnonzero(col == col.min())
        wins[best] += 1.0 / len(best)
    return {n: float(w / n_seeds) if n_seeds else math.nan for n, w in zip(names, wins)}


@dataclass(frozen=True)
class PairedTest:
    """Winner vs runner-up on their common seeds."""

    winner: str
    runner_up: str
    n: int
    """Seeds with a nonzero difference that entered the test."""
    p_value: float
    significant: bool

    def as_dict(self) -> dict:
        return {"winner": self.winner, "runner_up": self.runner_up, "n": self.n,
                "p_value": self.p_value, "significant": self.significant}


def paired_test(winner: Sequence[float], runner_up: Sequence[float], *, names=("winner", "runner_up"),
                alpha: float = ALPHA) -> PairedTest:
    """Wilcoxon signed-rank test of ``runner_up - winner`` over seeds (pairs where both are inf dropped)."""
    from scipy import stats

    a = np.asarray(winner, dtype=float)
    b = np.asarray(runner_up, dtype=float)
    keep = ~(np.isinf(a) & np.isinf(b))
    a, b = a[keep], b[keep]
    # Only ranks and signs matter: map inf to a value above every finite difference.
    big = np.nanmax(np.abs(np.where(np.isfinite(np.r_[a, b]), np.r_[a, b], 0.0))) * 4.0 + 1.0
    d = np.where(np.isfinite(b), b, big) - np.where(np.isfinite(a), a, big)
    d = d[d != 0.0]
    if d.size == 0:
        return PairedTest(names[0], names[1], 0, 1.0, False)
    p = float(stats.wilcoxon(d, alternative="two-sided").pvalue)
    return PairedTest(names[0], names[1], int(d.size), p, bool(p < alpha))


@dataclass(frozen=True)
class NearTest:
    """Candidate against the cell's best: is it within ``factor`` of the best's J?"""

    candidate: str
    best: str
    factor: float
    ratio: float
    """mean J of the candidate / mean J of the best (1 for the best itself; inf if it diverged)."""
    within: bool
    """ratio <= factor (by the means)."""
    p_value: float
    """One-sided Wilcoxon p of ``factor * J_best - J_candidate > 0``; 0 for the best itself."""
    significant: bool
    """p_value < alpha: within ``factor`` of the best, significantly (the best itself: True)."""

    def as_dict(self) -> dict:
        return {"candidate": self.candidate, "best": self.best, "factor": self.factor, "ratio": self.ratio,
                "within": self.within, "p_value": self.p_value, "significant": self.significant}


def near_test(candidate: Sequence[float], best: Sequence[float], *, factor: float = 1.1,
              names=("candidate", "best"), alpha: float = ALPHA) -> NearTest:
    """Is ``candidate`` within ``factor`` of ``best`` (paired by seed)? Ratio of means, and the
    one-sided Wilcoxon signed-rank test of d = factor * best - candidate > 0 (a diverged
    candidate run, inf, is the most negative difference; a diverged best run the most positive)."""
    from scipy import stats

    a = np.asarray(candidate, dtype=float)
    b = np.asarray(best, dtype=float)
    if names[0] == names[1]:
        return NearTest(names[0], names[1], factor, 1.0, True, 0.0, True)
    ma, mb = float(np.mean(a)) if a.size else math.nan, float(np.mean(b)) if b.size else math.nan
    ratio = math.inf if math.isinf(ma) else (ma / mb if mb > 0 else math.nan)
    fb = factor * b
    finite = np.r_[a, fb][np.isfinite(np.r_[a, fb])]
    big = (np.max(np.abs(finite)) if finite.size else 0.0) * 4.0 + 1.0
    d = np.where(np.isfinite(fb), fb, big) - np.where(np.isfinite(a), a, big)
    d = d[d != 0.0]
    p = float(stats.wilcoxon(d, alternative="greater").pvalue) if d.size else 1.0
    return NearTest(names[0], names[1], factor, ratio, bool(ratio <= factor), p, bool(p < alpha))


def ranking(means: Mapping[str, float]) -> list[str]:
    """Names sorted by mean J, best (lowest) first; ties by name."""
    return sorted(means, key=lambda n: (means[n], n))


def nees(errors: np.ndarray, covariances: np.ndarray) -> np.ndarray:
    """e_k^T P_k^-1 e_k per sample: ``errors`` (N, n) = estimate - truth, ``covariances`` (N, n, n)."""
    e = np.asarray(errors, float)
    P = np.asarray(covariances, float)
    return np.einsum("ki,ki->k", e, np.linalg.solve(P, e[..., None])[..., 0])


def anees_band(n: int, runs: int, confidence: float = 0.95) -> tuple[float, float]:
    """The interval that the average NEES of an n-vector over ``runs`` independent runs lies in,
    for a consistent filter, with probability ``confidence``: chi2(n runs) quantiles / runs."""
    from scipy.stats import chi2

    lo, hi = chi2.ppf([(1 - confidence) / 2, (1 + confidence) / 2], n * runs)
    return float(lo / runs), float(hi / runs)
