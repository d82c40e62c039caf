"""Run loop of a filter with the health monitor (``railgym.estimation.health``) after every step."""

from __future__ import annotations

import numba as nb
import numpy as np

from railgym.estimation._update import record_step_kernel
from railgym.estimation.ekf import EKF_WORK_ROWS, ekf_step_work_kernel
from railgym.estimation.health import MS_HEALTHY, MS_NIS_OK, MS_NIS_WINDOW, health_step_kernel
from railgym.estimation.model import N_X
from railgym.estimation.ukf import UKF_WORK_ROWS, ukf_step_work_kernel

HEALTH_COLUMNS = ("reset", "healthy", "nis_window", "nis_ok")


@nb.njit(cache=True)
def filter_health_run_kernel(kind, x, P, u_seq, z_seq, m, Q, R, ts, disc, ukf_par, redraw, monitor, limits, p0,
                             speed_ref_seq, x_hat_seq, p_diag_seq, diag_seq, health_seq, diag):
    """``kind`` 1 EKF, 2 UKF over a recorded sequence, ``health_step_kernel`` after each step.

    As ``ekf_run_kernel`` / ``ukf_run_kernel``, plus ``monitor``, ``limits``, ``p0`` (see health.py),
    ``speed_ref_seq`` (n,) [rad/s] (NaN: none) and ``health_seq`` (n, 4) (``HEALTH_COLUMNS``), written if
    it has n rows. Returns (recovered steps, resets).
    """
    n = u_seq.shape[0]
    ew = np.empty((EKF_WORK_ROWS, N_X))
    uw = np.empty((UKF_WORK_ROWS, N_X))
    write_p = p_diag_seq.shape[0] >= n
    write_d = diag_seq.shape[0] >= n
    write_h = health_seq.shape[0] >= n
    rec = 0
    resets = 0
    for k in range(n):
        za, zb = z_seq[k, 0], z_seq[k, 1]
        if kind == 1:
            rec += ekf_step_work_kernel(x, P, u_seq[k, 0], u_seq[k, 1], za, zb, m, Q, R, ts, disc, diag, ew)
        else:
            rec += ukf_step_work_kernel(x, P, u_seq[k, 0], u_seq[k, 1], za, zb, m, Q, R, ts, disc, ukf_par[0],
                                        ukf_par[1], ukf_par[2], redraw, diag, uw)
        did = health_step_kernel(x, P, za, zb, diag[0], monitor, limits, p0, speed_ref_seq[k])
        if did:
            resets += 1
        record_step_kernel(k, x, P, diag, x_hat_seq, p_diag_seq, diag_seq, write_p, write_d)
        if write_h:
            health_seq[k, 0] = 1.0 if did else 0.0
            health_seq[k, 1] = monitor[MS_HEALTHY]
            health_seq[k, 2] = monitor[MS_NIS_WINDOW]
            health_seq[k, 3] = monitor[MS_NIS_OK]
    return rec, resets
