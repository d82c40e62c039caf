"""filterpy 2.0.0's EKF and UKF on the same inputs as railgym's filters, for Table 3's run times.

The model functions handed to filterpy are railgym's compiled transition and Jacobian kernels called
directly (one RK4 step per sample, the voltage held), so the timing compares the filter machinery, as in
benchmarks/bench_estimators.py. filterpy is a test extra (``pip install -e .[dev]``); without it the run
times are reported as ``None``.

filterpy's UKF redraws its sigma points after the predict (railgym's default follows the paper and does
not; see ``railgym.estimation.ukf``), so its estimates differ from railgym's UKF by a little; its EKF
computes the same algorithm (Joseph form) and agrees to rounding. Both differences are reported.
"""

from __future__ import annotations

import time

import numpy as np

from railgym.estimation.model import MODEL_WORK_ROWS, model_step_jacobian_kernel, model_step_kernel

RK4 = 1


def available() -> str | None:
    """filterpy's version, or None if it is not installed."""
    try:
        import filterpy
    except ImportError:
        return None
    return filterpy.__version__


def run_filterpy(kind: str, m, u, z, x0, P0, Q, R, ts: float, alpha: float = 1.0, beta: float = 0.0,
                 kappa: float = 1.0) -> tuple[np.ndarray, float]:
    """Filter ``u``, ``z`` (n, 2) with filterpy's ``kind`` ("ekf" or "ukf"); returns (x_hat (n, 6), wall s)."""
    from filterpy.kalman import ExtendedKalmanFilter, MerweScaledSigmaPoints, UnscentedKalmanFilter

    work = np.empty((MODEL_WORK_ROWS, 6))
    jac = np.empty((6, 6))
    nxt = np.empty(6)
    H = np.eye(2, 6)
    n = u.shape[0]
    x_hat = np.empty((n, 6))

    def fx(x, dt, u):
        out = np.empty(6)
        model_step_kernel(x, u[0], u[1], m, dt, RK4, out, work)
        return out

    if kind == "ekf":
        class Ekf(ExtendedKalmanFilter):
            def predict_x(self, u=0):
                self.x = fx(self.x, ts, u)

        f = Ekf(dim_x=6, dim_z=2)
        f.x, f.P, f.Q, f.R = x0.copy(), P0.copy(), Q.copy(), R.copy()

        def h_jac(_x):
            return H

        def hx(x):
            return H @ x

        t0 = time.perf_counter()
        for k in range(n):
            model_step_jacobian_kernel(f.x, u[k, 0], u[k, 1], m, ts, RK4, nxt, jac, work)
            f.F = jac.copy()
            f.predict(u=u[k])
            f.update(z[k], HJacobian=h_jac, Hx=hx)
            x_hat[k] = f.x
        return x_hat, time.perf_counter() - t0
    if kind == "ukf":
        pts = MerweScaledSigmaPoints(6, alpha=alpha, beta=beta, kappa=kappa)
        f = UnscentedKalmanFilter(dim_x=6, dim_z=2, dt=ts, hx=lambda x: x[:2].copy(), fx=fx, points=pts)
        f.x, f.P, f.Q, f.R = x0.copy(), P0.copy(), Q.copy(), R.copy()
        t0 = time.perf_counter()
        for k in range(n):
            f.predict(u=u[k])
            f.update(z[k])
            x_hat[k] = f.x
        return x_hat, time.perf_counter() - t0
    raise ValueError(f"kind must be 'ekf' or 'ukf', got {kind!r}")
