"""Compiled simulation loops (plant + drive, one call per control step) and a small Python front end.

The loops advance the plant over whole drive samples with the voltage held, so a caller makes one
compiled call per control step, not per substep. Every user (the experiments, the Gymnasium env, the
vector env, the benchmarks) drives the same kernels.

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

from railgym.physics.drive import TorqueDriveParams, drive_kernel, new_drive_state
from railgym.physics.plant import (
    O_F,
    O_SLIP,
    O_TE,
    O_TL,
    O_XI,
    OUTPUT_SIZE,
    P_NI,
    P_R,
    STATE_NAMES,
    STATE_SIZE,
    X_IA,
    X_IB,
    X_PA,
    X_PB,
    X_W,
    PlantParams,
    new_scratch,
    plant_advance_kernel,
    plant_outputs_kernel,
)
from railgym.physics.rail import RailSchedule
from railgym.physics.supply import S_TS, SupplyParams, supply_voltage_kernel

LOG_COLUMNS = ("t",) + STATE_NAMES + ("u_sa", "u_sb", "f_a", "creepage", "slip_speed", "t_e", "t_l",
                                      "t_ref", "mu_0", "f_a_mean", "t_l_mean")
L_T, L_X = 0, 1
(L_UA, L_UB, L_F, L_XI, L_SLIP, L_TE, L_TL, L_TREF, L_MU0, L_FMEAN,
 L_TLMEAN) = range(1 + STATE_SIZE, 1 + STATE_SIZE + 11)
LOG_SIZE = len(LOG_COLUMNS)


@nb.njit(cache=True)
def _log_row(log, row, t, x, u, t_ref, f_mean, p, r_starts, r_table, r_trans, r_axis, scratch, outs):
    """Write one log row; ``f_mean`` [N] is the sample-average adhesion force (work integral / T_s)."""
    cond = scratch[5]
    plant_outputs_kernel(t, x, p, r_starts, r_table, r_trans, r_axis, cond, outs)
    log[row, L_T] = t
    for i in range(STATE_SIZE):
        log[row, L_X + i] = x[i]
    log[row, L_UA] = u[0]
    log[row, L_UB] = u[1]
    log[row, L_F] = outs[O_F]
    log[row, L_XI] = outs[O_XI]
    log[row, L_SLIP] = outs[O_SLIP]
    log[row, L_TE] = outs[O_TE]
    log[row, L_TL] = outs[O_TL]
    log[row, L_TREF] = t_ref
    log[row, L_MU0] = cond[0]
    log[row, L_FMEAN] = f_mean
    log[row, L_TLMEAN] = 2.0 * p[P_R] * f_mean / p[P_NI]  # (18)


@nb.njit(cache=True)
def run_supply_kernel(t0, x, n_samples, s, p, r_starts, r_table, r_trans, r_axis, work, log):
    """``n_samples`` supply samples from ``t0``; logs a row per sample when ``log`` has rows."""
    scratch = np.zeros((6, STATE_SIZE))
    outs = np.zeros(OUTPUT_SIZE)
    u = np.zeros(2)
    ts = s[S_TS]
    do_log = log.shape[0] >= n_samples
    substeps = 0
    for k in range(n_samples):
        t = t0 + k * ts
        supply_voltage_kernel(t, s, u)
        w0 = work[0]
        substeps += plant_advance_kernel(t, x, u[0], u[1], ts, p, r_starts, r_table, r_trans, r_axis,
                                         work, scratch)
        if do_log:
            _log_row(log, k, t + ts, x, u, 0.0, (work[0] - w0) / ts, p, r_starts, r_table, r_trans, r_axis,
                     scratch, outs)
    return substeps


@nb.njit(cache=True)
def run_torque_drive_kernel(t0, x, dstate, t_cmd, d, p, r_starts, r_table, r_trans, r_axis, work, log):
    """One drive sample per entry of ``t_cmd`` (torque commands [N m]), true flux as the flux source."""
    scratch = np.zeros((6, STATE_SIZE))
    outs = np.zeros(OUTPUT_SIZE)
    u = np.zeros(2)
    ts = d[16]  # D_TS
    n_samples = t_cmd.shape[0]
    do_log = log.shape[0] >= n_samples
    substeps = 0
    for k in range(n_samples):
        t = t0 + k * ts
        t_ref = drive_kernel(x[X_IA], x[X_IB], x[X_PA], x[X_PB], x[X_W], t_cmd[k], d, dstate, u)
        w0 = work[0]
        substeps += plant_advance_kernel(t, x, u[0], u[1], ts, p, r_starts, r_table, r_trans, r_axis,
                                         work, scratch)
        if do_log:
            _log_row(log, k, t + ts, x, u, t_ref, (work[0] - w0) / ts, p, r_starts, r_table, r_trans, r_axis,
                     scratch, outs)
    return substeps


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
        self._r = self.schedule.packed()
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

    def _rail_args(self):
        starts, table = self._r
        return starts, table, self.schedule.transition, self.schedule.axis_code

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
        self.substeps += run_torque_drive_kernel(self.t, self.x, self.dstate, cmd, self._d, self._p,
                                                 *self._rail_args(), self.work, log)
        self.t += cmd.size * ts
        return self._as_dict(log)

    def run_supply(self, duration: float) -> dict[str, np.ndarray]:
        """Run the sinusoidal supply for ``duration`` seconds."""
        if self.supply is None:
            raise ValueError("Simulator.run_supply needs a supply (SupplyParams)")
        n = self._samples(duration, self.supply.sample_period)
        log = np.empty((n, LOG_SIZE))
        self.substeps += run_supply_kernel(self.t, self.x, n, self._s, self._p, *self._rail_args(),
                                           self.work, log)
        self.t += n * self.supply.sample_period
        return self._as_dict(log)

    @staticmethod
    def _as_dict(log: np.ndarray) -> dict[str, np.ndarray]:
        return {name: log[:, i].copy() for i, name in enumerate(LOG_COLUMNS)}


__all__ = ["Simulator", "LOG_COLUMNS", "run_supply_kernel", "run_torque_drive_kernel", "new_scratch"]
