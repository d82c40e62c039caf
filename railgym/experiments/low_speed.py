"""Experiment B (paper Figs 13-17): sensorless low-speed operation with a speed loop on the EKF's speed.

The paper runs the motor at low speed with "the reference speed initially set to 6 rad/s, then altered to
-6 rad/s at 4 s, and finally adjusted back to 6 rad/s at 14 s" and shows the estimates against the truth.
The paper preset's constant-speed vehicle (an infinitely heavy vehicle) cannot reverse, so here the axle
runs on a **roller rig**: the vehicle is ``dynamic`` with the roller's inertia as an equivalent mass at the
wheel tread and a viscous load machine on the roller (``RollerRig``). Everything else is the paper preset:
the Table 2 motor and drivetrain, the paper's contact and dry rail, its torque drive at 1 ms, the paper's
Q and R, current-sensor noise of covariance R.

Per 1 ms sample, in one compiled loop (``low_speed_loop_kernel``), reusing railgym's kernels:

1. speed PI on the *estimated* speed ``omega_hat`` (from the previous sample's EKF update) -> torque command;
2. the drive sample shared with the env and the Simulator (``railgym.physics.sample.drive_sample_kernel``):
   the RFOC drive with the EKF as its flux source (estimated flux vector and speed) and the measured
   currents -> the voltage held over the sample -> the plant over the sample (RK4 substeps, stiff creep
   handled there) -> the current sensors at the sample's end (pre-drawn seeded noise) -> the EKF with the
   held voltage and the measured currents;
3. the plant's log row (``railgym.physics.simulation`` columns, incl. the sample-average load torque).

Nothing here reimplements physics: the only new code is the speed PI and the bookkeeping.

Speed PI: ``T* = K_p e + I``, ``I += K_i T_s e`` with ``e = omega_ref - omega_hat``; the command is clamped
to the drive's torque limit and the integrator only integrates while the command is inside the limit (or
the error drives it back inside). Gains by pole placement on the rig's total inertia ``J_tot`` (motor
side): ``K_p = 2 zeta omega_n J_tot``, ``K_i = omega_n^2 J_tot`` (``omega_n`` = ``speed_bandwidth``).
Default ``omega_n = 10 rad/s``, ``zeta = 1``: of a scan over 5-40 rad/s (zeta 0.8-1.5) it settled fastest
after the reversals (estimate error below 0.2 rad/s after 0.32 s, tracking error after 0.40 s; 20 rad/s:
0.51 / 0.54 s, 40 rad/s: 0.66 s). A faster loop works against the estimator: the paper's Q lets T_L move
by about 0.014 N m per sample (sd), so the T_L estimate lags the roller's inertial reaction by tens of ms
and the speed estimate errs meanwhile; a slower loop (5 rad/s) tracks more slowly (0.71 s).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import NamedTuple

import numba as nb
import numpy as np

from railgym.estimation import PAPER_Q, PAPER_R, draw_current_noise
from railgym.estimation.model import N_X, disc_code
from railgym.physics.drive import D_TS, new_drive_state
from railgym.physics.plant import W_IMPULSE, PlantParams, rail_tables
from railgym.physics.rail import RailSchedule
from railgym.physics.sample import (
    EST_EKF,
    FLUX_ESTIMATED,
    AxleState,
    SampleModel,
    Sensors,
    drive_sample_kernel,
    new_buffers,
)
from railgym.physics.simulation import LOG_COLUMNS, LOG_SIZE, log_sample_kernel
from railgym.physics.vehicle import VehicleParams
from railgym.presets import Preset, get_preset

# Columns of the estimator log of the loop: the estimate, the diagonal of P, the speed reference, the
# speed loop's torque command, the EKF's recovery flag.
EST_COLUMNS = ("i_sa_hat", "i_sb_hat", "psi_ra_hat", "psi_rb_hat", "omega_m_hat", "T_L_hat",
               "p_i_sa", "p_i_sb", "p_psi_ra", "p_psi_rb", "p_omega_m", "p_T_L",
               "z_a", "z_b", "omega_ref", "t_cmd", "recovered")
EST_SIZE = len(EST_COLUMNS)
_E_P, _E_Z, _E_REF, _E_CMD, _E_REC = (EST_COLUMNS.index(c) for c in ("p_i_sa", "z_a", "omega_ref", "t_cmd",
                                                                     "recovered"))
_OMEGA_HAT = EST_COLUMNS.index("omega_m_hat")


class SpeedPI(NamedTuple):
    """The speed loop: gains ``kp`` [N m s/rad], ``ki`` [N m/rad], the torque limit ``t_max`` [N m] and its
    integrator ``integral`` (1,) [N m], carried in place between calls."""

    kp: float
    ki: float
    t_max: float
    integral: np.ndarray


@dataclass(frozen=True, kw_only=True)
class RollerRig:
    """The roller rig of experiment B.

    | field | unit | meaning |
    |---|---|---|
    | mass | kg | equivalent mass of the roller(s) at the wheel tread, per driven axle |
    | load_damping | N s/m | viscous load of the roller's load machine (force on the roller, both wheels) |

    The defaults (500 kg, 1620 N s/m) are chosen so that (i) the speed loop reverses 6 -> -6 rad/s in well
    under a second within the drive's 100 N m torque limit: referred to the motor shaft the roller adds
    ``M r^2 / n_i^2`` = 1.03 kg m^2 to the drivetrain's 0.07 (J_tot = 1.10 kg m^2, about 0.13 s for a 12 rad/s
    reversal at the torque limit), and (ii) the load torque is visible in steady state: the viscous load is
    ``B V r / n_i`` = 20 N m at the motor shaft at 6 rad/s (0.27 m/s at the tread), changing sign with the
    speed. A real rig's rollers are heavier (a 1 m, 1 t roller is about 500 kg at its tread); a light one
    keeps the reversal inside the paper's 10 s window with the paper preset's small motor.
    """

    mass: float = 500.0
    load_damping: float = 1620.0

    def vehicle(self, speed: float = 0.0) -> VehicleParams:
        return VehicleParams(mode="dynamic", speed=speed, mass=self.mass, davis_b=self.load_damping)

    def j_total(self, plant: PlantParams) -> float:
        """Total inertia of motor + drivetrain + roller at the motor shaft [kg m^2]."""
        d = plant.drivetrain
        return d.j_eqv + self.mass * d.r**2 / d.n_i**2


@nb.njit(cache=True, inline="always")
def speed_pi_kernel(pi, e, ts):
    """The speed PI's torque command for error ``e`` [rad/s], clamped to the torque limit, with conditional
    integration (the integrator only moves while the command is inside the limit or ``e`` drives it back)."""
    t_cmd = pi.kp * e + pi.integral[0]
    if t_cmd > pi.t_max:
        t_cmd = pi.t_max
        if e < 0.0:
            pi.integral[0] += pi.ki * ts * e
    elif t_cmd < -pi.t_max:
        t_cmd = -pi.t_max
        if e > 0.0:
            pi.integral[0] += pi.ki * ts * e
    else:
        pi.integral[0] += pi.ki * ts * e
    return t_cmd


@nb.njit(cache=True)
def low_speed_loop_kernel(t0, omega_ref, noise, s, m, rail, pi, log, est_log):
    """Closed loop: speed PI on the EKF's speed -> the drive sample (RFOC on the EKF's flux, plant, sensors,
    EKF: ``railgym.physics.sample.drive_sample_kernel``) -> logs.

    One sample per entry of ``omega_ref`` (n,) [rad/s]; ``noise`` (n, 2) [A] is the sensor noise already
    scaled to R; ``s`` the :class:`~railgym.physics.sample.AxleState` and ``pi`` the :class:`SpeedPI`, both
    carried in place between calls. Writes ``log`` (n, LOG_SIZE) (``simulation.LOG_COLUMNS``) and ``est_log``
    (n, EST_SIZE) (``EST_COLUMNS``). Returns (EKF recoveries, plant RK4 substeps).
    """
    b = new_buffers()
    sensors = Sensors(np.zeros(2), 0.0)
    ts = m.drive[D_TS]
    rec = 0.0
    substeps = 0
    for k in range(omega_ref.shape[0]):
        t = t0 + k * ts
        t_cmd = speed_pi_kernel(pi, omega_ref[k] - s.xh[_OMEGA_HAT], ts)
        w0 = s.work[W_IMPULSE]
        t_ref, n_sub, r, _ = drive_sample_kernel(t, t_cmd, noise[k, 0], noise[k, 1], s, m, rail, sensors, b)
        substeps += n_sub
        rec += r
        log_sample_kernel(log, k, t + ts, s.x, b, t_ref, (s.work[W_IMPULSE] - w0) / ts, m.plant)
        for i in range(N_X):
            est_log[k, i] = s.xh[i]
            est_log[k, _E_P + i] = s.ph[i, i]
        est_log[k, _E_Z] = s.z[0]
        est_log[k, _E_Z + 1] = s.z[1]
        est_log[k, _E_REF] = omega_ref[k]
        est_log[k, _E_CMD] = t_cmd
        est_log[k, _E_REC] = r
    return rec, substeps


def speed_reference(duration: float, ts: float, steps=((0.0, 6.0), (4.0, -6.0), (14.0, 6.0))) -> np.ndarray:
    """Piecewise-constant speed reference [rad/s], one value per sample (the value at the sample's start)."""
    n = int(round(duration / ts))
    t = np.arange(n) * ts
    ref = np.full(n, float(steps[0][1]))
    for t_on, value in steps:
        ref[t >= t_on - 1e-12] = float(value)
    return ref


def run_low_speed(preset: Preset | None = None, *, duration: float = 20.0,
                  steps=((0.0, 6.0), (4.0, -6.0), (14.0, 6.0)), rig: RollerRig | None = None,
                  speed_bandwidth: float = 10.0, damping: float = 1.0, seed: int = 2, Q=None, R=None,
                  discretisation: str = "rk4", estimator_motor=None, estimator_j_eqv: float | None = None,
                  p0_diag=(1e-2, 1e-2, 1e-4, 1e-4, 1.0, 10.0)) -> dict:
    """Run experiment B; returns ``{"plant": {column: array}, "est": {column: array}, "recoveries": int,
    "substeps": int, "x0_est", "P0_est", "rig": RollerRig, "gains": (K_p, K_i), "wall_s": float, ...}``.

    The axle starts at standstill with the rotor magnetised to the drive's flux reference (a sensorless
    drive is magnetised at standstill before it runs), the EKF at that known state with ``P0 = diag(p0_diag)``
    (the paper preset's estimator prior).
    """
    import time

    pre = preset or get_preset("paper")
    rig = rig or RollerRig()
    plant = dataclasses.replace(pre.plant, vehicle=rig.vehicle(0.0))
    drive = pre.drive
    ts = drive.sample_period
    sched = RailSchedule.constant("dry")
    ref = speed_reference(duration, ts, steps)
    n = ref.size
    q = PAPER_Q if Q is None else np.asarray(Q, dtype=float)
    r = PAPER_R if R is None else np.asarray(R, dtype=float)
    noise = np.ascontiguousarray(draw_current_noise(np.random.default_rng(seed), n, r))
    x = plant.initial_state(speed=0.0, flux=drive.flux_reference(0.0))
    dstate = new_drive_state()
    x0_est = np.r_[x[:5], 0.0]
    p0_est = np.diag(np.asarray(p0_diag, dtype=float))
    xh, P = x0_est.copy(), p0_est.copy()
    z = x[:2].copy()
    j_tot = rig.j_total(plant)
    wn = float(speed_bandwidth)
    kp, ki = 2.0 * damping * wn * j_tot, wn * wn * j_tot
    motor = estimator_motor or plant.motor
    m_est = motor.pack(plant.drivetrain.j_eqv if estimator_j_eqv is None else estimator_j_eqv,
                       plant.drivetrain.c_v)
    log = np.empty((n, LOG_SIZE))
    est_log = np.empty((n, EST_SIZE))
    state = AxleState(x, dstate, xh, P, z, np.zeros(2))
    model = SampleModel(plant.pack(), drive.pack(), m_est, np.ascontiguousarray(q), np.ascontiguousarray(r),
                        np.zeros(3), EST_EKF, disc_code(discretisation), FLUX_ESTIMATED)
    t0 = time.perf_counter()
    rec, substeps = low_speed_loop_kernel(0.0, ref, noise, state, model, rail_tables(sched),
                                          SpeedPI(kp, ki, drive.torque_limit, np.zeros(1)), log, est_log)
    wall = time.perf_counter() - t0
    return {"plant": {c: log[:, i].copy() for i, c in enumerate(LOG_COLUMNS)},
            "est": {c: est_log[:, i].copy() for i, c in enumerate(EST_COLUMNS)},
            "recoveries": int(rec), "substeps": int(substeps), "x0_est": x0_est, "P0_est": p0_est, "rig": rig,
            "gains": (kp, ki), "wall_s": wall, "j_total": j_tot,
            "plant_params": plant, "torque_limit": drive.torque_limit, "ts": ts}


__all__ = ["RollerRig", "SpeedPI", "low_speed_loop_kernel", "run_low_speed", "speed_reference", "EST_COLUMNS"]
