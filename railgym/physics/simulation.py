"""Compiled simulation loops (plant + drive or supply) and a small Python front end, :class:`Simulator`.

The loops advance the plant over whole drive samples with the voltage held, so a caller makes one
compiled call per run (or per control step), not per substep. The torque-drive loop is the outer loop of
:func:`railgym.physics.sample.drive_sample_kernel`, the drive sample that the env pipeline and the
experiments share; here the drive takes the plant's true flux, speed and currents.

Trajectory columns (``LOG_COLUMNS``), one row at the end of each drive sample:

| column | unit | meaning |
|---|---|---|
| t | s | time at the end of the sample |
| i_sa, i_sb | A | stator currents |
| psi_ra, psi_rb | Wb | rotor fluxes |
| omega_m | rad/s | motor speed |
| v | m/s | vehicle speed |
| s | m | position |
| u_sa, u_sb | V | the voltage held over the sample |
| f_a | N | adhesion force per wheel |
| creepage | - | regularised creepage, eq. (23) |
| slip_speed | m/s | omega_w r - V |
| t_e | N m | air-gap torque |
| t_l | N m | load torque at the motor shaft, eq. (18) |
| t_ref | N m | the drive's torque reference after its limits (supply runs: 0) |
| mu_0 | - | the rail's mu_0 at the end of the sample |
| f_a_mean | N | adhesion force per wheel averaged over the sample (the integrator's work integral / T_s) |
| t_l_mean | N m | load torque averaged over the sample, ``2 r f_a_mean / n_i`` |

``f_a`` and ``t_l`` are instantaneous values at the sample's end; within a sample the contact force
ripples (the voltage is held, the currents and the creepage are not), so an estimator that holds T_L
constant over a sample is to be scored against ``t_l_mean`` / ``f_a_mean``.
"""

from __future__ import annotations

import numba as nb
import numpy as np

from railgym.physics.contact import C_MU0
from railgym.physics.drive import D_TS, TorqueDriveParams, new_drive_state
from railgym.physics.motor import MOTOR_BLOCK_SIZE
from railgym.physics.plant import (
    O_F,
    O_SLIP,
    O_TE,
    O_TL,
    O_XI,
    P_NI,
    P_R,
    STATE_NAMES,
    STATE_SIZE,
    W_IMPULSE,
    X_IA,
    X_IB,
    X_W,
    PlantParams,
    plant_advance_kernel,
    plant_outputs_kernel,
    rail_tables,
)
from railgym.physics.rail import RailSchedule
from railgym.physics.sample import (
    EST_ORACLE,
    FLUX_TRUE,
    AxleState,
    SampleModel,
    Sensors,
    drive_sample_kernel,
    new_buffers,
)
from railgym.physics.supply import S_TS, SupplyParams, supply_voltage_kernel

LOG_COLUMNS = ("t",) + STATE_NAMES + ("u_sa", "u_sb", "f_a", "creepage", "slip_speed", "t_e", "t_l",
                                      "t_ref", "mu_0", "f_a_mean", "t_l_mean")
L_T, L_X = 0, 1
(L_UA, L_UB, L_F, L_XI, L_SLIP, L_TE, L_TL, L_TREF, L_MU0, L_FMEAN,
 L_TLMEAN) = range(1 + STATE_SIZE, len(LOG_COLUMNS))
LOG_SIZE = len(LOG_COLUMNS)


@nb.njit(cache=True)
def log_sample_kernel(log, row, t, x, b, t_ref, f_mean, p):
    """Write one log row at time ``t`` from state ``x`` and the sample's buffers ``b`` (held voltage, plant
    outputs and rail condition at ``t``); ``f_mean`` [N] is the sample-average adhesion force."""
    log[row, L_T] = t
    for i in range(STATE_SIZE):
        log[row, L_X + i] = x[i]
    log[row, L_UA] = b.u[0]
    log[row, L_UB] = b.u[1]
    log[row, L_F] = b.outs[O_F]
    log[row, L_XI] = b.outs[O_XI]
    log[row, L_SLIP] = b.outs[O_SLIP]
    log[row, L_TE] = b.outs[O_TE]
    log[row, L_TL] = b.outs[O_TL]
    log[row, L_TREF] = t_ref
    log[row, L_MU0] = b.cond[C_MU0]
    log[row, L_FMEAN] = f_mean
    log[row, L_TLMEAN] = 2.0 * p[P_R] * f_mean / p[P_NI]  # (18)


@nb.njit(cache=True)
def run_supply_kernel(t0, x, n_samples, supply, p, rail, work, log):
    """``n_samples`` supply samples from ``t0``; logs a row per sample when ``log`` has rows."""
    b = new_buffers()
    ts = supply[S_TS]
    do_log = log.shape[0] >= n_samples
    substeps = 0
    for k in range(n_samples):
        t = t0 + k * ts
        supply_voltage_kernel(t, supply, b.u)
        w0 = work[W_IMPULSE]
        substeps += plant_advance_kernel(t, x, b.u, ts, p, rail, work, b.scratch)
        if do_log:
            plant_outputs_kernel(t + ts, x, p, rail, b.cond, b.outs)
            log_sample_kernel(log, k, t + ts, x, b, 0.0, (work[W_IMPULSE] - w0) / ts, p)
    return substeps


@nb.njit(cache=True)
def run_torque_drive_kernel(t0, t_cmd, s, m, rail, log):
    """One drive sample per entry of ``t_cmd`` (torque commands [N m]) from ``t0`` with the true flux as the
    flux source and noiseless current sensors (``s``: the :class:`~railgym.physics.sample.AxleState`, ``m``
    its :class:`~railgym.physics.sample.SampleModel`); logs a row per sample when ``log`` has rows."""
    b = new_buffers()
    sensors = Sensors(np.zeros(2), 0.0)
    s.z[0] = s.x[X_IA]  # the drive regulates on the true currents
    s.z[1] = s.x[X_IB]
    ts = m.drive[D_TS]
    n_samples = t_cmd.shape[0]
    do_log = log.shape[0] >= n_samples
    substeps = 0
    for k in range(n_samples):
        t = t0 + k * ts
        w0 = s.work[W_IMPULSE]
        t_ref, n_sub, _, _ = drive_sample_kernel(t, t_cmd[k], 0.0, 0.0, s, m, rail, sensors, b)
        substeps += n_sub
        if do_log:
            log_sample_kernel(log, k, t + ts, s.x, b, t_ref, (s.work[W_IMPULSE] - w0) / ts, m.plant)
    return substeps


def true_flux_model(plant: np.ndarray, drive: np.ndarray) -> SampleModel:
    """The :class:`~railgym.physics.sample.SampleModel` of a drive on the true flux without an estimator."""
    return SampleModel(plant, drive, np.zeros(MOTOR_BLOCK_SIZE), np.zeros((6, 6)), np.zeros((2, 2)), np.zeros(3),
                       EST_ORACLE, 0, FLUX_TRUE)


class Simulator:
    """Plant + (torque drive or sinusoidal supply) with the true flux as the drive's flux source.

    >>> from railgym.presets import get_preset
    >>> pre = get_preset("traction")
    >>> sim = Simulator(pre.plant, pre.schedule, drive=pre.drive)
    >>> traj = sim.run_torque(2000.0, duration=0.5)
    >>> traj["f_a"][-1] > 0
    True
    """

    def __init__(self, plant: PlantParams, schedule: RailSchedule | None = None,
                 drive: TorqueDriveParams | None = None, supply: SupplyParams | None = None):
        self.plant = plant
        self.schedule = schedule or RailSchedule.constant("dry")
        self.drive = drive
        self.supply = supply
        self._p = plant.pack()
        self._d = drive.pack() if drive is not None else None
        self._s = supply.pack() if supply is not None else None
        self._rail = rail_tables(self.schedule)
        self._model = true_flux_model(self._p, self._d) if drive is not None else None
        self.reset()

    def reset(self, x0=None, t0: float = 0.0) -> None:
        """Start at ``x0`` (default: the plant's initial state, magnetised to the drive's flux reference at
        that speed, field-weakened above base speed; unmagnetised without a drive) and time ``t0``."""
        flux = 0.0
        if self.drive is not None:
            flux = self.drive.flux_reference(self.plant.initial_state()[X_W])
        x = self.plant.initial_state(flux=flux) if x0 is None else np.array(x0, dtype=float)
        if x.shape != (STATE_SIZE,):
            raise ValueError(f"Simulator.reset: x0 must have shape ({STATE_SIZE},), got {x.shape}")
        if not np.all(np.isfinite(x)):
            raise ValueError(f"Simulator.reset: x0 must be finite, got {x}")
        if not np.isfinite(float(t0)):
            raise ValueError(f"Simulator.reset: t0 must be finite, got {t0}")
        self.x = x
        self.t = float(t0)
        self.dstate = new_drive_state()
        self.work = np.zeros(2)
        self.substeps = 0

    def _samples(self, duration: float, period: float) -> int:
        if not np.isfinite(duration):
            raise ValueError(f"duration = {duration} must be a positive whole number of samples of {period} s")
        n = round(duration / period)
        if n < 1 or abs(n * period - duration) > 1e-9 * max(duration, 1.0):
            raise ValueError(f"duration = {duration} must be a positive whole number of samples of {period} s")
        return int(n)

    def run_torque(self, t_cmd, duration: float | None = None) -> dict[str, np.ndarray]:
        """Run the torque drive; ``t_cmd`` is a constant [N m] (with ``duration``) or one per sample."""
        if self.drive is None:
            raise ValueError("Simulator.run_torque needs a drive (TorqueDriveParams)")
        ts = self.drive.sample_period
        if np.ndim(t_cmd) == 0:
            if duration is None:
                raise ValueError("Simulator.run_torque: give duration with a constant torque command")
            cmd = np.full(self._samples(duration, ts), float(t_cmd))
        else:
            cmd = np.asarray(t_cmd, dtype=float)
        if not np.all(np.isfinite(cmd)):
            raise ValueError("Simulator.run_torque: t_cmd must be finite")
        log = np.empty((cmd.size, LOG_SIZE))
        state = AxleState(self.x, self.dstate, np.zeros(6), np.zeros((6, 6)), np.zeros(2), self.work)
        self.substeps += run_torque_drive_kernel(self.t, cmd, state, self._model, self._rail, log)
        self.t += cmd.size * ts
        return self._as_dict(log)

    def run_supply(self, duration: float) -> dict[str, np.ndarray]:
        """Run the sinusoidal supply for ``duration`` seconds."""
        if self.supply is None:
            raise ValueError("Simulator.run_supply needs a supply (SupplyParams)")
        n = self._samples(duration, self.supply.sample_period)
        log = np.empty((n, LOG_SIZE))
        self.substeps += run_supply_kernel(self.t, self.x, n, self._s, self._p, self._rail, self.work, log)
        self.t += n * self.supply.sample_period
        return self._as_dict(log)

    @staticmethod
    def _as_dict(log: np.ndarray) -> dict[str, np.ndarray]:
        return {name: log[:, i].copy() for i, name in enumerate(LOG_COLUMNS)}


__all__ = ["Simulator", "LOG_COLUMNS", "log_sample_kernel", "run_supply_kernel", "run_torque_drive_kernel",
           "true_flux_model"]
