"""Estimator health: know when the filter is lost, and bring it back.

A filter whose model is off (a rotor or stator resistance 15-30 % wrong) can lose its initial convergence
from a cold start: the state runs away and the covariance with it, or it settles on a wrong but finite
estimate whose innovations no longer match its covariance. ``health_step_kernel``, called right after each
estimator step, watches three things and re-initialises the filter when one of them says it is lost:

1. **State bounds** from the nameplate (``limits``): |i_s| > L_I_MAX, |psi_r| > L_PSI_MAX,
   |omega_m| > L_W_MAX, |T_L| > L_TL_MAX, or any non-finite entry of x or P. Immediate.
2. **Covariance trace** above L_TRACE_MAX. Immediate.
3. **Windowed NIS**: an exponentially weighted average of the NIS over about W steps,
   ``a <- a + (nis - a) / W``. For a consistent filter the NIS is chi-square(2), and the average is close
   to a scaled chi-square ``c chi2(nu)`` with the same mean and variance: ``c = 1 / (2W - 1)``,
   ``nu = 2 (2W - 1)`` (``nis_window_bounds``). Above L_NIS_LOST for L_CONFIRM consecutive steps,
   outside the grace period L_GRACE after a reset. The default, 1e4 (5,000x the mean), is set by what a
   filter that still tracks shows: on experiment A's inputs, with R_s 30 % off, the windowed NIS sits at
   150-170 while speed and T_L stay within 0.03 rad/s and 1.4 N m of the truth (R_s 15 % off: 36-39;
   R_r 30 % off: 2.1-3.2), and passes 1,000 in the start-up inrush; a lower threshold re-initialises
   such filters. A lost filter's current prediction is amperes off: NIS 1,500 per A^2 of error. The
   two-sided 95 % verdict of the average (``MS_NIS_OK``) is reported on every step; it is
   information for users and controllers, not a reset criterion (a mismatched but tracking filter can
   fail it for ever).

Re-initialisation (``reinit_kernel``): currents = the measured currents; rotor flux = the rated flux
(L_PSI_RATED) along the last flux estimate's direction if that was finite and at least 10 % of rated,
else along the measured current vector (else the alpha axis); speed = the last *trusted* estimate
(the speed after L_TRUST_AFTER consecutive healthy steps, with a finite and in-bounds state) if there is
one, else the supplied speed reference ``speed_ref`` if finite (e.g. the drive's speed reference or the
supply's synchronous speed), else 0; T_L = 0; P = ``p0``. The reset is counted (``MS_RESETS``) and the
health flag (``MS_HEALTHY``) is 0 on the step of a reset and while the windowed NIS is above
L_NIS_LOST, else 1.

How the env pipeline (or any compiled loop) calls it, right after each ``ekf_step_work_kernel`` /
``ukf_step_work_kernel`` of one axle ``i``::

    # once, at construction (Python):  limits = default_limits(preset_or_none, ...) ;  p0 = the preset's P0
    # per axle (reset): monitor[i] = new_monitor()         (float64 array of MONITOR_SIZE)
    # per sample, inside the compiled loop:
    recov += ekf_step_work_kernel(xh[i], ph[i], u[0], u[1], za, zb, m_est, q_est, r_est, ts, disc, diag, ekf_work)
    did_reset = health_step_kernel(xh[i], ph[i], za, zb, diag[0], monitor[i], limits, p0, speed_ref)

``speed_ref`` [rad/s] is the best speed known without the filter (NaN if none); ``diag[0]`` is the step's
NIS. Afterwards ``monitor[i, MS_RESETS]`` is the reset count, ``monitor[i, MS_HEALTHY]`` the health flag,
``monitor[i, MS_NIS_WINDOW]`` the windowed NIS and ``monitor[i, MS_NIS_OK]`` its 95 % verdict (1.0 inside
the bounds): suitable for ``info["estimator_resets"]``, an ``estimator_healthy`` flag and an optional
observation entry. The kernel allocates nothing, so it can run per sample inside the pipeline.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np
from scipy import stats

from railgym.estimation.model import N_X

# Monitor state (float64 array, MONITOR_SIZE).
(MS_STEPS, MS_RESETS, MS_HEALTHY, MS_NIS_WINDOW, MS_NIS_OK, MS_LOST_STEPS, MS_TRUST_W, MS_HAS_TRUST,
 MS_SINCE_RESET, MS_GOOD_STEPS, MS_LAST_CAUSE) = range(11)
MONITOR_SIZE = 11
# Causes of the last reset (MS_LAST_CAUSE).
CAUSE_NONE, CAUSE_BOUNDS, CAUSE_TRACE, CAUSE_NIS = 0, 1, 2, 3

# Limits (float64 array, LIMITS_SIZE).
(L_I_MAX, L_PSI_MAX, L_W_MAX, L_TL_MAX, L_TRACE_MAX, L_NIS_WEIGHT, L_NIS_LOST, L_NIS_LO, L_NIS_HI, L_CONFIRM,
 L_GRACE, L_TRUST_AFTER, L_PSI_RATED) = range(13)
LIMITS_SIZE = 13


def nis_window_bounds(window: float, alpha: float = 0.05, n_z: int = 2) -> tuple[float, float]:
    """Two-sided ``1 - alpha`` bounds of the exponentially weighted NIS average over ``window`` steps
    (module doc: a scaled chi-square with the average's mean and variance)."""
    if not window >= 1.0:
        raise ValueError(f"nis_window_bounds: window must be >= 1 step, got {window!r}")
    if not 0.0 < alpha < 1.0:
        raise ValueError(f"nis_window_bounds: alpha must be in (0, 1), got {alpha!r}")
    a = 1.0 / window
    c = a / (2.0 - a)  # variance of the average / variance of one NIS, for white NIS
    nu = n_z / c
    return float(c * stats.chi2.ppf(alpha / 2, nu)), float(c * stats.chi2.ppf(1 - alpha / 2, nu))


def default_limits(*, current_max: float, flux_rated: float, speed_max: float, torque_max: float,
                   p0, ts: float, window_s: float = 0.1, nis_lost: float = 1e4, confirm_s: float = 0.05,
                   grace_s: float = 0.5, trust_after_s: float = 0.2, trace_factor: float = 100.0) -> np.ndarray:
    """The ``limits`` array from nameplate figures: the bounds are 3x the current limit, 3x the rated flux,
    2x the top speed and 5x the torque limit; the trace limit ``trace_factor`` x trace(p0); the NIS window,
    confirmation, grace and trust times in seconds (converted to steps of ``ts``)."""
    vals = {"current_max": current_max, "flux_rated": flux_rated, "speed_max": speed_max, "torque_max": torque_max,
            "ts": ts, "window_s": window_s, "nis_lost": nis_lost, "confirm_s": confirm_s, "grace_s": grace_s,
            "trust_after_s": trust_after_s, "trace_factor": trace_factor}
    for k, v in vals.items():
        if not (isinstance(v, (int, float, np.floating, np.integer)) and math.isfinite(v) and v > 0):
            raise ValueError(f"default_limits: {k} must be a finite number > 0, got {v!r}")
    p0 = np.asarray(p0, dtype=float)
    if p0.shape != (N_X, N_X) or not np.all(np.isfinite(p0)):
        raise ValueError(f"default_limits: p0 must be a finite (6, 6) matrix, got shape {p0.shape}")
    window = max(window_s / ts, 1.0)
    lo, hi = nis_window_bounds(window)
    lim = np.zeros(LIMITS_SIZE)
    lim[L_I_MAX] = 3.0 * current_max
    lim[L_PSI_MAX] = 3.0 * flux_rated
    lim[L_W_MAX] = 2.0 * speed_max
    lim[L_TL_MAX] = 5.0 * torque_max
    lim[L_TRACE_MAX] = trace_factor * float(np.trace(p0))
    lim[L_NIS_WEIGHT] = 1.0 / window
    lim[L_NIS_LOST] = nis_lost
    lim[L_NIS_LO], lim[L_NIS_HI] = lo, hi
    lim[L_CONFIRM] = round(confirm_s / ts)
    lim[L_GRACE] = round(grace_s / ts)
    lim[L_TRUST_AFTER] = round(trust_after_s / ts)
    lim[L_PSI_RATED] = flux_rated
    return lim


def preset_limits(preset, **kwargs) -> np.ndarray:
    """``default_limits`` from a ``railgym.presets.Preset``: the drive's current and torque limits and
    flux reference, the top speed at 40 m/s (or the base speed x 3 if that is larger), its P0 and
    sample period."""
    d = preset.plant.drivetrain
    speed_max = max(40.0 * d.n_i / d.r, 3.0 * preset.drive.base_speed)
    return default_limits(current_max=preset.drive.current_limit, flux_rated=preset.drive.flux_ref,
                          speed_max=speed_max, torque_max=preset.drive.torque_limit,
                          p0=np.diag(preset.estimator.p0_diag), ts=preset.drive.sample_period, **kwargs)


def new_monitor() -> np.ndarray:
    """A fresh monitor state (no steps, no resets, healthy, windowed NIS at its mean 2)."""
    m = np.zeros(MONITOR_SIZE)
    m[MS_HEALTHY] = 1.0
    m[MS_NIS_WINDOW] = 2.0
    m[MS_NIS_OK] = 1.0
    m[MS_TRUST_W] = np.nan
    return m


@nb.njit(cache=True)
def _in_bounds(x, P, limits):
    for i in range(N_X):
        if not math.isfinite(x[i]):
            return False
        for j in range(N_X):
            if not math.isfinite(P[i, j]):
                return False
    if x[0] * x[0] + x[1] * x[1] > limits[L_I_MAX] * limits[L_I_MAX]:
        return False
    if x[2] * x[2] + x[3] * x[3] > limits[L_PSI_MAX] * limits[L_PSI_MAX]:
        return False
    if abs(x[4]) > limits[L_W_MAX] or abs(x[5]) > limits[L_TL_MAX]:
        return False
    return True


@nb.njit(cache=True)
def reinit_kernel(x, P, z_a, z_b, monitor, limits, p0, speed_ref):
    """Re-initialise ``x``, ``P`` in place (module doc)."""
    psi = limits[L_PSI_RATED]
    pa, pb = x[2], x[3]
    mag = math.sqrt(pa * pa + pb * pb) if (math.isfinite(pa) and math.isfinite(pb)) else 0.0
    if not (mag >= 0.1 * psi and mag <= limits[L_PSI_MAX]):
        mag = math.sqrt(z_a * z_a + z_b * z_b)
        if mag > 0.0 and math.isfinite(mag):
            pa, pb = z_a, z_b
        else:
            pa, pb, mag = 1.0, 0.0, 1.0
    x[0] = z_a
    x[1] = z_b
    x[2] = psi * pa / mag
    x[3] = psi * pb / mag
    if monitor[MS_HAS_TRUST] > 0.5:
        x[4] = monitor[MS_TRUST_W]
    elif math.isfinite(speed_ref):
        x[4] = speed_ref
    else:
        x[4] = 0.0
    x[5] = 0.0
    for i in range(N_X):
        for j in range(N_X):
            P[i, j] = p0[i, j]


@nb.njit(cache=True)
def health_step_kernel(x, P, z_a, z_b, nis, monitor, limits, p0, speed_ref):
    """Check the filter after one step and re-initialise it if it is lost; returns True on a reset.

    ``x`` (6,), ``P`` (6, 6): the estimator's state after its step (changed in place on a reset);
    ``z_a, z_b`` [A]: the currents of this step; ``nis``: the step's NIS (``diag[0]``); ``monitor``
    (MONITOR_SIZE,): the monitor state, updated; ``limits`` (LIMITS_SIZE,): ``default_limits``;
    ``p0`` (6, 6): the covariance after a reset; ``speed_ref`` [rad/s]: a plausible speed (NaN: none).
    """
    monitor[MS_STEPS] += 1.0
    monitor[MS_SINCE_RESET] += 1.0
    v = nis if math.isfinite(nis) else 1e6
    w = limits[L_NIS_WEIGHT]
    avg = monitor[MS_NIS_WINDOW] + w * (v - monitor[MS_NIS_WINDOW])
    if not math.isfinite(avg):
        avg = 1e6
    monitor[MS_NIS_WINDOW] = avg
    monitor[MS_NIS_OK] = 1.0 if (avg >= limits[L_NIS_LO] and avg <= limits[L_NIS_HI]) else 0.0
    cause = CAUSE_NONE
    if not _in_bounds(x, P, limits):
        cause = CAUSE_BOUNDS
    else:
        tr = 0.0
        for i in range(N_X):
            tr += P[i, i]
        if tr > limits[L_TRACE_MAX]:
            cause = CAUSE_TRACE
    lost_nis = avg > limits[L_NIS_LOST]
    if lost_nis:
        monitor[MS_LOST_STEPS] += 1.0
    else:
        monitor[MS_LOST_STEPS] = 0.0
    if cause == CAUSE_NONE and lost_nis and monitor[MS_LOST_STEPS] >= limits[L_CONFIRM] \
            and monitor[MS_SINCE_RESET] > limits[L_GRACE]:
        cause = CAUSE_NIS
    if cause != CAUSE_NONE:
        reinit_kernel(x, P, z_a, z_b, monitor, limits, p0, speed_ref)
        monitor[MS_RESETS] += 1.0
        monitor[MS_LAST_CAUSE] = float(cause)
        monitor[MS_SINCE_RESET] = 0.0
        monitor[MS_LOST_STEPS] = 0.0
        monitor[MS_GOOD_STEPS] = 0.0
        monitor[MS_NIS_WINDOW] = 2.0
        monitor[MS_HEALTHY] = 0.0
        return True
    if lost_nis:
        monitor[MS_HEALTHY] = 0.0
        monitor[MS_GOOD_STEPS] = 0.0
    else:
        monitor[MS_HEALTHY] = 1.0
        monitor[MS_GOOD_STEPS] += 1.0
        if monitor[MS_GOOD_STEPS] >= limits[L_TRUST_AFTER]:
            monitor[MS_TRUST_W] = x[4]
            monitor[MS_HAS_TRUST] = 1.0
    return False
