"""Extended Kalman filter on the six-state motor model: paper eqs (24)-(33).

One filter step (``ekf_step_kernel``), for a sample ``[t_k, t_k + T_s]`` over which the inverter held
the voltage ``u_k``, with the currents ``z_k`` measured at the sample's end:

    x- = f(x, u_k)                       (31)  RK4 (default; or k RK4 substeps, or Euler): ``.model``
    F  = df/dx at the previous estimate  (28)  exact derivative of the discrete map
    P- = F P F^T + Q                     (29)  additive process noise, W_k = I
    S  = H P- H^T + R,  K = P- H^T S^-1  (30)  H = [I_2 0], V_k = I; S inverted in closed form (2 x 2)
    x  = x- + K (z_k - H x-)             (32)
    P  = (I - K H) P- (I - K H)^T + K R K^T      Joseph form of (33), then symmetrised

The Joseph form is used instead of the printed ``P = (I - K H) P-`` because it is a sum of two
positive semi-definite terms for any gain, so rounding (the paper's Q spans 1e-17 for the fluxes to 1e-4
for the load torque) cannot push P out of the cone the way the short form's subtraction can; it is also
what filterpy's ``ExtendedKalmanFilter.update`` computes. After the update a Cholesky factorisation checks
that P is positive definite; it reports failure instead of raising, and the step then applies the
recovery rule:

* if the update produced non-finite numbers (or a non-positive innovation determinant), the
  measurement is dropped: ``x <- x-`` and ``P <- P-`` (or, if the prediction itself is not finite, the
  previous estimate is held, ``x <- x``, ``P <- P + Q``);
* a covariance that is still not positive definite is repaired by
  ``railgym.estimation._linalg.repair_covariance_kernel`` (symmetric part, correlation-eigenvalue
  floor; see there).

Each recovery sets the step's flag and is counted (``EKF.recoveries``); a run of 10^6 steps therefore
never stops on a bad covariance (tests/estimation/test_robustness.py forces one).

Kernels (numba, ``cache=True``, callable from other njit code; ``x`` (6,), ``P`` (6, 6) updated in place,
``m`` the packed motor block ``MotorParams.pack(j_eqv, c_v)``, ``Q`` (6, 6), ``R`` (2, 2), ``ts`` [s],
``disc`` 0 = euler, 1 = rk4, k >= 2 = k RK4 substeps):

* ``ekf_step_kernel(x, P, u_a, u_b, z_a, z_b, m, Q, R, ts, disc, diag) -> int``; ``diag`` (4,) receives
  ``[NIS, trace(P), recovered (0.0/1.0), log-likelihood]`` with NIS the normalised innovation squared
  ``y^T S^-1 y`` and the log-likelihood ``log N(y; 0, S)``; both are set to 0.0 on a recovered step whose
  innovation was not finite, so that ``diag`` is always finite. Returns 1 if it recovered, else 0.
* ``ekf_step_work_kernel(..., diag, work)``: the same with a caller-owned ``work`` array
  (``new_work()``), allocation-free; the loops below use it.
* ``ekf_step_batch_kernel(X, P, U, Z, m, Q, R, ts, disc, DIAG) -> int``: N independent filters
  (``X`` (N, 6), ``P`` (N, 6, 6), ``U``, ``Z`` (N, 2), ``DIAG`` (N, 4)) in a plain loop; returns
  the number of filters that recovered. ``ekf_step_batch_parallel_kernel`` (same signature) splits
  the filters over numba threads with ``prange``. It is opt-in, not the default: it only pays on an
  otherwise idle machine, while under load (RL training holding the other core) its thread barrier
  stalls each call by milliseconds. docs/tuning.md has the measurements; benchmarks/bench_estimators.py
  measures both.
* ``ekf_run_kernel(x, P, u_seq, z_seq, m, Q, R, ts, disc, x_hat_seq, p_diag_seq, diag_seq, diag) -> int``:
  a whole recorded sequence (``u_seq``, ``z_seq`` (n, 2)) in one call, ``x_hat_seq`` (n, 6) written;
  ``p_diag_seq`` (n, 6) and ``diag_seq`` (n, 4) are written only if they have n rows (pass
  ``np.empty((0, 6))`` / ``np.empty((0, 4))`` to skip); ``diag`` (4,) receives the last step's
  diagnostics. Returns the number of recovered steps.
"""

from __future__ import annotations

import numba as nb
import numpy as np

from railgym.estimation._filter import FilterBase
from railgym.estimation._update import finish_step_kernel, gain_update_kernel, record_step_kernel
from railgym.estimation.model import MODEL_WORK_ROWS, N_X, model_step_jacobian_kernel

_BATCH_CHUNKS = 16  # work arrays per batched call (threads take chunks; a constant keeps it cacheable)

# Rows of the EKF work array (each row has 6 entries).
_X0, _XP, _K0, _K1, _DV = 0, 1, 2, 3, 4
_F, _PP, _M, _PS, _C, _V, _L, _MW = 6, 12, 18, 24, 30, 36, 42, 48
EKF_WORK_ROWS = _MW + MODEL_WORK_ROWS


def new_work() -> np.ndarray:
    """A work array for ``ekf_step_work_kernel``."""
    return np.zeros((EKF_WORK_ROWS, N_X))


@nb.njit(cache=True)
def ekf_step_work_kernel(x, P, u_a, u_b, z_a, z_b, m, Q, R, ts, disc, diag, work):
    """One EKF step (predict over the sample with ``u`` held, update with ``z`` at its end), in place."""
    n = N_X
    xs, xp, k0, k1, dv = work[_X0], work[_XP], work[_K0], work[_K1], work[_DV]
    F = work[_F:_F + n]
    Pp = work[_PP:_PP + n]
    M = work[_M:_M + n]
    Ps = work[_PS:_PS + n]
    C = work[_C:_C + n]
    V = work[_V:_V + n]
    L = work[_L:_L + n]
    mw = work[_MW:_MW + MODEL_WORK_ROWS]
    for i in range(n):
        xs[i] = x[i]
        for j in range(n):
            Ps[i, j] = P[i, j]

    # Predict: (31), (28), (29).
    # The last row of F is e_6 exactly (dT_L/dt = 0, for every discretisation), so the last rows of F P
    # and of F P F^T need no products.
    model_step_jacobian_kernel(x, u_a, u_b, m, ts, disc, xp, F, mw)
    for i in range(n - 1):
        for j in range(n):
            s = 0.0
            for k in range(n):
                s += F[i, k] * P[k, j]
            M[i, j] = s
    for j in range(n):
        M[n - 1, j] = P[n - 1, j]
    for i in range(n):
        for j in range(i, n - 1):
            s = 0.0
            for k in range(n):
                s += M[i, k] * F[j, k]
            s += Q[i, j]
            Pp[i, j] = s
            Pp[j, i] = s
        s = M[i, n - 1] + Q[i, n - 1]
        Pp[i, n - 1] = s
        Pp[n - 1, i] = s

    # Update: (30), (32), Joseph form of (33).
    s00 = Pp[0, 0] + R[0, 0]
    s01 = Pp[0, 1] + R[0, 1]
    s10 = Pp[1, 0] + R[1, 0]
    s11 = Pp[1, 1] + R[1, 1]
    ok, nis, ll = gain_update_kernel(xp, Pp[:, 0], Pp[:, 1], s00, s01, s10, s11, z_a - xp[0], z_b - xp[1], x,
                                     k0, k1, n)
    if ok:
        for i in range(n):
            for j in range(n):
                M[i, j] = Pp[i, j] - k0[i] * Pp[0, j] - k1[i] * Pp[1, j]
        # Upper triangle of (I - K H) P- (I - K H)^T + K R K^T, mirrored (so P is exactly symmetric).
        r00, r01, r10, r11 = R[0, 0], R[0, 1], R[1, 0], R[1, 1]
        for i in range(n):
            for j in range(i, n):
                krk = k0[i] * (r00 * k0[j] + r01 * k1[j]) + k1[i] * (r10 * k0[j] + r11 * k1[j])
                v = M[i, j] - M[i, 0] * k0[j] - M[i, 1] * k1[j] + krk
                P[i, j] = v
                P[j, i] = v

    # Positive-definiteness check and recovery (module doc).
    return finish_step_kernel(x, P, xs, Ps, xp, Pp, Q, ok, nis, ll, n, L, C, V, dv, diag, 0)


@nb.njit(cache=True)
def ekf_step_kernel(x, P, u_a, u_b, z_a, z_b, m, Q, R, ts, disc, diag):
    """One EKF step; see the module doc. Allocates its work array (use ``ekf_step_work_kernel`` in loops)."""
    work = np.empty((EKF_WORK_ROWS, N_X))
    return ekf_step_work_kernel(x, P, u_a, u_b, z_a, z_b, m, Q, R, ts, disc, diag, work)


@nb.njit(cache=True)
def ekf_step_batch_kernel(X, P, U, Z, m, Q, R, ts, disc, DIAG):
    """One step of N independent EKFs (same model, Q, R), a plain loop; returns how many recovered."""
    work = np.empty((EKF_WORK_ROWS, N_X))
    rec = 0
    for i in range(X.shape[0]):
        rec += ekf_step_work_kernel(X[i], P[i], U[i, 0], U[i, 1], Z[i, 0], Z[i, 1], m, Q, R, ts, disc,
                                    DIAG[i], work)
    return rec


@nb.njit(cache=True, parallel=True)
def ekf_step_batch_parallel_kernel(X, P, U, Z, m, Q, R, ts, disc, DIAG):
    """``ekf_step_batch_kernel`` with the filters split over numba threads (``prange``); opt-in, see the
    module doc for why it is not the default."""
    nf = X.shape[0]
    nchunks = min(nf, _BATCH_CHUNKS)
    rec = 0
    for c in nb.prange(nchunks):
        work = np.empty((EKF_WORK_ROWS, N_X))
        lo = c * nf // nchunks
        hi = (c + 1) * nf // nchunks
        cnt = 0
        for i in range(lo, hi):
            cnt += ekf_step_work_kernel(X[i], P[i], U[i, 0], U[i, 1], Z[i, 0], Z[i, 1], m, Q, R, ts, disc,
                                        DIAG[i], work)
        rec += cnt
    return rec


@nb.njit(cache=True)
def ekf_run_kernel(x, P, u_seq, z_seq, m, Q, R, ts, disc, x_hat_seq, p_diag_seq, diag_seq, diag):
    """Filter a recorded sequence in one call; ``x``, ``P`` end at the final estimate, ``diag`` (4,) holds
    the last step's diagnostics."""
    n = u_seq.shape[0]
    work = np.empty((EKF_WORK_ROWS, N_X))
    write_p = p_diag_seq.shape[0] >= n
    write_d = diag_seq.shape[0] >= n
    rec = 0
    for k in range(n):
        rec += ekf_step_work_kernel(x, P, u_seq[k, 0], u_seq[k, 1], z_seq[k, 0], z_seq[k, 1], m, Q, R, ts, disc,
                                    diag, work)
        record_step_kernel(k, x, P, diag, x_hat_seq, p_diag_seq, diag_seq, write_p, write_d)
    return rec


class EKF(FilterBase):
    """Extended Kalman filter on the six-state motor model, paper eqs (24)-(33).

    Parameters
    ----------
    motor : MotorParams or dict, optional
        The filter's motor model (default ``MotorParams.paper()``).
    j_eqv, c_v : float, optional
        Equivalent inertia [kg m^2] and viscous friction [N m s/rad] at the motor shaft (default
        ``DrivetrainParams.paper()``: 0.07, 0.015).
    Q : ndarray (6, 6), optional
        Process-noise covariance per sample (default ``PAPER_Q``, the paper's Results section).
    R : ndarray (2, 2), optional
        Current-measurement noise covariance [A^2] (default ``PAPER_R``).
    ts : float
        Sampling period [s], the voltage-hold period (default 1e-3 s as in the paper).
    discretisation : {"rk4", "euler"}
        One RK4 step (default) or one forward-Euler step per sample (the paper's, biased at 1 ms).
    x0 : ndarray (6,), optional
        Initial estimate (default ``DEFAULT_X0``, all zero).
    P0 : ndarray (6, 6), optional
        Initial covariance (default ``DEFAULT_P0``).

    >>> import numpy as np
    >>> f = EKF()
    >>> x_hat = f.step([300.0, 0.0], [1.0, 0.0])
    >>> x_hat.shape, f.recoveries
    ((6,), 0)
    """

    _owner = "EKF"

    def _new_work(self) -> np.ndarray:
        return new_work()

    def _step(self, ua, ub, za, zb) -> int:
        return ekf_step_work_kernel(self._x, self._P, ua, ub, za, zb, self._m, self._Q, self._R, self._ts,
                                    self._disc, self._diag, self._work)

    def _run(self, u, z, x_hat, p_diag, diag) -> int:
        return ekf_run_kernel(self._x, self._P, u, z, self._m, self._Q, self._R, self._ts, self._disc, x_hat,
                              p_diag, diag, self._diag)
