"""The compiled control-step pipeline shared by the single env, the vector env and the experiments.

One call advances N independent axles by one control step. Inside, for each drive sample of period T_s:

    flux source (estimator or truth) -> RFOC torque drive (measured currents) -> held voltage
    -> plant RK4 substeps -> current sensors (seeded noise) -> estimator step (EKF / UKF / oracle)

and the truth needed for evaluation is accumulated (adhesion impulse, wear, time past the adhesion peak,
maximum creepage). Python only prepares the arrays and reads the outputs; nothing inside runs Python.
"""

from __future__ import annotations

import numba as nb
import numpy as np

from railgym.estimation.ekf import EKF_WORK_ROWS, ekf_step_work_kernel
from railgym.estimation.sensors import current_sensor_kernel
from railgym.estimation.ukf import UKF_WORK_ROWS, ukf_step_work_kernel
from railgym.physics.contact import peak_kernel
from railgym.physics.drive import DS_UMOD, drive_kernel
from railgym.physics.plant import (
    O_F,
    O_SLIP,
    O_TE,
    O_TL,
    O_XI,
    OUTPUT_SIZE,
    P_EPS,
    P_FN,
    P_VREG,
    STATE_SIZE,
    X_IA,
    X_IB,
    X_PA,
    X_PB,
    X_S,
    X_V,
    X_W,
    plant_advance_kernel,
    plant_outputs_kernel,
)

EST_ORACLE, EST_EKF, EST_UKF = 0, 1, 2
ESTIMATORS = {"oracle": EST_ORACLE, "ekf": EST_EKF, "ukf": EST_UKF}
FLUX_TRUE, FLUX_ESTIMATED = 0, 1
PEAK_MAX_CREEPAGE = 1.5

# Output columns of control_step_kernel (one row per env).
(Q_W_HAT, Q_TL_HAT, Q_TL_VAR, Q_XI, Q_SLIP, Q_F, Q_F_MEAN, Q_V, Q_S, Q_TE, Q_TREF, Q_MU0, Q_F_PEAK,
 Q_XI_PEAK, Q_WEAR, Q_PAST_PEAK, Q_XI_MAX, Q_SLIP_MAX, Q_NIS, Q_TRACE_P, Q_RECOVER, Q_W, Q_TL, Q_UMOD,
 Q_F_PEAK_MEAN) = range(25)
OUT_SIZE = 25


@nb.njit(cache=True)
def axle_step_kernel(i, n_samples, ts, t, x, dstate, xh, ph, z, t_cmd, p, d, m_est, q_est, r_est, est_kind,
                     disc, ukf_par, flux_source, r_starts, r_table, r_trans, r_axis, noise, noise_std, offsets,
                     quant, out):
    """Advance env ``i`` by ``n_samples`` drive samples; write its outputs into ``out[i]``.

    Shapes: t (N,), x (N,7), dstate (N,6), xh (N,6), ph (N,6,6), z (N,2) (last measured currents),
    t_cmd (N,) [N m], p (N, plant vector), d (drive vector), m_est (motor block of the estimator's
    model), q_est (6,6), r_est (2,2), ukf_par (3,) = alpha, beta, kappa, r_starts (N,S) (+inf padded),
    r_table (N,S,5), r_trans (N,), r_axis (N,) int, noise (N, n_samples, 2) standard normal,
    noise_std (N,2) [A], offsets (N,2) [A], quant [A] (0: none), out (N, OUT_SIZE). Every work array is
    local, so envs can be advanced on different threads.
    """
    scratch = np.zeros((6, STATE_SIZE))
    outs = np.zeros(OUTPUT_SIZE)
    u = np.zeros(2)
    work = np.zeros(2)
    diag = np.zeros(4)
    cond = np.zeros(5)
    ekf_work = np.zeros((EKF_WORK_ROWS, 6))
    ukf_work = np.zeros((UKF_WORK_ROWS, 6))
    xi_ = x[i]
    pi_ = p[i]
    rs, rt, rtr, rax = r_starts[i], r_table[i], r_trans[i], r_axis[i]
    # The adhesion peak at the start of the step sets the "past the peak" threshold for the step.
    plant_outputs_kernel(t[i], xi_, pi_, rs, rt, rtr, rax, cond, outs)
    xi_star, f_star0 = peak_kernel(xi_[X_V], pi_[P_VREG], pi_[P_FN], pi_[P_EPS], cond, PEAK_MAX_CREEPAGE)
    work[0] = 0.0
    work[1] = 0.0
    past = 0.0
    xi_max = 0.0
    slip_max = 0.0
    nis = 0.0
    recov = 0.0
    umod = 0.0
    for k in range(n_samples):
        if flux_source == 1 and est_kind != 0:
            pa, pb, w = xh[i, 2], xh[i, 3], xh[i, 4]
        else:
            pa, pb, w = xi_[X_PA], xi_[X_PB], xi_[X_W]
        drive_kernel(z[i, 0], z[i, 1], pa, pb, w, t_cmd[i], d, dstate[i], u)
        if dstate[i, DS_UMOD] > umod:
            umod = dstate[i, DS_UMOD]
        plant_advance_kernel(t[i], xi_, u[0], u[1], ts, pi_, rs, rt, rtr, rax, work, scratch)
        t[i] += ts
        za, zb = current_sensor_kernel(xi_[X_IA], xi_[X_IB], noise[i, k, 0] * noise_std[i, 0],
                                       noise[i, k, 1] * noise_std[i, 1], offsets[i, 0], offsets[i, 1], quant)
        z[i, 0] = za
        z[i, 1] = zb
        if est_kind == 1:
            recov += ekf_step_work_kernel(xh[i], ph[i], u[0], u[1], za, zb, m_est, q_est, r_est, ts, disc, diag,
                                          ekf_work)
            nis += diag[0]
        elif est_kind == 2:
            recov += ukf_step_work_kernel(xh[i], ph[i], u[0], u[1], za, zb, m_est, q_est, r_est, ts, disc,
                                          ukf_par[0], ukf_par[1], ukf_par[2], False, diag, ukf_work)
            nis += diag[0]
        plant_outputs_kernel(t[i], xi_, pi_, rs, rt, rtr, rax, cond, outs)
        if est_kind == 0:
            for j in range(5):
                xh[i, j] = xi_[j]
            xh[i, 5] = outs[O_TL]
        a_xi = abs(outs[O_XI])
        if a_xi > xi_star:
            past += ts
        if a_xi > xi_max:
            xi_max = a_xi
        if abs(outs[O_SLIP]) > slip_max:
            slip_max = abs(outs[O_SLIP])
    xi_end, f_end = peak_kernel(xi_[X_V], pi_[P_VREG], pi_[P_FN], pi_[P_EPS], cond, PEAK_MAX_CREEPAGE)
    dur = n_samples * ts
    o = out[i]
    o[Q_W_HAT] = xh[i, 4]
    o[Q_TL_HAT] = xh[i, 5]
    o[Q_TL_VAR] = ph[i, 5, 5]
    o[Q_XI] = outs[O_XI]
    o[Q_SLIP] = outs[O_SLIP]
    o[Q_F] = outs[O_F]
    o[Q_F_MEAN] = work[0] / dur
    o[Q_V] = xi_[X_V]
    o[Q_S] = xi_[X_S]
    o[Q_TE] = outs[O_TE]
    o[Q_TREF] = dstate[i, 2]
    o[Q_MU0] = cond[0]
    o[Q_F_PEAK] = f_end
    o[Q_XI_PEAK] = xi_end
    o[Q_WEAR] = 2.0 * work[1]  # both wheels [J]
    o[Q_PAST_PEAK] = past
    o[Q_XI_MAX] = xi_max
    o[Q_SLIP_MAX] = slip_max
    o[Q_NIS] = nis / n_samples
    tr = 0.0
    for j in range(6):
        tr += ph[i, j, j]
    o[Q_TRACE_P] = tr
    o[Q_RECOVER] = recov
    o[Q_W] = xi_[X_W]
    o[Q_TL] = outs[O_TL]
    o[Q_UMOD] = umod
    o[Q_F_PEAK_MEAN] = 0.5 * (f_star0 + f_end)


@nb.njit(cache=True)
def control_step_kernel(n_samples, ts, t, x, dstate, xh, ph, z, t_cmd, p, d, m_est, q_est, r_est, est_kind,
                        disc, ukf_par, flux_source, r_starts, r_table, r_trans, r_axis, noise, noise_std,
                        offsets, quant, out):
    """All envs, one after the other (see ``axle_step_kernel`` for the arguments)."""
    for i in range(x.shape[0]):
        axle_step_kernel(i, n_samples, ts, t, x, dstate, xh, ph, z, t_cmd, p, d, m_est, q_est, r_est, est_kind,
                         disc, ukf_par, flux_source, r_starts, r_table, r_trans, r_axis, noise, noise_std, offsets,
                         quant, out)


@nb.njit(cache=True, parallel=True)
def control_step_parallel_kernel(n_samples, ts, t, x, dstate, xh, ph, z, t_cmd, p, d, m_est, q_est, r_est,
                                 est_kind, disc, ukf_par, flux_source, r_starts, r_table, r_trans, r_axis, noise,
                                 noise_std, offsets, quant, out):
    """All envs spread over numba's threads; the same numbers as ``control_step_kernel`` (envs are independent)."""
    for i in nb.prange(x.shape[0]):
        axle_step_kernel(i, n_samples, ts, t, x, dstate, xh, ph, z, t_cmd, p, d, m_est, q_est, r_est, est_kind,
                         disc, ukf_par, flux_source, r_starts, r_table, r_trans, r_axis, noise, noise_std, offsets,
                         quant, out)
