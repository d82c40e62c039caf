"""Interval estimates for the benchmark: interquartile mean, stratified bootstrap confidence intervals,
paired differences and the probability of improvement.

Few episodes per controller need interval estimates rather than point means (Agarwal et al., "Deep RL at
the edge of the statistical precipice", NeurIPS 2021). The conventions here follow theirs:

* the **interquartile mean** (IQM) is the mean of the middle 50 % of the values (``trim_mean(x, 0.25)``);
* the **stratified bootstrap** resamples episodes with replacement *within* each stratum (a scenario
  family: the random scenarios, each named scenario, each file), so that every resample keeps the run's mix
  of families; the interval is the percentile interval of the statistic over the resamples (what
  ``scipy.stats.bootstrap(..., method="percentile")`` computes with one sample per stratum, here also for
  strata of a single episode, which scipy refuses);
* the **probability of improvement** of A over B on paired episodes is the share of pairs in which A is
  better, ties counting one half: ``P(A > B) = mean(1[a > b] + 0.5 1[a == b])``.

Every resampling draws from a generator seeded by the caller: the same inputs give the same interval.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy import stats

CONFIDENCE = 0.95
N_RESAMPLES = 2000


def iqm(x) -> float:
    """Interquartile mean: the mean of the values between the 25th and 75th percentiles."""
    x = np.asarray(x, dtype=float)
    if x.size == 0:
        return float("nan")
    return float(stats.trim_mean(x, 0.25))


def _check(x, strata) -> tuple[np.ndarray, list[np.ndarray]]:
    x = np.asarray(x, dtype=float).reshape(-1)
    if strata is None:
        strata = np.zeros(x.size, dtype=int)
    strata = np.asarray(strata).reshape(-1)
    if strata.size != x.size:
        raise ValueError(f"strata must have one label per value ({x.size}), got {strata.size}")
    groups = [x[strata == s] for s in sorted(set(strata.tolist()), key=str)]
    return x, groups


@dataclass(frozen=True)
class Interval:
    """A point estimate with its confidence interval."""

    estimate: float
    low: float
    high: float

    def as_dict(self) -> dict:
        return {"estimate": self.estimate, "ci_low": self.low, "ci_high": self.high}


def _mean(x, axis=-1):
    return np.mean(x, axis=axis)


def _iqm(x, axis=-1):
    return stats.trim_mean(x, 0.25, axis=axis)


STATISTICS = {"mean": _mean, "iqm": _iqm}


def bootstrap_ci(x, strata=None, statistic: str = "mean", confidence: float = CONFIDENCE,
                 n_resamples: int = N_RESAMPLES, seed: int = 0) -> Interval:
    """Stratified bootstrap confidence interval of ``statistic`` ("mean" or "iqm") of ``x``.

    ``strata``: one label per value (default: one stratum). Values are resampled with replacement within
    their stratum and the statistic is taken over the pooled resample (percentile interval).
    With a single value (or none) the interval is that value (or NaN).
    """
    if statistic not in STATISTICS:
        raise ValueError(f"statistic must be one of {tuple(STATISTICS)}, got {statistic!r}")
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must be in (0, 1), got {confidence!r}")
    if int(n_resamples) < 1:
        raise ValueError(f"n_resamples must be >= 1, got {n_resamples!r}")
    x, groups = _check(x, strata)
    fn = STATISTICS[statistic]
    if x.size == 0:
        return Interval(float("nan"), float("nan"), float("nan"))
    est = float(fn(np.concatenate(groups)))
    if x.size == 1 or all(np.ptp(g) == 0.0 for g in groups):
        return Interval(est, est, est)  # no spread within any stratum: every resample is the same
    rng = np.random.default_rng(seed)
    parts = [g[rng.integers(0, g.size, size=(int(n_resamples), g.size))] for g in groups]
    boot = fn(np.concatenate(parts, axis=1), axis=1)
    alpha = (1.0 - confidence) / 2.0
    low, high = np.quantile(boot, [alpha, 1.0 - alpha])
    return Interval(est, float(low), float(high))


def probability_of_improvement(a, b, higher_is_better: bool = True) -> float:
    """Share of the paired values in which ``a`` is better than ``b`` (ties count one half)."""
    a = np.asarray(a, dtype=float).reshape(-1)
    b = np.asarray(b, dtype=float).reshape(-1)
    if a.shape != b.shape:
        raise ValueError(f"a and b must be paired (same length), got {a.size} and {b.size}")
    if a.size == 0:
        return float("nan")
    d = a - b if higher_is_better else b - a
    return float(np.mean((d > 0) + 0.5 * (d == 0)))


def paired_comparison(a, b, strata=None, higher_is_better: bool = True, confidence: float = CONFIDENCE,
                      n_resamples: int = N_RESAMPLES, seed: int = 0) -> dict:
    """Paired comparison of ``a`` against ``b`` (the same episodes): mean difference ``a - b`` with its
    standard error and stratified bootstrap CI, and the probability of improvement with its CI (the pairs
    resampled together)."""
    a = np.asarray(a, dtype=float).reshape(-1)
    b = np.asarray(b, dtype=float).reshape(-1)
    if a.shape != b.shape:
        raise ValueError(f"a and b must be paired (same length), got {a.size} and {b.size}")
    d = a - b
    n = d.size
    ci = bootstrap_ci(d, strata, "mean", confidence, n_resamples, seed)
    # The probability of improvement is the mean of the per-pair scores 1[better] + 0.5 1[tie]: its
    # bootstrap is the bootstrap of that mean.
    score = ((d > 0) if higher_is_better else (d < 0)) + 0.5 * (d == 0)
    poi = bootstrap_ci(score.astype(float), strata, "mean", confidence, n_resamples, seed + 1)
    return {"n_episodes": int(n), "mean": float(d.mean()) if n else float("nan"),
            "se": float(d.std(ddof=1) / np.sqrt(n)) if n > 1 else float("nan"),
            "ci_low": ci.low, "ci_high": ci.high,
            "probability_of_improvement": poi.estimate, "poi_ci_low": poi.low, "poi_ci_high": poi.high}


def episodes_to_detect(sd_paired: float, difference: float, confidence: float = CONFIDENCE) -> int:
    """Paired episodes needed for a difference ``difference`` to put the CI's half-width below it: the
    smallest n with ``z sd / sqrt(n) <= difference`` (z of the two-sided ``confidence``)."""
    if not (np.isfinite(sd_paired) and sd_paired >= 0):
        raise ValueError(f"sd_paired must be a finite number >= 0, got {sd_paired!r}")
    if not difference > 0:
        raise ValueError(f"difference must be > 0, got {difference!r}")
    z = stats.norm.ppf(0.5 + confidence / 2.0)
    return max(2, int(np.ceil((z * sd_paired / difference) ** 2)))


def describe(x, strata=None, confidence: float = CONFIDENCE, n_resamples: int = N_RESAMPLES,
             seed: int = 0) -> dict:
    """Mean, IQM and the stratified bootstrap CI of the mean of ``x`` (NaNs dropped with their strata)."""
    x = np.asarray(x, dtype=float).reshape(-1)
    s = None if strata is None else np.asarray(strata).reshape(-1)
    ok = np.isfinite(x)
    x = x[ok]
    s = None if s is None else s[ok]
    ci = bootstrap_ci(x, s, "mean", confidence, n_resamples, seed)
    return {"n": int(x.size), "mean": ci.estimate, "iqm": iqm(x), "ci_low": ci.low, "ci_high": ci.high}


__all__: Sequence[str] = ("Interval", "bootstrap_ci", "describe", "episodes_to_detect", "iqm",
                          "paired_comparison", "probability_of_improvement")
