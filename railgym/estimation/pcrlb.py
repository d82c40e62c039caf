"""The posterior Cramér-Rao lower bound (PCRLB) of the six-state motor model.

For ``x_{k+1} = f(x_k, u_k) + w_k``, ``w ~ N(0, Q)``, ``z_k = H x_k + v_k``, ``v ~ N(0, R)`` with
``H = [I_2 0]``, and a prior ``x_0 ~ N(x_0, P_0)``, every estimator's mean-square error matrix is bounded
below by the inverse of the Bayesian information ``J_k``: ``E[(x_hat - x)(x_hat - x)^T] >= J_k^-1``.
Tichavský, Muravchik and Nehorai (IEEE Trans. Signal Processing 46(5), 1998) give the recursion

    J_{k+1} = D22 - D21 (J_k + D11)^-1 D12,
    D11 = E[F_k^T Q^-1 F_k],  D12 = D21^T = -E[F_k^T] Q^-1,  D22 = Q^-1 + E[H^T R^-1 H],

with ``F_k = df/dx`` at the true ``x_k`` and the expectations over the true trajectories. It needs
``Q^-1``. The paper's Q spans 1.4e-17 (fluxes) to 1.8e-4 (load torque), so ``Q^-1`` has entries of 7e16
and ``J_k + D11`` is ill-conditioned beyond float64's 16 digits: the printed form loses the bound. Here
the standard alternative form for additive Gaussian noise is used (the same paper, its eq. (21) for a
linear model), written in covariance form so that neither ``Q`` nor ``J`` is ever inverted:

    J_{k+1} = (Q + F_k J_k^-1 F_k^T)^-1 + H^T R^-1 H,     i.e. with B_k = J_k^-1:
    B^-      = F_k B_k F_k^T + Q
    B_{k+1}  = B^- - B^- H^T (H B^- H^T + R)^-1 H B^-      (Joseph form, as the EKF's update),

the Riccati recursion of the Kalman filter, evaluated at the *true* states, not at the estimates. With
``F_k`` the same on every trajectory the two forms are equal (exactly for a linear model: the bound is
then the Kalman filter's P, a test). Where the trajectories differ, ``F_k`` is replaced by its Monte
Carlo mean over the truth trajectories ``E[F_k]`` (``mean_jacobians``). ``pcrlb(..., per_run=True)``
also returns the mean of the per-trajectory bounds (each with its own Jacobians): on experiment A the
two agree to 1e-5 in the speed and load-torque standard deviations (5e-3 in the currents and fluxes,
as measured over 5 s and 20 runs), well inside the
Monte Carlo spread of the RMSE they are compared with.

``F_k`` is the exact Jacobian of the estimators' discrete map (one RK4 step over the sample with the
voltage held, or the chosen discretisation: ``railgym.estimation.model``), the one the EKF uses.
"""

from __future__ import annotations

import numba as nb
import numpy as np

from railgym.estimation._linalg import matmul_kernel
from railgym.estimation.model import MODEL_WORK_ROWS, N_X, disc_code, model_step_jacobian_kernel


@nb.njit(cache=True)
def mean_jacobians_kernel(x_start, x_true, u_seq, m, ts, disc, f_mean):
    """``f_mean[k]`` = the mean over runs of ``df/dx`` at the true state before sample ``k`` (``x_start``
    (N, 6) for k = 0, else ``x_true[:, k - 1]``); ``u_seq`` (N, n, 2)."""
    nr, n = x_true.shape[0], x_true.shape[1]
    work = np.empty((MODEL_WORK_ROWS, N_X))
    out = np.empty(N_X)
    fj = np.empty((N_X, N_X))
    xs = np.empty(N_X)
    for k in range(n):
        for i in range(N_X):
            for j in range(N_X):
                f_mean[k, i, j] = 0.0
        for r in range(nr):
            for i in range(N_X):
                xs[i] = x_start[r, i] if k == 0 else x_true[r, k - 1, i]
            model_step_jacobian_kernel(xs, u_seq[r, k, 0], u_seq[r, k, 1], m, ts, disc, out, fj, work)
            for i in range(N_X):
                for j in range(N_X):
                    f_mean[k, i, j] += fj[i, j] / nr


@nb.njit(cache=True)
def pcrlb_recursion_kernel(f_seq, Q, R, P0, bound):
    """``bound[k]`` (n, 6, 6) = ``J_{k+1}^-1`` after the measurement of sample k, from ``B_0 = P0`` and the
    Jacobians ``f_seq`` (n, 6, 6) (module doc; H = [I_2 0])."""
    n = f_seq.shape[0]
    B = np.empty((N_X, N_X))
    M = np.empty((N_X, N_X))
    Bp = np.empty((N_X, N_X))
    k0 = np.empty(N_X)
    k1 = np.empty(N_X)
    for i in range(N_X):
        for j in range(N_X):
            B[i, j] = P0[i, j]
    for k in range(n):
        F = f_seq[k]
        matmul_kernel(F, B, M, N_X)
        for i in range(N_X):
            for j in range(i, N_X):
                s = Q[i, j]
                for a in range(N_X):
                    s += M[i, a] * F[j, a]
                Bp[i, j] = s
                Bp[j, i] = s
        s00 = Bp[0, 0] + R[0, 0]
        s01 = Bp[0, 1] + R[0, 1]
        s10 = Bp[1, 0] + R[1, 0]
        s11 = Bp[1, 1] + R[1, 1]
        det = s00 * s11 - s01 * s10
        i00, i01, i10, i11 = s11 / det, -s01 / det, -s10 / det, s00 / det
        for i in range(N_X):
            k0[i] = Bp[i, 0] * i00 + Bp[i, 1] * i10
            k1[i] = Bp[i, 0] * i01 + Bp[i, 1] * i11
        for i in range(N_X):
            for j in range(N_X):
                M[i, j] = Bp[i, j] - k0[i] * Bp[0, j] - k1[i] * Bp[1, j]
        for i in range(N_X):
            for j in range(i, N_X):
                krk = k0[i] * (R[0, 0] * k0[j] + R[0, 1] * k1[j]) + k1[i] * (R[1, 0] * k0[j] + R[1, 1] * k1[j])
                v = M[i, j] - M[i, 0] * k0[j] - M[i, 1] * k1[j] + krk
                B[i, j] = v
                B[j, i] = v
        for i in range(N_X):
            for j in range(N_X):
                bound[k, i, j] = B[i, j]


def _arr(a, shape_tail, name):
    a = np.ascontiguousarray(a, dtype=float)
    if a.shape[-len(shape_tail):] != shape_tail or not np.all(np.isfinite(a)):
        raise ValueError(f"pcrlb: {name} must be finite with trailing shape {shape_tail}, got {a.shape}")
    return a


def mean_jacobians(x_start, x_true, u_seq, m, ts: float, discretisation: str = "rk4"):
    """``E[F_k]`` (n, 6, 6) over the truth trajectories ``x_true`` (N, n, 6) started at
    ``x_start`` (N, 6) or (6,); ``u_seq`` (n, 2) shared or (N, n, 2) per run."""
    xt = _arr(x_true, (N_X,), "x_true")
    if xt.ndim == 2:
        xt = xt[None]
    nr, n = xt.shape[:2]
    xs = np.ascontiguousarray(np.broadcast_to(_arr(x_start, (N_X,), "x_start"), (nr, N_X)))
    u = _arr(u_seq, (2,), "u_seq")
    u = np.ascontiguousarray(np.broadcast_to(u, (nr, n, 2)))
    f_mean = np.empty((n, N_X, N_X))
    mean_jacobians_kernel(xs, xt, u, np.ascontiguousarray(m, dtype=float), float(ts), disc_code(discretisation),
                          f_mean)
    return f_mean


def pcrlb_from_jacobians(f_seq, Q, R, P0) -> np.ndarray:
    """The bound matrices ``B_k = J_k^-1`` (n, 6, 6) after each measurement, from the Jacobians ``f_seq``."""
    f = _arr(f_seq, (N_X, N_X), "f_seq")
    if f.ndim != 3:
        raise ValueError(f"pcrlb: f_seq must have shape (n, 6, 6), got {f.shape}")
    out = np.empty_like(f)
    pcrlb_recursion_kernel(f, _arr(Q, (N_X, N_X), "Q"), _arr(R, (2, 2), "R"), _arr(P0, (N_X, N_X), "P0"), out)
    return out


def pcrlb(x_start, x_true, u_seq, m, Q, R, P0, ts: float, discretisation: str = "rk4", *,
          per_run: bool = False) -> dict:
    """The PCRLB along Monte Carlo truth trajectories: ``{"bound": (n, 6, 6)}``, the recursion with the mean
    Jacobians ``E[F_k]``.

    ``x_true`` (N, n, 6): the true states at each sample's end; ``x_start`` (N, 6) or (6,) the true states
    at the start; ``u_seq`` (n, 2) or (N, n, 2) the voltages held over each sample; ``m`` the packed motor
    block; ``Q``, ``R``, ``P0`` the model's noise covariances and the prior's (module doc). With
    ``per_run`` also ``"bound_per_run_mean"``: the mean over the runs of each run's own bound (its own
    Jacobians), a check on replacing ``F_k`` by its mean.
    """
    f_mean = mean_jacobians(x_start, x_true, u_seq, m, ts, discretisation)
    out = {"bound": pcrlb_from_jacobians(f_mean, Q, R, P0)}
    if per_run:
        xt = np.asarray(x_true, dtype=float)
        xt = xt[None] if xt.ndim == 2 else xt
        nr = xt.shape[0]
        xs = np.broadcast_to(np.asarray(x_start, dtype=float), (nr, N_X))
        u = np.broadcast_to(np.asarray(u_seq, dtype=float), (nr,) + xt.shape[1:2] + (2,))
        acc = np.zeros_like(out["bound"])
        for r in range(nr):
            acc += pcrlb_from_jacobians(mean_jacobians(xs[r], xt[r:r + 1], u[r], m, ts, discretisation), Q, R, P0)
        out["bound_per_run_mean"] = acc / nr
    return out


def rmse_to_bound_ratio(err, bound, k_from: int = 0) -> np.ndarray:
    """Per state, ``sqrt(mean MSE) / sqrt(mean bound)`` over the steps from ``k_from`` on; ``err``
    (N, n, 6) the errors of N runs, ``bound`` (n, 6, 6)."""
    e = np.asarray(err, dtype=float)
    b = np.asarray(bound, dtype=float)
    mse = np.mean(e[:, k_from:] ** 2, axis=(0, 1))
    var = np.mean(np.diagonal(b[k_from:], axis1=1, axis2=2), axis=0)
    return np.sqrt(mse / var)


__all__ = ["pcrlb", "pcrlb_from_jacobians", "mean_jacobians", "rmse_to_bound_ratio", "pcrlb_recursion_kernel",
           "mean_jacobians_kernel"]
