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


def _check_bootstrap(statistic: str, confidence: float, n_resamples: int) -> None:
    if statistic not in STATISTICS:
        raise ValueError(f"statistic must be one of {tuple(STATISTICS)}, got {statistic!r}")
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must be in (0, 1), got {confidence!r}")
    if int(n_resamples) < 1:
        raise ValueError(f"n_resamples must be >= 1, got {n_resamples!r}")


def bootstrap_ci(x, strata=None, statistic: str = "mean", confidence: float = CONFIDENCE,
                 n_resamples: int = N_RESAMPLES, seed: int = 0) -> Interval:
    """Stratified bootstrap confidence interval of ``statistic`` ("mean" or "iqm") of ``x``.

    ``strata``: one label per value (default: one stratum). Values are resampled with replacement within
    their stratum and the statistic is taken over the pooled resample (percentile interval).
    With a single value (or none) the interval is that value (or NaN).
    """
    _check_bootstrap(statistic, confidence, n_resamples)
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


def _runs_matrix(scores) -> np.ndarray:
    x = np.asarray(scores, dtype=float)
    if x.ndim != 2 or x.shape[0] < 1 or x.shape[1] < 1:
        raise ValueError(f"scores must be a (runs, episodes) matrix, got shape {x.shape}")
    if not np.all(np.isfinite(x)):
        raise ValueError("scores must be finite")
    return x


def runs_bootstrap_ci(scores, statistic: str = "iqm", confidence: float = CONFIDENCE,
                      n_resamples: int = N_RESAMPLES, seed: int = 0) -> Interval:
    """CI of ``statistic`` over a ``(runs, episodes)`` score matrix (runs: training seeds of one
    configuration; episodes: the same evaluation episodes for every run).

    Each resample draws the runs with replacement and the episodes with replacement (a two-level bootstrap:
    the drawn runs are scored on the drawn episodes) and takes the statistic over the resampled matrix.
    Both the seed-to-seed and the scenario-to-scenario spread widen the interval, so that one lucky seed
    cannot make a configuration look better than it is. (Drawing the runs anew for every episode, as
    rliable's stratified bootstrap does per task, averages a seed's consistent advantage away over many
    episodes: on synthetic data with a seed effect its 95 % interval covered the true mean 78 % of the
    time.)
    """
    _check_bootstrap(statistic, confidence, n_resamples)
    x = _runs_matrix(scores)
    fn = STATISTICS[statistic]
    est = float(fn(x.reshape(-1)))
    if np.ptp(x) == 0.0:
        return Interval(float(x.flat[0]), float(x.flat[0]), float(x.flat[0]))
    n_runs, n_eps = x.shape
    rng = np.random.default_rng(seed)
    boot = np.empty(int(n_resamples))
    for b in range(int(n_resamples)):
        rows = rng.integers(0, n_runs, size=n_runs)
        cols = rng.integers(0, n_eps, size=n_eps)
        boot[b] = fn(x[np.ix_(rows, cols)].reshape(-1))
    alpha = (1.0 - confidence) / 2.0
    low, high = np.quantile(boot, [alpha, 1.0 - alpha])
    return Interval(est, float(low), float(high))


def runs_summary(scores, reference=None, higher_is_better: bool = True, confidence: float = CONFIDENCE,
                 n_resamples: int = N_RESAMPLES, seed: int = 0) -> dict:
    """Across-runs summary of a ``(runs, episodes)`` score matrix: mean and IQM with their
    :func:`runs_bootstrap_ci` intervals, each run's mean, and, with ``reference`` (one score per episode,
    e.g. a deterministic baseline on the same episodes), the paired difference ``scores - reference``
    (mean and IQM with intervals, and the probability of improvement over all run-episode pairs)."""
    x = _runs_matrix(scores)
    mean = runs_bootstrap_ci(x, "mean", confidence, n_resamples, seed)
    q = runs_bootstrap_ci(x, "iqm", confidence, n_resamples, seed)
    out = {"n_runs": int(x.shape[0]), "n_episodes": int(x.shape[1]),
           "mean": mean.estimate, "mean_ci_low": mean.low, "mean_ci_high": mean.high,
           "iqm": q.estimate, "iqm_ci_low": q.low, "iqm_ci_high": q.high,
           "run_means": [float(v) for v in x.mean(axis=1)]}
    if reference is not None:
        r = np.asarray(reference, dtype=float).reshape(-1)
        if r.size != x.shape[1]:
            raise ValueError(f"reference must hold one score per episode ({x.shape[1]}), got {r.size}")
        d = x - r[None, :]
        dm = runs_bootstrap_ci(d, "mean", confidence, n_resamples, seed + 1)
        dq = runs_bootstrap_ci(d, "iqm", confidence, n_resamples, seed + 2)
        score = ((d > 0) if higher_is_better else (d < 0)) + 0.5 * (d == 0)
        out.update({"diff_mean": dm.estimate, "diff_ci_low": dm.low, "diff_ci_high": dm.high,
                    "diff_iqm": dq.estimate, "diff_iqm_ci_low": dq.low, "diff_iqm_ci_high": dq.high,
                    "probability_of_improvement": float(score.mean()),
                    "run_diff_means": [float(v) for v in d.mean(axis=1)]})
    return out


__all__: Sequence[str] = ("Interval", "bootstrap_ci", "describe", "episodes_to_detect", "iqm",
                          "paired_comparison", "probability_of_improvement", "runs_bootstrap_ci", "runs_summary")
