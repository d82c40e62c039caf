"""The compiled control-step pipeline of the single env, the vector env and the SB3 VecEnv.

One call advances N independent axles by one control step: for each drive sample of period T_s it runs
the drive sample shared with the Simulator and the experiments (``railgym.physics.sample``):

    flux source (estimator or truth) -> RFOC torque drive (measured currents) -> held voltage
    -> plant RK4 substeps -> current sensors (seeded noise) -> estimator step (EKF / UKF / oracle)

and accumulates the truth needed for the reward and evaluation (adhesion impulse, wear, time past the
adhesion peak, maximum creepage). After each estimator step the health monitor
(``railgym.estimation.health``) checks the estimate and re-initialises a lost filter. ``railgym.envs.task``
wraps it into the whole compiled env step.
"""

from __future__ import annotations

from typing import NamedTuple

import numba as nb
import numpy as np

from railgym.estimation.health import MS_HEALTHY, MS_NIS_OK, MS_NIS_WINDOW, MS_RESETS, health_step_kernel
from railgym.physics.contact import C_MU0, peak_kernel
from railgym.physics.drive import D_TS, DS_TREF, DS_UMOD
from railgym.physics.plant import (
    O_F,
    O_SLIP,
    O_TE,
    O_TL,
    O_XI,
    P_EPS,
    P_FN,
    P_VREG,
    W_IMPULSE,
    W_WEAR,
    WORK_FIELDS,
    X_S,
    X_V,
    X_W,
    RailTables,
)
from railgym.physics.sample import (
    E_TL,
    E_W,
    EST_EKF,
    EST_ORACLE,
    EST_UKF,
    FLUX_ESTIMATED,
    FLUX_TRUE,
    AxleState,
    SampleModel,
    Sensors,
    drive_sample_kernel,
    new_buffers,
)
from railgym.physics.sample import ESTIMATORS as ESTIMATOR_NAMES

ESTIMATORS = {name: code for code, name in enumerate(ESTIMATOR_NAMES)}
PEAK_MAX_CREEPAGE = 1.5

#: Output columns of the pipeline (one row per env), see ``axle_step_kernel``.
OUT_FIELDS = ("w_hat", "tl_hat", "tl_var", "xi", "slip", "f", "f_mean", "v", "s", "te", "t_ref", "mu0", "f_peak",
              "xi_peak", "wear", "past_peak", "xi_max", "slip_max", "nis", "trace_p", "recoveries", "w", "tl",
              "umod", "f_peak_mean", "resets", "healthy", "nis_window", "nis_ok")
(Q_W_HAT, Q_TL_HAT, Q_TL_VAR, Q_XI, Q_SLIP, Q_F, Q_F_MEAN, Q_V, Q_S, Q_TE, Q_TREF, Q_MU0, Q_F_PEAK,
 Q_XI_PEAK, Q_WEAR, Q_PAST_PEAK, Q_XI_MAX, Q_SLIP_MAX, Q_NIS, Q_TRACE_P, Q_RECOVER, Q_W, Q_TL, Q_UMOD,
 Q_F_PEAK_MEAN, Q_RESETS, Q_HEALTHY, Q_NIS_WINDOW, Q_NIS_OK) = range(len(OUT_FIELDS))
OUT_SIZE = len(OUT_FIELDS)


#: The constants of N axles: a :class:`railgym.physics.sample.SampleModel` whose ``plant`` is (N, plant
#: vector), one row per axle (the scenario sets the wheel load and the vehicle), the rest shared.
EnvModel = SampleModel


class EnvState(NamedTuple):
    """The batched state: ``t`` (N,) [s], ``x`` (N, 7), ``drive`` (N, DRIVE_STATE_SIZE), ``xh`` (N, 6),
    ``ph`` (N, 6, 6), ``z`` (N, 2) (see :class:`railgym.physics.sample.AxleState`), ``monitor``
    (N, MONITOR_SIZE) the estimator health monitors (``railgym.estimation.health``)."""

    t: np.ndarray
    x: np.ndarray
    drive: np.ndarray
    xh: np.ndarray
    ph: np.ndarray
    z: np.ndarray
    monitor: np.ndarray


class EnvHealth(NamedTuple):
    """The estimator health monitor's settings: ``enabled``, its ``limits``
    (``railgym.estimation.health.preset_limits``) and the covariance ``p0`` (6, 6) a re-initialised filter
    starts from."""

    enabled: bool
    limits: np.ndarray
    p0: np.ndarray


class EnvRails(NamedTuple):
    """The batched rail tables: ``starts`` (N, S) (+inf padded), ``table`` (N, S, 5), ``transition`` (N,),
    ``axis`` (N,) int (see :class:`railgym.physics.plant.RailTables`)."""

    starts: np.ndarray
    table: np.ndarray
    transition: np.ndarray
    axis: np.ndarray


class EnvSensors(NamedTuple):
    """The batched current sensors: noise standard deviations ``std`` (N, 2) [A], ``offsets`` (N, 2) [A] and
    the quantisation step ``quant`` [A] (0: none)."""

    std: np.ndarray
    offsets: np.ndarray
    quant: float


@nb.njit(cache=True)
def axle_step_kernel(i, n_samples, t_cmd, noise, st, model, rails, sensors, health, out):
    """Advance env ``i`` by ``n_samples`` drive samples with torque command ``t_cmd[i]`` [N m]; write its
    outputs (``OUT_FIELDS``) into ``out[i]``. ``noise`` (N, n_samples, 2) is standard normal. Every work
    array is local, so envs can be advanced on different threads. With ``health.enabled`` the monitor
    ``st.monitor[i]`` checks the estimate after every sample (and re-initialises a lost filter)."""
    b = new_buffers()
    work = np.zeros(len(WORK_FIELDS))
    s = AxleState(st.x[i], st.drive[i], st.xh[i], st.ph[i], st.z[i], work)
    m = SampleModel(model.plant[i], model.drive, model.est_motor, model.est_q, model.est_r, model.ukf,
                    model.estimator, model.disc, model.flux_source)
    rail = RailTables(rails.starts[i], rails.table[i], rails.transition[i], rails.axis[i])
    sens = Sensors(sensors.offsets[i], sensors.quant)
    x, p = s.x, m.plant
    ts = m.drive[D_TS]
    # The adhesion peak at the start of the step sets the "past the peak" threshold for the step. It is the
    # peak at the end of the previous step (or of the reset): the same state, time and rail condition.
    xi_star, f_star0 = out[i, Q_XI_PEAK], out[i, Q_F_PEAK]
    past = 0.0
    xi_max = 0.0
    slip_max = 0.0
    nis = 0.0
    recov = 0.0
    umod = 0.0
    healthy = 1.0
    monitor = st.monitor[i]
    watch = health.enabled and m.estimator != EST_ORACLE
    outs = b.outs
    for k in range(n_samples):
        _, _, rec, nis_k = drive_sample_kernel(st.t[i], t_cmd[i], noise[i, k, 0] * sensors.std[i, 0],
                                               noise[i, k, 1] * sensors.std[i, 1], s, m, rail, sens, b)
        st.t[i] += ts
        recov += rec
        nis += nis_k
        if watch:
            health_step_kernel(s.xh, s.ph, s.z[0], s.z[1], nis_k, monitor, health.limits, health.p0, np.nan)
            if monitor[MS_HEALTHY] < healthy:
                healthy = monitor[MS_HEALTHY]
        if s.drive[DS_UMOD] > umod:
            umod = s.drive[DS_UMOD]
        a_xi = abs(outs[O_XI])
        if a_xi > xi_star:
            past += ts
        if a_xi > xi_max:
            xi_max = a_xi
        if abs(outs[O_SLIP]) > slip_max:
            slip_max = abs(outs[O_SLIP])
    xi_end, f_end = peak_kernel(x[X_V], p[P_VREG], p[P_FN], p[P_EPS], b.cond, PEAK_MAX_CREEPAGE)
    dur = n_samples * ts
    o = out[i]
    xh, ph = s.xh, s.ph
    o[Q_W_HAT] = xh[E_W]
    o[Q_TL_HAT] = xh[E_TL]
    o[Q_TL_VAR] = ph[E_TL, E_TL]
    o[Q_XI] = outs[O_XI]
    o[Q_SLIP] = outs[O_SLIP]
    o[Q_F] = outs[O_F]
    o[Q_F_MEAN] = work[W_IMPULSE] / dur
    o[Q_V] = x[X_V]
    o[Q_S] = x[X_S]
    o[Q_TE] = outs[O_TE]
    o[Q_TREF] = s.drive[DS_TREF]
    o[Q_MU0] = b.cond[C_MU0]
    o[Q_F_PEAK] = f_end
    o[Q_XI_PEAK] = xi_end
    o[Q_WEAR] = 2.0 * work[W_WEAR]  # both wheels [J]
    o[Q_PAST_PEAK] = past
    o[Q_XI_MAX] = xi_max
    o[Q_SLIP_MAX] = slip_max
    o[Q_NIS] = nis / n_samples
    tr = 0.0
    for j in range(ph.shape[0]):
        tr += ph[j, j]
    o[Q_TRACE_P] = tr
    o[Q_RECOVER] = recov
    o[Q_W] = x[X_W]
    o[Q_TL] = outs[O_TL]
    o[Q_UMOD] = umod
    o[Q_F_PEAK_MEAN] = 0.5 * (f_star0 + f_end)
    o[Q_RESETS] = monitor[MS_RESETS]
    o[Q_HEALTHY] = healthy
    o[Q_NIS_WINDOW] = monitor[MS_NIS_WINDOW]
    o[Q_NIS_OK] = monitor[MS_NIS_OK]


@nb.njit(cache=True)
def control_step_kernel(n_samples, t_cmd, noise, st, model, rails, sensors, health, out):
    """All envs, one after the other (see ``axle_step_kernel`` for the arguments)."""
    for i in range(st.x.shape[0]):
        axle_step_kernel(i, n_samples, t_cmd, noise, st, model, rails, sensors, health, out)


@nb.njit(cache=True, parallel=True)
def control_step_parallel_kernel(n_samples, t_cmd, noise, st, model, rails, sensors, health, out):
    """All envs spread over numba's threads; the same numbers as ``control_step_kernel`` (envs are independent)."""
    for i in nb.prange(st.x.shape[0]):
        axle_step_kernel(i, n_samples, t_cmd, noise, st, model, rails, sensors, health, out)


__all__ = ["EST_EKF", "EST_ORACLE", "EST_UKF", "FLUX_ESTIMATED", "FLUX_TRUE", "EnvHealth", "EnvModel", "EnvRails",
           "EnvSensors", "EnvState", "OUT_FIELDS", "axle_step_kernel", "control_step_kernel"]
