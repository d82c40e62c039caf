"""Consistency of the filters: matched-model Monte Carlo, NEES, NIS and their chi-square bounds.

A Kalman filter is *consistent* (Bar-Shalom, Li and Kirubarajan, "Estimation with Applications to
Tracking and Navigation", ch. 5.4) when its covariance tells the truth: the estimation error
``e = x - x_hat`` has zero mean and covariance ``P``. Two statistics test it over ``N`` independent Monte
Carlo runs:

* NEES (normalised estimation error squared), ``eps_k = e_k^T P_k^-1 e_k``: chi-square with ``n_x = 6``
  degrees of freedom when consistent; it needs the truth;
* NIS (normalised innovation squared), ``nu_k = y_k^T S_k^-1 y_k`` with the innovation ``y`` and its
  covariance ``S``: chi-square with ``n_z = 2``; the filters report it in their diagnostics.

The average of the statistic over the N runs and the K steps of a window is tested against the two-sided
``1 - alpha`` interval of ``chi2(N d) / N`` (``chi2_interval``). That interval counts only the runs as
independent; averaging over correlated time steps narrows the spread further, so the interval is
conservative (wide) for the time average, and a mean outside it is a clear failure.

The test is exact only where the filter's model is the plant. ``simulate_model`` makes such plants: the
filter's own discrete model ``x_{k+1} = f(x_k, u_k) + w_k``, ``w ~ N(0, Q)``, measured as
``z = H x + v``, ``v ~ N(0, R)``, driven by a recorded voltage sequence (the paper's experiment A);
``mc_filter_run`` runs N filters on N such records in one compiled call and returns the NEES, the NIS
and the errors. Against the real plant (7 states, the load torque following the contact instead of a
random walk, the voltage held while the currents ripple) the same statistics measure how far the
model is from the truth.

All random draws come from a seeded ``numpy.random.Generator``.
"""

from __future__ import annotations

import numba as nb
import numpy as np
from scipy import stats

from railgym.estimation._linalg import chol_kernel
from railgym.estimation.ekf import _XP as EKF_XP_ROW
from railgym.estimation.ekf import EKF_WORK_ROWS, ekf_step_work_kernel
from railgym.estimation.model import MODEL_WORK_ROWS, N_X, N_Z, disc_code, model_step_kernel
from railgym.estimation.ukf import _XP as UKF_XP_ROW
from railgym.estimation.ukf import UKF_WORK_ROWS, ukf_step_work_kernel

KIND_EKF, KIND_UKF = 1, 2
KINDS = {"ekf": KIND_EKF, "ukf": KIND_UKF}


def chi2_interval(dof: int, n_runs: int, alpha: float = 0.05) -> tuple[float, float]:
    """Two-sided ``1 - alpha`` interval of the N-run average of a chi-square(``dof``) statistic,
    ``[chi2.ppf(alpha/2, N dof) / N, chi2.ppf(1 - alpha/2, N dof) / N]``."""
    if int(dof) != dof or dof < 1:
        raise ValueError(f"chi2_interval: dof must be an integer >= 1, got {dof!r}")
    if int(n_runs) != n_runs or n_runs < 1:
        raise ValueError(f"chi2_interval: n_runs must be an integer >= 1, got {n_runs!r}")
    if not 0.0 < alpha < 1.0:
        raise ValueError(f"chi2_interval: alpha must be in (0, 1), got {alpha!r}")
    k = int(dof) * int(n_runs)
    return float(stats.chi2.ppf(alpha / 2, k) / n_runs), float(stats.chi2.ppf(1 - alpha / 2, k) / n_runs)


@nb.njit(cache=True)
def nees_kernel(e, P, L, y, n):
    """``e^T P^-1 e`` through the Cholesky factor of P (``L`` (n, n), ``y`` (n,) scratch); NaN if P is
    not positive definite."""
    if not chol_kernel(P, L, n):
        return np.nan
    s = 0.0
    for i in range(n):
        acc = e[i]
        for k in range(i):
            acc -= L[i, k] * y[k]
        y[i] = acc / L[i, i]
        s += y[i] * y[i]
    return s


@nb.njit(cache=True)
def simulate_model_kernel(x0, u_seq, m, q_chol, ts, disc, w_std, v_noise, r_chol, x_out, z_out):
    """N truth trajectories of the filter's model.

    ``x0`` (N, 6) initial states; ``u_seq`` (n, 2) the voltage held over each sample (shared);
    ``w_std`` (N, n, 6) and ``v_noise`` (N, n, 2) standard-normal draws; ``q_chol`` (6, 6), ``r_chol``
    (2, 2) lower Cholesky factors of Q and R. Writes ``x_out`` (N, n, 6), the state at each sample's end,
    and ``z_out`` (N, n, 2), the currents measured there.
    """
    nr, n = x_out.shape[0], u_seq.shape[0]
    work = np.empty((MODEL_WORK_ROWS, N_X))
    x = np.empty(N_X)
    xn = np.empty(N_X)
    for r in range(nr):
        for i in range(N_X):
            x[i] = x0[r, i]
        for k in range(n):
            model_step_kernel(x, u_seq[k, 0], u_seq[k, 1], m, ts, disc, xn, work)
            for i in range(N_X):
                acc = 0.0
                for j in range(i + 1):
                    acc += q_chol[i, j] * w_std[r, k, j]
                x[i] = xn[i] + acc
                x_out[r, k, i] = x[i]
            z_out[r, k, 0] = x[0] + r_chol[0, 0] * v_noise[r, k, 0]
            z_out[r, k, 1] = x[1] + r_chol[1, 0] * v_noise[r, k, 0] + r_chol[1, 1] * v_noise[r, k, 1]


@nb.njit(cache=True)
def mc_filter_kernel(kind, x_true, z_seq, u_seq, x0, P0, m, Q, R, ts, disc, ukf_par, nees, nis, err, innov):
    """N filters (``kind`` 1 EKF, 2 UKF), each on its own record; per step the NEES, the NIS and the error.

    ``x_true`` (N, n, 6), ``z_seq`` (N, n, 2), ``u_seq`` (n, 2) shared, ``x0`` (N, 6) the filters' starts,
    ``P0`` (6, 6), ``ukf_par`` (3,) = alpha, beta, kappa. Writes ``nees``, ``nis`` (N, n), ``err``
    (N, n, 6) = truth - estimate and ``innov`` (N, n, 2) = z - H x- (the predicted mean, read from the
    step kernels' work rows). Returns the number of recovered steps.
    """
    nr, n = x_true.shape[0], u_seq.shape[0]
    ew = np.empty((EKF_WORK_ROWS, N_X))
    uw = np.empty((UKF_WORK_ROWS, N_X))
    x = np.empty(N_X)
    P = np.empty((N_X, N_X))
    diag = np.zeros(4)
    L = np.empty((N_X, N_X))
    y = np.empty(N_X)
    e = np.empty(N_X)
    rec = 0
    for r in range(nr):
        for i in range(N_X):
            x[i] = x0[r, i]
            for j in range(N_X):
                P[i, j] = P0[i, j]
        for k in range(n):
            if kind == 1:
                rec += ekf_step_work_kernel(x, P, u_seq[k, 0], u_seq[k, 1], z_seq[r, k, 0], z_seq[r, k, 1], m, Q, R,
                                            ts, disc, diag, ew)
                innov[r, k, 0] = z_seq[r, k, 0] - ew[EKF_XP_ROW, 0]
                innov[r, k, 1] = z_seq[r, k, 1] - ew[EKF_XP_ROW, 1]
            else:
                rec += ukf_step_work_kernel(x, P, u_seq[k, 0], u_seq[k, 1], z_seq[r, k, 0], z_seq[r, k, 1], m, Q, R,
                                            ts, disc, ukf_par[0], ukf_par[1], ukf_par[2], False, diag, uw)
                innov[r, k, 0] = z_seq[r, k, 0] - uw[UKF_XP_ROW, 0]
                innov[r, k, 1] = z_seq[r, k, 1] - uw[UKF_XP_ROW, 1]
            for i in range(N_X):
                e[i] = x_true[r, k, i] - x[i]
                err[r, k, i] = e[i]
            nees[r, k] = nees_kernel(e, P, L, y, N_X)
            nis[r, k] = diag[0]
    return rec


def _chol(a, name: str) -> np.ndarray:
    try:
        return np.linalg.cholesky(np.asarray(a, dtype=float))
    except np.linalg.LinAlgError:
        raise ValueError(f"{name} must be positive definite") from None


def simulate_model(x0, u_seq, m, Q, R, ts: float, rng: np.random.Generator, *, n_runs: int,
                   discretisation: str = "rk4", P0=None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``n_runs`` truth trajectories of the filter's own model (module doc) on the voltages ``u_seq``.

    The initial states are ``x0`` (6,) plus ``N(0, P0)`` draws (``P0`` None: all equal ``x0``). Returns
    ``(x0s (N, 6), x_true (N, n, 6), z (N, n, 2))``.
    """
    if not isinstance(rng, np.random.Generator):
        raise ValueError(f"simulate_model: rng must be a numpy Generator, got {type(rng).__name__}")
    if int(n_runs) != n_runs or n_runs < 1:
        raise ValueError(f"simulate_model: n_runs must be an integer >= 1, got {n_runs!r}")
    u = np.ascontiguousarray(u_seq, dtype=float)
    if u.ndim != 2 or u.shape[1] != 2:
        raise ValueError(f"simulate_model: u_seq must have shape (n, 2), got {u.shape}")
    x0 = np.asarray(x0, dtype=float)
    if x0.shape != (N_X,):
        raise ValueError(f"simulate_model: x0 must have shape (6,), got {x0.shape}")
    n_runs, n = int(n_runs), u.shape[0]
    x0s = np.tile(x0, (n_runs, 1))
    if P0 is not None:
        x0s = x0s + rng.standard_normal((n_runs, N_X)) @ _chol(P0, "simulate_model: P0").T
    w = rng.standard_normal((n_runs, n, N_X))
    v = rng.standard_normal((n_runs, n, N_Z))
    x_out = np.empty((n_runs, n, N_X))
    z_out = np.empty((n_runs, n, N_Z))
    simulate_model_kernel(x0s, u, np.ascontiguousarray(m, dtype=float), _chol(Q, "simulate_model: Q"), float(ts),
                          disc_code(discretisation), w, v, _chol(R, "simulate_model: R"), x_out, z_out)
    return x0s, x_out, z_out


def mc_filter_run(kind: str, x_true, z, u_seq, x0, P0, m, Q, R, ts: float, *, discretisation: str = "rk4",
                  ukf_par=(1.0, 0.0, 1.0)) -> dict:
    """Run N filters of ``kind`` ("ekf" or "ukf") on N records; ``x0`` (6,) or (N, 6).

    Returns ``{"nees": (N, n), "nis": (N, n), "err": (N, n, 6), "innov": (N, n, 2), "recoveries": int}``.
    """
    if kind not in KINDS:
        raise ValueError(f"mc_filter_run: kind must be one of {tuple(KINDS)}, got {kind!r}")
    xt = np.ascontiguousarray(x_true, dtype=float)
    zz = np.ascontiguousarray(z, dtype=float)
    u = np.ascontiguousarray(u_seq, dtype=float)
    if xt.ndim != 3 or xt.shape[2] != N_X or zz.shape != xt.shape[:2] + (N_Z,) or u.shape != (xt.shape[1], 2):
        raise ValueError(f"mc_filter_run: x_true (N, n, 6), z (N, n, 2) and u_seq (n, 2) must agree, got "
                         f"{xt.shape}, {zz.shape}, {u.shape}")
    nr, n = xt.shape[:2]
    x0 = np.asarray(x0, dtype=float)
    x0s = np.ascontiguousarray(np.broadcast_to(x0, (nr, N_X)))
    nees = np.empty((nr, n))
    nis = np.empty((nr, n))
    err = np.empty((nr, n, N_X))
    innov = np.empty((nr, n, N_Z))
    rec = mc_filter_kernel(KINDS[kind], xt, zz, u, x0s, np.ascontiguousarray(P0, dtype=float),
                           np.ascontiguousarray(m, dtype=float), np.ascontiguousarray(Q, dtype=float),
                           np.ascontiguousarray(R, dtype=float), float(ts), disc_code(discretisation),
                           np.asarray(ukf_par, dtype=float), nees, nis, err, innov)
    return {"nees": nees, "nis": nis, "err": err, "innov": innov, "recoveries": int(rec)}


def innovation_autocorrelation(innov: np.ndarray, lag: int = 1, k_from: int = 0) -> np.ndarray:
    """Normalised autocorrelation at ``lag`` of each innovation component, pooled over the runs:
    ``sum y_k y_{k+lag} / sqrt(sum y_k^2 sum y_{k+lag}^2)`` (2,). For a white innovation sequence (an
    optimal gain: Bar-Shalom's whiteness test) it is about N(0, 1 / (N K)) with N K the pooled pairs."""
    y = np.asarray(innov, dtype=float)
    if y.ndim != 3 or int(lag) != lag or not 1 <= lag < y.shape[1] - k_from:
        raise ValueError(f"innovation_autocorrelation: innov must be (N, n, m) and 1 <= lag < n - k_from, "
                         f"got {y.shape}, lag {lag!r}")
    a, b = y[:, k_from:-lag], y[:, k_from + lag:]
    return np.sum(a * b, axis=(0, 1)) / np.sqrt(np.sum(a * a, axis=(0, 1)) * np.sum(b * b, axis=(0, 1)))


def average_statistic(stat: np.ndarray, k_from: int = 0) -> float:
    """The mean of a per-run, per-step statistic (N, n) over all runs and the steps from ``k_from`` on."""
    s = np.asarray(stat, dtype=float)
    if s.ndim != 2 or not 0 <= k_from < s.shape[1]:
        raise ValueError(f"average_statistic: stat must be (N, n) and 0 <= k_from < n, got {s.shape}, {k_from}")
    return float(np.mean(s[:, k_from:]))


__all__ = ["chi2_interval", "simulate_model", "mc_filter_run", "average_statistic", "innovation_autocorrelation",
           "nees_kernel", "simulate_model_kernel", "mc_filter_kernel"]
