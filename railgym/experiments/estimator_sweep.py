"""The divergence sweep: model mismatch, cold and warm starts, with and without the health monitor.

Part of ``python evaluate.py estimators`` (``railgym.experiments.estimators``, experiment D's setup): the
filters run on experiment A's supply-run inputs (the first ``duration`` seconds, paper preset) with the
estimator's R_r scaled by 13 factors 0.70, 0.75, ..., 1.30 and its R_s by 5 factors 0.70, 0.85, 1.00, 1.15,
1.30 (65 mismatches), started cold (x0 = 0, ``DEFAULT_P0``) and warm (x0 = the plant's initial state), by
three filters (the EKF, the paper's UKF and the UKF with filterpy's redrawn sigma points): 390 runs. Each
run carries the health monitor (``railgym.estimation.health.preset_limits`` of the paper preset), with the
supply's synchronous speed ``2 pi f / n_p`` as the speed reference (what a V/f drive asks for; the
reference is used only when no trusted estimate exists).

Scoring, per run (speed and T_L errors, T_L against the sample-average truth):

* the run's *mismatch-limited level* is the RMS error over the last ``LEVEL_S`` seconds of the *warm*
  run with the same filter and mismatch; its band is ``max(2 % of the state's scale, 2 x level)`` (scale:
  max |truth|, as in ``estimator_metrics``);
* *converged*: the 50 ms moving RMS error of both speed and T_L inside the band and held there for
  0.5 s (or to the next reset); the time to converge is measured from the start or from each reset,
  and the run must end inside the band. A segment cut short by another reset within 1 s is covered by
  the next one's limit. The worst over the run's start and resets is reported (None: never);
* *diverged*: the 50 ms moving RMS error of speed above max(5 bands, 20 % of its scale) or of T_L above
  max(5 bands, 100 % of its scale) (worse than knowing nothing), a non-finite estimate, or the health
  flag down; the longest contiguous diverged stretch is reported.

Targets: every run converged within 1 s of its start and of every reset, none diverged for more than
0.5 s. The same sweep without the monitor (``health=None``) is run for the record.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from railgym.estimation import DEFAULT_P0, EKF, PAPER_Q, PAPER_R, UKF
from railgym.estimation.health import preset_limits

R_R_FACTORS = tuple(round(0.70 + 0.05 * k, 2) for k in range(13))
R_S_FACTORS = (0.70, 0.85, 1.00, 1.15, 1.30)
FILTERS = ("ekf", "ukf", "ukf_redraw")
STARTS = ("cold", "warm")
LEVEL_S = 2.0
SMOOTH_S = 0.05
CONVERGE_LIMIT_S = 1.0
DIVERGED_LIMIT_S = 0.5
HOLD_S = 0.5
LOST_SPEED, LOST_T_L = 0.2, 1.0  # "diverged" at least this fraction of the state's scale off


def _filter(kind, pre, r_r, r_s, x0, limits, speed_ref):
    motor = dataclasses.replace(pre.plant.motor, r_r=pre.plant.motor.r_r * r_r, r_s=pre.plant.motor.r_s * r_s)
    kw = {"j_eqv": pre.plant.drivetrain.j_eqv, "c_v": pre.plant.drivetrain.c_v, "ts": 1e-3, "Q": PAPER_Q,
          "R": PAPER_R, "x0": x0, "P0": DEFAULT_P0, "health": limits, "speed_ref": speed_ref}
    if kind == "ekf":
        return EKF(motor, **kw)
    return UKF(motor, redraw_sigma_points=kind == "ukf_redraw", **kw)


def _moving_rms(e: np.ndarray, n: int) -> np.ndarray:
    c = np.cumsum(np.r_[0.0, np.where(np.isfinite(e), e, 1e300) ** 2])
    out = np.empty_like(e)
    k = np.arange(e.size)
    lo = np.maximum(k + 1 - n, 0)
    out[:] = np.sqrt((c[k + 1] - c[lo]) / (k + 1 - lo))
    return out


def score_run(t, err_w, err_t, healthy, resets, band_w, band_t, scale_w, scale_t, ts) -> dict:
    """The convergence and divergence figures of one run (module doc)."""
    n = max(int(round(SMOOTH_S / ts)), 1)
    hold = int(round(HOLD_S / ts))
    rw, rt = _moving_rms(err_w, n), _moving_rms(err_t, n)
    inside = (rw <= band_w) & (rt <= band_t)
    bad = (~np.isfinite(err_w) | ~np.isfinite(err_t) | (rw > max(5 * band_w, LOST_SPEED * scale_w))
           | (rt > max(5 * band_t, LOST_T_L * scale_t)) | (healthy < 0.5))
    starts = [0] + [int(k) for k in np.flatnonzero(resets > 0.5)]
    ends = starts[1:] + [t.size]
    worst = 0.0
    for i, (s, e) in enumerate(zip(starts, ends, strict=True)):
        seg = inside[s:e]
        last = i == len(starts) - 1
        if not last and (e - s) * ts < CONVERGE_LIMIT_S:
            continue  # reset again before its 1 s were up: the next segment's limit covers it
        if last and not seg[-1]:
            worst = None
            break
        # Entered the band and held it for HOLD_S (or to the end of the segment).
        ok = np.convolve(~seg, np.ones(min(hold, seg.size)), mode="full")[min(hold, seg.size) - 1:] == 0
        first = np.flatnonzero(ok[:seg.size])
        if first.size == 0:
            worst = None
            break
        worst = max(worst, float(first[0] * ts))
    longest, run = 0, 0
    for b in bad:
        run = run + 1 if b else 0
        longest = max(longest, run)
    return {"time_to_converge_s": worst, "longest_diverged_s": longest * ts, "resets": int(resets.sum()),
            "converged_in_time": worst is not None and worst <= CONVERGE_LIMIT_S,
            "diverged_too_long": longest * ts > DIVERGED_LIMIT_S}


def run_sweep(pre, u, z, truth, duration: float, *, with_health: bool = True, filters=FILTERS, r_r_factors=R_R_FACTORS,
              r_s_factors=R_S_FACTORS, level_s: float = LEVEL_S) -> dict:
    """All 390 runs on the first ``duration`` seconds of A's inputs (or the subset of ``filters``,
    ``r_r_factors``, ``r_s_factors``); returns per-run records and totals."""
    n = int(round(duration / 1e-3))
    u, z, truth = u[:n], z[:n], truth[:n]
    t = (np.arange(n) + 1) * 1e-3
    limits = preset_limits(pre) if with_health else None
    speed_ref = 2.0 * math.pi * pre.supply.frequency / pre.plant.motor.n_p
    x_warm = np.r_[pre.plant.initial_state()[:5], 0.0]
    scale_w, scale_t = float(np.max(np.abs(truth[:, 4]))), float(np.max(np.abs(truth[:, 5])))
    k_level = t > t[-1] - level_s
    runs = {}
    for kind in filters:
        for rr in r_r_factors:
            for rs in r_s_factors:
                res = {}
                for start in ("warm", "cold"):
                    f = _filter(kind, pre, rr, rs, x_warm if start == "warm" else np.zeros(6), limits, speed_ref)
                    if with_health:
                        x_hat, hs = f.run(u, z, return_health=True)
                    else:
                        x_hat = f.run(u, z)
                        hs = np.zeros((n, 4))
                        hs[:, 1] = 1.0
                    e = x_hat[:, 4:6] - truth[:, 4:6]
                    res[start] = (e, hs)
                ew, et = res["warm"][0][:, 0], res["warm"][0][:, 1]
                lw = float(np.sqrt(np.mean(ew[k_level] ** 2))) if np.all(np.isfinite(ew[k_level])) else math.inf
                lt = float(np.sqrt(np.mean(et[k_level] ** 2))) if np.all(np.isfinite(et[k_level])) else math.inf
                band_w = max(0.02 * scale_w, 2.0 * lw) if math.isfinite(lw) else 0.02 * scale_w
                band_t = max(0.02 * scale_t, 2.0 * lt) if math.isfinite(lt) else 0.02 * scale_t
                for start in ("cold", "warm"):
                    e, hs = res[start]
                    sc = score_run(t, e[:, 0], e[:, 1], hs[:, 1], hs[:, 0], band_w, band_t, scale_w, scale_t, 1e-3)
                    sc.update({"filter": kind, "r_r_factor": rr, "r_s_factor": rs, "start": start,
                               "level_speed_rad_s": lw, "level_t_l_nm": lt, "band_speed_rad_s": band_w,
                               "band_t_l_nm": band_t})
                    runs[f"{kind}/{start}/R_r{rr:.2f}/R_s{rs:.2f}"] = sc
    recs = list(runs.values())
    ttc = [r["time_to_converge_s"] for r in recs]
    return {
        "runs": recs,
        "n_runs": len(recs),
        "duration_s": duration,
        "health": with_health,
        "speed_ref_rad_s": speed_ref,
        "not_converged_within_1s": sum(not r["converged_in_time"] for r in recs),
        "never_converged": sum(v is None for v in ttc),
        "diverged_over_0.5s": sum(r["diverged_too_long"] for r in recs),
        "worst_time_to_converge_s": None if any(v is None for v in ttc) else max(ttc),
        "worst_longest_diverged_s": max(r["longest_diverged_s"] for r in recs),
        "runs_with_resets": sum(r["resets"] > 0 for r in recs),
        "total_resets": sum(r["resets"] for r in recs),
        "worst_level_speed_rad_s": max(r["level_speed_rad_s"] for r in recs),
        "worst_level_t_l_nm": max(r["level_t_l_nm"] for r in recs),
    }
