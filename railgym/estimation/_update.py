"""What the EKF and the UKF share in their measurement update: the Kalman gain with the 2x2 innovation
covariance, the positive-definiteness check, the recovery rule and the diagnostics of every step, and the
per-step record of the run loops.

Recovery rule (see ekf.py's module doc): when the update produced a non-finite state or covariance, the
measurement is dropped (x <- x-, P <- P-), or, when the prediction was not finite either, the step is
undone (x <- x_prev, P <- P_prev + Q). A P that is still not positive definite is repaired by
``repair_covariance_kernel`` (symmetric part, correlation eigenvalues floored).
"""

from __future__ import annotations

import math

import numba as nb

LOG_2PI = math.log(2.0 * math.pi)

from railgym.estimation._linalg import (  # noqa: E402
    all_finite_kernel,
    chol_kernel,
    repair_covariance_kernel,
    symmetrise_kernel,
    vec_finite_kernel,
)


@nb.njit(cache=True, inline="always")
def gain_update_kernel(xp, c0, c1, s00, s01, s10, s11, y0, y1, x, k0, k1, n):
    """Gain ``K = [c0 c1] S^-1`` for the innovation covariance ``S = [[s00, s01], [s10, s11]]`` and the
    update ``x = xp + K y`` (eqs 30/32 for the EKF with c = P- H^T, 47/49 for the UKF with c = Pxz).

    Returns (ok, nis, log-likelihood); when S is not positive definite nothing is written and ok is False.
    """
    det = s00 * s11 - s01 * s10
    if not (det > 0.0 and math.isfinite(det)):
        return False, 0.0, 0.0
    i00 = s11 / det
    i01 = -s01 / det
    i10 = -s10 / det
    i11 = s00 / det
    for i in range(n):
        k0[i] = c0[i] * i00 + c1[i] * i10
        k1[i] = c0[i] * i01 + c1[i] * i11
        x[i] = xp[i] + k0[i] * y0 + k1[i] * y1
    nis = y0 * (i00 * y0 + i01 * y1) + y1 * (i10 * y0 + i11 * y1)
    ll = -0.5 * (nis + math.log(det)) - LOG_2PI
    return True, nis, ll


@nb.njit(cache=True)
def finish_step_kernel(x, P, xs, Ps, xp, Pp, Q, ok, nis, ll, n, L, C, V, dv, diag, recovered):
    """Check (x, P) after the update, apply the recovery rule, write ``diag``; return 1 if recovered.

    ``xs, Ps``: the state and covariance before the step; ``xp, Pp``: the prediction; ``ok``: the update's
    own success flag; ``nis, ll``: its normalised innovation squared and log-likelihood; ``L, C, V, dv``:
    work space; ``diag`` (4,): [NIS, trace(P), recovered, log-likelihood]; ``recovered``: 1 if the filter
    already recovered earlier in this step (e.g. the UKF's redraw).
    """
    if not (ok and vec_finite_kernel(x, n) and all_finite_kernel(P, n) and chol_kernel(P, L, n)):
        recovered = 1
        if not (ok and vec_finite_kernel(x, n) and all_finite_kernel(P, n)):
            if vec_finite_kernel(xp, n) and all_finite_kernel(Pp, n):
                for i in range(n):
                    x[i] = xp[i]
                    for j in range(n):
                        P[i, j] = Pp[i, j]
            else:
                for i in range(n):
                    x[i] = xs[i] if math.isfinite(xs[i]) else 0.0
                    for j in range(n):
                        P[i, j] = Ps[i, j] + Q[i, j]
                symmetrise_kernel(P, n)
        if not (all_finite_kernel(P, n) and chol_kernel(P, L, n)):
            repair_covariance_kernel(P, Q, n, C, V, L, dv)
    if not (math.isfinite(nis) and math.isfinite(ll)):
        nis = 0.0
        ll = 0.0
    tr = 0.0
    for i in range(n):
        tr += P[i, i]
    diag[0] = nis
    diag[1] = tr
    diag[2] = float(recovered)
    diag[3] = ll
    return recovered


@nb.njit(cache=True)
def record_step_kernel(k, x, P, diag, x_hat_seq, p_diag_seq, diag_seq, write_p, write_d):
    """Row ``k`` of a run: the estimate, and (when their arrays have rows) P's diagonal and the diagnostics."""
    n = x.shape[0]
    for i in range(n):
        x_hat_seq[k, i] = x[i]
    if write_p:
        for i in range(n):
            p_diag_seq[k, i] = P[i, i]
    if write_d:
        for i in range(diag.shape[0]):
            diag_seq[k, i] = diag[i]
