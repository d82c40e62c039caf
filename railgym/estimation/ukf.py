"""Unscented Kalman filter on the six-state motor model: paper eqs (34)-(49).

Merwe's scaled sigma points (``n = 6``, ``lambda = alpha^2 (n + kappa) - n``; the paper's rho is kappa),
with the paper's ``alpha = 1, beta = 0, kappa = 1`` as defaults (so lambda = 1):

    chi_0 = x,  chi_i = x + sqrt(n + lambda) L_i,  chi_{n+i} = x - sqrt(n + lambda) L_i      (36)
    W_m0 = lambda / (n + lambda),  W_c0 = W_m0 + 1 - alpha^2 + beta,                     (37), (38)
    W_mi = W_ci = 1 / (2 (n + lambda))                                                    (39)

with ``L`` the lower Cholesky factor of P (``L_i`` its columns; filterpy uses the rows of the upper
factor of ``(n + lambda) P``, the same points). One step, with the voltage held over the sample:

    chi_i <- f(chi_i, u_k)                                   (40)  RK4 (default) or Euler
    x- = sum W_mi chi_i,  P- = sum W_ci (chi_i - x-)(.)^T + Q   (41), (42)  additive process noise
    xi_i = H chi_i,  z^ = sum W_mi xi_i                      (43), (44)  H = [I_2 0]
    Pxz = sum W_ci (chi_i - x-)(xi_i - z^)^T                 (45)
    Pzz = sum W_ci (xi_i - z^)(.)^T + R                      (46)
    K = Pxz Pzz^-1,  x = x- + K (z_k - z^)                   (49), (47)
    P = P- - K Pzz K^T                                       (48), then symmetrised

Corrections to the print: the sums of (41), (42), (44) run over i = 0..2n (the printed i = 1 start drops
the centre point, and the weights would not sum to one); (48) is printed ``P- - K Pxz K^T``, which does
not conform (Pxz is 6 x 2): the standard ``K Pzz K^T`` is meant. The paper's (37)-(39) give
``W_c = W_m`` for i >= 1 as here.

Sigma points after the predict. The paper (and this module by default) feeds the *propagated* points
chi_i of (40) into the measurement model (43). filterpy 2.0.0 instead redraws a fresh sigma set from
(x-, P-) after the predict (``UnscentedKalmanFilter.predict`` ends with ``sigma_points(x, P)``). With
the linear measurement z = H x both give z^ = H x-, but the redrawn set carries Q into Pxz and Pzz
(Pxz = P- H^T instead of (P- - Q) H^T). The option ``redraw`` (``UKF(redraw_sigma_points=True)``)
reproduces filterpy's algorithm exactly, which the cross-check test uses; the default follows the
paper's equations.

PD check and recovery as in ``railgym.estimation.ekf``: the Cholesky factor of P that the sigma points
need is the check (at the start of the step, and of P- when redrawing); a failure applies the recovery
rule of ``railgym.estimation._linalg`` and flags the step; after the update the posterior is checked
and repaired in the same way (a non-finite update drops the measurement: ``x <- x-, P <- P-``).

Kernels (same conventions as the EKF's, plus ``alpha, beta, kappa``):

* ``ukf_step_kernel(x, P, u_a, u_b, z_a, z_b, m, Q, R, ts, disc, alpha, beta, kappa, diag) -> int``
  (the paper's algorithm, no redraw);
* ``ukf_step_work_kernel(..., kappa, redraw, diag, work)``: with the redraw option and a caller-owned
  work array (``new_work()``);
* ``ukf_step_batch_kernel(X, P, U, Z, m, Q, R, ts, disc, alpha, beta, kappa, DIAG) -> int`` (a plain
  loop) and ``ukf_step_batch_parallel_kernel`` (threads, opt-in, as for the EKF);
* ``ukf_run_kernel(x, P, u_seq, z_seq, m, Q, R, ts, disc, alpha, beta, kappa, redraw, x_hat_seq,
  p_diag_seq, diag_seq, diag) -> int``.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from railgym._validation import check_finite, check_range
from railgym.estimation._filter import FilterBase
from railgym.estimation._linalg import (
    all_finite_kernel,
    chol_kernel,
    repair_covariance_kernel,
    symmetrise_kernel,
    vec_finite_kernel,
)
from railgym.estimation._update import finish_step_kernel, gain_update_kernel, record_step_kernel
from railgym.estimation.model import MODEL_WORK_ROWS, N_X, model_step_kernel

N_SIGMA = 2 * N_X + 1
_BATCH_CHUNKS = 16  # work arrays per batched call (threads take chunks; a constant keeps it cacheable)

# Rows of the UKF work array (each row has 6 entries).
_SIG, _CHI = 0, N_SIGMA
_X0, _XP, _K0, _K1, _DV, _PXZ0, _PXZ1 = 26, 27, 28, 29, 30, 31, 32
_L, _PP, _PS, _C, _V, _MW = 36, 42, 48, 54, 60, 66
UKF_WORK_ROWS = _MW + MODEL_WORK_ROWS


def new_work() -> np.ndarray:
    """A work array for ``ukf_step_work_kernel``."""
    return np.zeros((UKF_WORK_ROWS, N_X))


def merwe_weights(n: int, alpha: float, beta: float, kappa: float) -> tuple[np.ndarray, np.ndarray]:
    """(W_m, W_c), each (2n + 1,): eqs (37)-(39)."""
    lam = alpha**2 * (n + kappa) - n
    wm = np.full(2 * n + 1, 0.5 / (n + lam))
    wc = wm.copy()
    wm[0] = lam / (n + lam)
    wc[0] = lam / (n + lam) + 1.0 - alpha**2 + beta
    return wm, wc


@nb.njit(cache=True)
def _draw_sigma(x, lo, g, sig):
    n = N_X
    for i in range(n):
        sig[0, i] = x[i]
    for k in range(n):
        for i in range(n):
            d = g * lo[i, k]
            sig[1 + k, i] = x[i] + d
            sig[1 + n + k, i] = x[i] - d


@nb.njit(cache=True)
def ukf_step_work_kernel(x, P, u_a, u_b, z_a, z_b, m, Q, R, ts, disc, alpha, beta, kappa, redraw, diag, work):
    """One UKF step (predict over the sample with ``u`` held, update with ``z`` at its end), in place."""
    n = N_X
    ns = N_SIGMA
    sig = work[_SIG:_SIG + ns]
    chi = work[_CHI:_CHI + ns]
    xs, xp, k0, k1, dv, pxz0, pxz1 = work[_X0], work[_XP], work[_K0], work[_K1], work[_DV], work[_PXZ0], work[_PXZ1]
    L = work[_L:_L + n]
    Pp = work[_PP:_PP + n]
    Ps = work[_PS:_PS + n]
    C = work[_C:_C + n]
    V = work[_V:_V + n]
    mw = work[_MW:_MW + MODEL_WORK_ROWS]

    lam = alpha * alpha * (n + kappa) - n
    c = n + lam
    wm0 = lam / c
    wc0 = wm0 + 1.0 - alpha * alpha + beta
    wi = 0.5 / c
    g = math.sqrt(c)

    for i in range(n):
        xs[i] = x[i]
        for j in range(n):
            Ps[i, j] = P[i, j]
    # The Cholesky reads one triangle: symmetrise first, so that P means what the EKF takes it to mean.
    symmetrise_kernel(P, n)
    recovered = 0
    if not (vec_finite_kernel(x, n) and all_finite_kernel(P, n) and chol_kernel(P, L, n)):
        recovered = 1
        for i in range(n):
            if not math.isfinite(x[i]):
                x[i] = 0.0
        repair_covariance_kernel(P, Q, n, C, V, L, dv)
        chol_kernel(P, L, n)

    # Predict: (36), (40)-(42).
    _draw_sigma(x, L, g, sig)
    for s in range(ns):
        model_step_kernel(sig[s], u_a, u_b, m, ts, disc, chi[s], mw)
    for i in range(n):
        acc = wm0 * chi[0, i]
        for s in range(1, ns):
            acc += wi * chi[s, i]
        xp[i] = acc
    for i in range(n):
        for j in range(i, n):
            acc = wc0 * (chi[0, i] - xp[i]) * (chi[0, j] - xp[j])
            for s in range(1, ns):
                acc += wi * (chi[s, i] - xp[i]) * (chi[s, j] - xp[j])
            acc += Q[i, j]
            Pp[i, j] = acc
            Pp[j, i] = acc
    pts = chi
    if redraw:
        # filterpy's variant: a fresh sigma set from (x-, P-) for the measurement model.
        if not (vec_finite_kernel(xp, n) and all_finite_kernel(Pp, n) and chol_kernel(Pp, L, n)):
            recovered = 1
            repair_covariance_kernel(Pp, Q, n, C, V, L, dv)
            chol_kernel(Pp, L, n)
        _draw_sigma(xp, L, g, sig)
        pts = sig

    # Update: (43)-(49).
    zh0 = wm0 * pts[0, 0]
    zh1 = wm0 * pts[0, 1]
    for s in range(1, ns):
        zh0 += wi * pts[s, 0]
        zh1 += wi * pts[s, 1]
    s00 = 0.0
    s01 = 0.0
    s11 = 0.0
    for i in range(n):
        pxz0[i] = 0.0
        pxz1[i] = 0.0
    for s in range(ns):
        w = wc0 if s == 0 else wi
        e0 = pts[s, 0] - zh0
        e1 = pts[s, 1] - zh1
        s00 += w * e0 * e0
        s01 += w * e0 * e1
        s11 += w * e1 * e1
        for i in range(n):
            dx = pts[s, i] - xp[i]
            pxz0[i] += w * dx * e0
            pxz1[i] += w * dx * e1
    s10 = s01 + R[1, 0]
    s00 += R[0, 0]
    s01 += R[0, 1]
    s11 += R[1, 1]
    ok, nis, ll = gain_update_kernel(xp, pxz0, pxz1, s00, s01, s10, s11, z_a - zh0, z_b - zh1, x, k0, k1, n)
    if ok:
        for i in range(n):
            for j in range(n):
                ksk = k0[i] * (s00 * k0[j] + s01 * k1[j]) + k1[i] * (s10 * k0[j] + s11 * k1[j])
                P[i, j] = Pp[i, j] - ksk
        symmetrise_kernel(P, n)

    return finish_step_kernel(x, P, xs, Ps, xp, Pp, Q, ok, nis, ll, n, L, C, V, dv, diag, recovered)


@nb.njit(cache=True)
def ukf_step_kernel(x, P, u_a, u_b, z_a, z_b, m, Q, R, ts, disc, alpha, beta, kappa, diag):
    """One UKF step, the paper's algorithm (no redraw); see the module doc."""
    work = np.empty((UKF_WORK_ROWS, N_X))
    return ukf_step_work_kernel(x, P, u_a, u_b, z_a, z_b, m, Q, R, ts, disc, alpha, beta, kappa, False, diag, work)


@nb.njit(cache=True)
def ukf_step_batch_kernel(X, P, U, Z, m, Q, R, ts, disc, alpha, beta, kappa, DIAG):
    """One step of N independent UKFs (same model, Q, R, sigma-point parameters), a plain loop; returns how
    many recovered."""
    work = np.empty((UKF_WORK_ROWS, N_X))
    rec = 0
    for i in range(X.shape[0]):
        rec += ukf_step_work_kernel(X[i], P[i], U[i, 0], U[i, 1], Z[i, 0], Z[i, 1], m, Q, R, ts, disc, alpha, beta,
                                    kappa, False, DIAG[i], work)
    return rec


@nb.njit(cache=True, parallel=True)
def ukf_step_batch_parallel_kernel(X, P, U, Z, m, Q, R, ts, disc, alpha, beta, kappa, DIAG):
    """``ukf_step_batch_kernel`` over numba threads (opt-in; see ``railgym.estimation.ekf`` for why)."""
    nf = X.shape[0]
    nchunks = min(nf, _BATCH_CHUNKS)
    rec = 0
    for c in nb.prange(nchunks):
        work = np.empty((UKF_WORK_ROWS, N_X))
        lo = c * nf // nchunks
        hi = (c + 1) * nf // nchunks
        cnt = 0
        for i in range(lo, hi):
            cnt += ukf_step_work_kernel(X[i], P[i], U[i, 0], U[i, 1], Z[i, 0], Z[i, 1], m, Q, R, ts, disc, alpha,
                                        beta, kappa, False, DIAG[i], work)
        rec += cnt
    return rec


@nb.njit(cache=True)
def ukf_run_kernel(x, P, u_seq, z_seq, m, Q, R, ts, disc, alpha, beta, kappa, redraw, x_hat_seq, p_diag_seq,
                   diag_seq, diag):
    """Filter a recorded sequence in one call (see ``ekf_run_kernel`` for the output conventions)."""
    n = u_seq.shape[0]
    work = np.empty((UKF_WORK_ROWS, N_X))
    write_p = p_diag_seq.shape[0] >= n
    write_d = diag_seq.shape[0] >= n
    rec = 0
    for k in range(n):
        rec += ukf_step_work_kernel(x, P, u_seq[k, 0], u_seq[k, 1], z_seq[k, 0], z_seq[k, 1], m, Q, R, ts, disc,
                                    alpha, beta, kappa, redraw, diag, work)
        record_step_kernel(k, x, P, diag, x_hat_seq, p_diag_seq, diag_seq, write_p, write_d)
    return rec


class UKF(FilterBase):
    """Unscented Kalman filter on the six-state motor model, paper eqs (34)-(49).

    Parameters as ``EKF``, plus:

    alpha, beta, kappa : float
        Merwe sigma-point parameters (default the paper's 1, 0, 1). ``alpha > 0``, ``beta >= 0`` and
        ``alpha^2 (6 + kappa) > 0`` (i.e. ``kappa > -6``) so that the points are real.
    redraw_sigma_points : bool
        Draw a fresh sigma set from (x-, P-) for the update, as filterpy 2.0.0 does (default False: the
        paper's propagated points; see the module doc).

    >>> f = UKF()
    >>> f.step([300.0, 0.0], [1.0, 0.0]).shape
    (6,)
    """

    _owner = "UKF"

    def __init__(self, motor=None, *, alpha: float = 1.0, beta: float = 0.0, kappa: float = 1.0,
                 redraw_sigma_points: bool = False, **kwargs):
        check_range("UKF", "alpha", alpha, 0.0, math.inf, lo_open=True)
        check_range("UKF", "beta", beta, 0.0, math.inf)
        check_finite("UKF", "kappa", kappa)
        if not kappa > -N_X:
            raise ValueError(f"UKF.kappa must be > -{N_X} (n + lambda = alpha^2 (n + kappa) > 0), got {kappa!r}")
        if not isinstance(redraw_sigma_points, bool):
            raise ValueError(f"UKF.redraw_sigma_points must be a bool, got {redraw_sigma_points!r}")
        self.alpha, self.beta, self.kappa = float(alpha), float(beta), float(kappa)
        self.redraw_sigma_points = redraw_sigma_points
        super().__init__(motor, **kwargs)

    @property
    def weights(self) -> tuple[np.ndarray, np.ndarray]:
        """(W_m, W_c) of the 13 sigma points."""
        return merwe_weights(N_X, self.alpha, self.beta, self.kappa)

    def _new_work(self) -> np.ndarray:
        return new_work()

    def _step(self, ua, ub, za, zb) -> int:
        return ukf_step_work_kernel(self._x, self._P, ua, ub, za, zb, self._m, self._Q, self._R, self._ts, self._disc,
                                    self.alpha, self.beta, self.kappa, self.redraw_sigma_points, self._diag,
                                    self._work)

    def _run(self, u, z, x_hat, p_diag, diag) -> int:
        return ukf_run_kernel(self._x, self._P, u, z, self._m, self._Q, self._R, self._ts, self._disc, self.alpha,
                              self.beta, self.kappa, self.redraw_sigma_points, x_hat, p_diag, diag, self._diag)

    def _health_args(self) -> tuple:
        return (2,)

    def _health_ukf_args(self) -> tuple:
        return (np.array([self.alpha, self.beta, self.kappa]), self.redraw_sigma_points)
