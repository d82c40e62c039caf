"""One drive sample, written once: drive -> held voltage -> plant RK4 substeps -> sensors -> estimator.

Every compiled loop of railgym advances the axle with :func:`drive_sample_kernel` and adds only its own
outer loop: the env pipeline (``railgym.envs.pipeline``: N axles, a control step of several samples and
the truth the reward needs), the :class:`~railgym.physics.simulation.Simulator` (the true state as the
drive's flux source, noiseless sensors, no estimator) and the low-speed experiment
(``railgym.experiments.low_speed``: a speed loop on the EKF's speed).

The arguments are named tuples that numba compiles (no cost against loose arguments, measured):
:class:`SampleModel` (the constants), :class:`AxleState` (the state carried between samples, mutated in
place), :class:`~railgym.physics.plant.RailTables`, :class:`Sensors` and :class:`SampleBuffers` (work
arrays, so that axles can be advanced on different threads).
"""

from __future__ import annotations

from typing import NamedTuple

import numba as nb
import numpy as np

from railgym.estimation.ekf import EKF_WORK_ROWS, ekf_step_work_kernel
from railgym.estimation.model import N_X, STATE_NAMES
from railgym.estimation.sensors import current_sensor_kernel
from railgym.estimation.ukf import UKF_WORK_ROWS, ukf_step_work_kernel
from railgym.physics.contact import CONDITION_SIZE
from railgym.physics.drive import D_TS, drive_kernel
from railgym.physics.plant import (
    O_TL,
    OUTPUT_SIZE,
    SCRATCH_ROWS,
    STATE_SIZE,
    X_IA,
    X_IB,
    X_PA,
    X_PB,
    X_W,
    plant_advance_kernel,
    plant_outputs_kernel,
)

#: The estimator run after each sample: the oracle copies the true state (and T_L) into the estimate.
ESTIMATORS = ("oracle", "ekf", "ukf")
EST_ORACLE, EST_EKF, EST_UKF = range(len(ESTIMATORS))
#: The drive's flux source: the plant's true rotor flux and speed, or the estimate.
FLUX_SOURCES = ("true", "estimator")
FLUX_TRUE, FLUX_ESTIMATED = range(len(FLUX_SOURCES))
#: Entries of the estimate (the estimators' state order).
E_IA, E_IB, E_PA, E_PB, E_W, E_TL = range(len(STATE_NAMES))
#: The UKF's sigma-point parameters in ``SampleModel.ukf``.
UKF_PARAMETERS = ("alpha", "beta", "kappa")
U_ALPHA, U_BETA, U_KAPPA = range(len(UKF_PARAMETERS))
#: The estimators' per-step diagnostics (``diag``): normalised innovation squared, trace P, recovered,
#: log-likelihood.
DIAG_FIELDS = ("nis", "trace_p", "recovered", "log_likelihood")
DIAG_NIS = DIAG_FIELDS.index("nis")


class SampleModel(NamedTuple):
    """The constants of one axle's drive sample.

    ``plant``: packed plant vector (``PlantParams.pack``); ``drive``: packed drive vector
    (``TorqueDriveParams.pack``); ``est_motor``: motor block of the estimator's model; ``est_q`` (6, 6),
    ``est_r`` (2, 2): its covariances; ``ukf``: (alpha, beta, kappa); ``estimator``: ``EST_*``; ``disc``: the
    estimator's discretisation code (``railgym.estimation.model.DISCRETISATIONS``); ``flux_source``:
    ``FLUX_*``.
    """

    plant: np.ndarray
    drive: np.ndarray
    est_motor: np.ndarray
    est_q: np.ndarray
    est_r: np.ndarray
    ukf: np.ndarray
    estimator: int
    disc: int
    flux_source: int


class AxleState(NamedTuple):
    """The state one drive sample advances (arrays, changed in place).

    ``x`` (7,) plant state; ``drive`` (DRIVE_STATE_SIZE,) drive state; ``xh`` (6,), ``ph`` (6, 6) the estimate
    and its covariance; ``z`` (2,) the last measured currents [A] (what the drive regulates on); ``work`` (2,)
    the plant's work integrals (``railgym.physics.plant.WORK_FIELDS``).
    """

    x: np.ndarray
    drive: np.ndarray
    xh: np.ndarray
    ph: np.ndarray
    z: np.ndarray
    work: np.ndarray


class Sensors(NamedTuple):
    """The current sensors' offsets (2,) [A] and quantisation step [A] (0: none); the noise is per sample."""

    offsets: np.ndarray
    quant: float


class SampleBuffers(NamedTuple):
    """Work arrays of one sample; after :func:`drive_sample_kernel`, ``u`` holds the voltage applied over the
    sample [V], ``outs`` the plant's outputs (``OUTPUT_FIELDS``) and ``cond`` the rail condition at its end."""

    scratch: np.ndarray
    u: np.ndarray
    cond: np.ndarray
    outs: np.ndarray
    diag: np.ndarray
    ekf: np.ndarray
    ukf: np.ndarray


@nb.njit(cache=True)
def new_buffers():
    """Fresh :class:`SampleBuffers` (callable from Python and from compiled code)."""
    return SampleBuffers(np.zeros((SCRATCH_ROWS, STATE_SIZE)), np.zeros(2), np.zeros(CONDITION_SIZE),
                         np.zeros(OUTPUT_SIZE), np.zeros(len(DIAG_FIELDS)), np.zeros((EKF_WORK_ROWS, N_X)),
                         np.zeros((UKF_WORK_ROWS, N_X)))


@nb.njit(cache=True)
def drive_sample_kernel(t, t_cmd, noise_a, noise_b, s, m, rail, sensors, b):
    """One drive sample from time ``t`` [s] with torque command ``t_cmd`` [N m]; ``noise_a, noise_b`` [A] are
    the sensors' noise at the sample's end. Returns (applied torque reference [N m], RK4 substeps, 1.0 if the
    estimator recovered from a failure else 0.0, its normalised innovation squared).

    1. the drive (RFOC) on the measured currents ``s.z`` and the flux source's flux and speed -> ``b.u``;
    2. the plant over the sample with ``b.u`` held (``plant_advance_kernel``);
    3. the current sensors at the sample's end -> ``s.z``;
    4. the estimator's predict (with ``b.u``) and update (with ``s.z``);
    5. the plant's outputs at the sample's end -> ``b.outs``, ``b.cond`` (the oracle's estimate is the truth).
    """
    ts = m.drive[D_TS]
    x = s.x
    if m.flux_source == FLUX_ESTIMATED and m.estimator != EST_ORACLE:
        pa, pb, w = s.xh[E_PA], s.xh[E_PB], s.xh[E_W]
    else:
        pa, pb, w = x[X_PA], x[X_PB], x[X_W]
    t_ref = drive_kernel(s.z[0], s.z[1], pa, pb, w, t_cmd, m.drive, s.drive, b.u)
    substeps = plant_advance_kernel(t, x, b.u, ts, m.plant, rail, s.work, b.scratch)
    za, zb = current_sensor_kernel(x[X_IA], x[X_IB], noise_a, noise_b, sensors.offsets[0], sensors.offsets[1],
                                   sensors.quant)
    s.z[0] = za
    s.z[1] = zb
    recovered = 0.0
    nis = 0.0
    if m.estimator == EST_EKF:
        recovered = float(ekf_step_work_kernel(s.xh, s.ph, b.u[0], b.u[1], za, zb, m.est_motor, m.est_q, m.est_r,
                                               ts, m.disc, b.diag, b.ekf))
        nis = b.diag[DIAG_NIS]
    elif m.estimator == EST_UKF:
        recovered = float(ukf_step_work_kernel(s.xh, s.ph, b.u[0], b.u[1], za, zb, m.est_motor, m.est_q, m.est_r,
                                               ts, m.disc, m.ukf[U_ALPHA], m.ukf[U_BETA], m.ukf[U_KAPPA], False,
                                               b.diag, b.ukf))
        nis = b.diag[DIAG_NIS]
    plant_outputs_kernel(t + ts, x, m.plant, rail, b.cond, b.outs)
    if m.estimator == EST_ORACLE:
        for j in range(E_TL):
            s.xh[j] = x[j]
        s.xh[E_TL] = b.outs[O_TL]
    return t_ref, substeps, recovered, nis


__all__ = ["AxleState", "SampleBuffers", "SampleModel", "Sensors", "drive_sample_kernel", "new_buffers"]
