"""The paper's estimator experiments A-D (Results section, Figs 3-30, Table 3) on the ``paper`` preset.

``python evaluate.py estimators [--out DIR]`` calls ``run(out)`` and prints ``report(summary)``.

Common to all: the ``paper`` preset (Table 2 motor and drivetrain, the paper's contact, 400 V / 50 Hz
supply, 1 ms sampling), current sensors with seeded Gaussian noise of the paper's R, the filters with the
paper's Q and R, RK4 prediction over each sample with the voltage held (``"rk4"``, the default), started
from ``DEFAULT_X0`` (all zero: nothing known) and ``DEFAULT_P0``. T_L and F_a are scored against the
sample-average truth (``estimator_metrics``).

* **A** (Figs 3-12). EKF over the 35 s mu_0 schedule (dry / wet / low / very low, changes at 10, 20, 30 s)
  with the sinusoidal supply, ``Simulator.run_supply``. The constant-speed vehicle runs at 4.5 m/s (the
  50 Hz supply's speed, see ``railgym.presets``); Fig. 3's curves are drawn at the paper's 15 m/s and at
  4.5 m/s with the run's operating points. Also: the paper's forward-Euler discretisation on the same
  inputs (its bias), and **a torque-step run** added here: on the paper preset the motor cannot reach any
  adhesion peak, so T_L stays at the motor's operating point (42.6-42.7 N m in all four conditions) and
  the supply run shows no load tracking. The paper mentions "a sudden change in the torque command", so
  the second run drives the same plant through the preset's RFOC torque drive (true flux as the flux
  source, the estimator open loop as in the supply run) with torque-command steps 30 -> 80 -> -40 -> 30 N m
  at 2 s intervals, and the EKF filters its voltages and currents.
* **B** (Figs 13-17). Sensorless low speed, 6 -> -6 rad/s at 4 s -> 6 rad/s at 14 s, 20 s: a speed PI on
  the EKF's speed through the RFOC drive with the EKF as its flux source, one compiled loop per sample, on
  a roller rig (dynamic vehicle of 500 kg equivalent roller mass and a viscous load of 20 N m at 6 rad/s),
  since the constant-speed vehicle cannot reverse: ``railgym.experiments.low_speed`` says why this mass.
  The EKF starts at the known magnetised standstill state; the speed error's settling after each
  reversal is the acceptance figure, and the tracking error's too (an extra check).
* **C** (Figs 18-30, Table 3). EKF and UKF on A's inputs: trajectories, errors, running RMSE, an RMSE
  table per state, the run times of both (one compiled call over the whole run, best of ``repeats``) and of
  filterpy 2.0.0's EKF and UKF on the same inputs (``_filterpy_ref``).
* **D** (robustness). The estimator's R_r, R_s and J_eqv each off by +-20 % (the plant unchanged), on A's
  inputs, and also offline on B's recorded voltages and currents: at constant speed (A) the inertia never
  acts, so J_eqv errors only show where the speed changes (open loop: the mismatched estimate does not
  feed back into the drive there). On A's inputs the filters start warm (``experiment_d``).

Also: **the PCRLB comparison** (``estimator_bounds``: RMSE over Monte Carlo runs against the posterior
Cramér-Rao bound on A, on the filters' own model and on the real plant, and on B's loop) and **the
divergence sweep** (``estimator_sweep``: 390 runs, R_r and R_s of the model -30..+30 %, cold and warm,
EKF / UKF / UKF with redrawn sigma points, all with the health monitor; the EKF also without it).

Output in ``out``: the figures of ``estimator_figures.FIGURES`` (PNG), CSV trajectories
(``A_C_supply_run.csv``: inputs, truth, EKF / UKF / Euler-EKF estimates; ``A_torque_steps.csv``;
``B_low_speed.csv``; ``C_running_rmse.csv``, every 10 ms; ``D_robustness.csv``, one row per case) and
``summary.json``: per experiment ("A" ... "D") and estimator ("ekf", "ukf"; D nests its cases) and state
(``estimator_metrics.STATES``) "rmse", "rmse_converged", "convergence_time_s" and the rest of
``estimator_metrics.state_metrics``; each estimator's "runtime_s"; C's "filterpy_ekf" / "filterpy_ukf"
run times; "bounds" (per case and filter the RMSE / sqrt(PCRLB) ratios); "sweep" (totals; per-run records
are in the figure); the "acceptance" block (``estimator_report.acceptance``).

Wall time on a 2-vCPU x86_64 VM shared with other jobs, kernels cached: about 4 min (A + C 40 s, most of
it filterpy's UKF; B 11 s, the stiff low-speed creep needs about 200 RK4 substeps per sample; D 19 s; the
PCRLB comparison 85 s, mostly B's four closed-loop runs; the sweep 36 s; figures 37 s). A cold numba cache
adds about a minute.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from railgym.estimation import DEFAULT_P0, DEFAULT_X0, EKF, PAPER_Q, PAPER_R, UKF, CurrentSensor
from railgym.experiments import _filterpy_ref
from railgym.experiments.estimator_bounds import run_bounds, strip_curves
from railgym.experiments.estimator_metrics import (
    STATES,
    estimate_matrix,
    running_rmse,
    settling_time,
    state_metrics,
    truth_matrix,
)
from railgym.experiments.estimator_report import B_SPEED_LIMIT, acceptance, report, sweep_acceptance
from railgym.experiments.estimator_sweep import run_sweep
from railgym.experiments.low_speed import RollerRig, run_low_speed
from railgym.physics.rail import RailSchedule
from railgym.physics.simulation import Simulator
from railgym.presets import get_preset

NOISE_SEED_A, NOISE_SEED_STEPS, NOISE_SEED_B = 20240611, 3, 2
CONDITION_ORDER = ("dry", "wet", "low", "very_low")
D_CASES = (("nominal", None, 1.0), ("R_r+20%", "r_r", 1.2), ("R_r-20%", "r_r", 0.8), ("R_s+20%", "r_s", 1.2),
           ("R_s-20%", "r_s", 0.8), ("J_eqv+20%", "j_eqv", 1.2), ("J_eqv-20%", "j_eqv", 0.8))
B_TRANSIENT_S = 1.5  # B's "steady" metrics leave out the first second and this long after each reversal


@dataclass(frozen=True)
class Config:
    """Durations of the experiments; ``FULL`` is the paper's, ``QUICK`` a shortened run for the tests."""

    segment_s: float = 10.0  # length of each of the four rail segments of A (the last is half as long)
    steps_segment_s: float = 2.0  # torque-step run: command changes every this many seconds
    b_duration: float = 20.0
    b_steps: tuple = ((0.0, 6.0), (4.0, -6.0), (14.0, 6.0))
    filterpy_steps: int | None = None  # None: all of A's samples
    repeats: int = 3
    bound_runs_a: int = 20  # Monte Carlo runs of the PCRLB comparison on A (model and plant)
    bound_runs_b: int = 4  # closed-loop runs of B for the PCRLB comparison
    sweep_s: float = 8.0  # the divergence sweep: seconds of A's inputs per run
    sweep_level_s: float = 2.0  # the mismatch-limited level: RMS error of the warm run over its last seconds
    sweep_full: bool = True  # all 390 runs (False: a 24-run subset)

    @property
    def a_duration(self) -> float:
        return 3.5 * self.segment_s


FULL = Config()
QUICK = Config(segment_s=2.0, steps_segment_s=1.0, b_duration=4.0, b_steps=((0.0, 6.0), (2.0, -6.0)),
               filterpy_steps=500, repeats=1, bound_runs_a=4, bound_runs_b=1, sweep_s=3.0, sweep_level_s=1.0,
               sweep_full=False)


def a_schedule(cfg: Config) -> RailSchedule:
    if cfg.segment_s == 10.0:
        return RailSchedule.paper()
    return RailSchedule.from_segments([(k * cfg.segment_s, n) for k, n in enumerate(CONDITION_ORDER)])


def _inputs(traj: dict, seed: int):
    u = np.ascontiguousarray(np.c_[traj["u_sa"], traj["u_sb"]])
    z = CurrentSensor(R=PAPER_R).measure(np.c_[traj["i_sa"], traj["i_sb"]], np.random.default_rng(seed))
    return u, np.ascontiguousarray(z)


def timed_run(make, u, z, repeats: int):
    """(x_hat, p_diag, best wall time [s], filter): ``make()`` builds a fresh filter; one warm-up call on a
    few samples (numba's cache load), then ``repeats`` full runs from the start, the best time kept."""
    make().run(u[:10], z[:10])
    best = np.inf
    for _ in range(max(repeats, 1)):
        f = make()
        t0 = time.perf_counter()
        x_hat, p_diag = f.run(u, z, return_covariance=True)
        best = min(best, time.perf_counter() - t0)
    return x_hat, p_diag, best, f


def _estimator(cls, plant, *, case_param=None, factor=1.0, **kw):
    motor, j = plant.motor, plant.drivetrain.j_eqv
    if case_param in ("r_r", "r_s"):
        motor = dataclasses.replace(motor, **{case_param: getattr(motor, case_param) * factor})
    elif case_param == "j_eqv":
        j = j * factor
    return cls(motor, j_eqv=j, c_v=plant.drivetrain.c_v, ts=1e-3, Q=PAPER_Q, R=PAPER_R, **kw)


# ----------------------------------------------------------------------------------------------------
# A and C: the supply run.
# ----------------------------------------------------------------------------------------------------


def supply_run(pre, cfg: Config) -> dict:
    sched = a_schedule(cfg)
    t0 = time.perf_counter()
    traj = Simulator(pre.plant, sched, supply=pre.supply).run_supply(cfg.a_duration)
    u, z = _inputs(traj, NOISE_SEED_A)
    return {"traj": traj, "u": u, "z": z, "schedule": sched, "sim_s": time.perf_counter() - t0}


def segments_report(t, est_f, true_f, traj, sched: RailSchedule, duration: float) -> list[dict]:
    """Per rail segment: mean true and estimated F_a and the worst relative error over its last second."""
    out = []
    starts = [s.start for s in sched.segments] + [duration]
    for k, seg in enumerate(sched.segments):
        lo, hi = max(starts[k], 0.0), starts[k + 1]
        w = (t > hi - 1.0 + 1e-9) & (t <= hi + 1e-9)
        rel = np.abs(est_f[w] - true_f[w]) / np.abs(true_f[w])
        seg_w = (t > lo) & (t <= hi)
        out.append({"name": seg.name, "t_start_s": lo, "t_end_s": hi, "mu_0": seg.condition.mu_0,
                    "f_a_true_mean_n": float(true_f[w].mean()), "f_a_hat_mean_n": float(est_f[w].mean()),
                    "max_rel_error_last_second": float(rel.max()),
                    "creepage_mean": float(traj["creepage"][seg_w].mean())})
    return out


def experiment_a_c(pre, cfg: Config) -> dict:
    """A (EKF rk4 and Euler) and C (EKF vs UKF, filterpy) on the supply run."""
    run = supply_run(pre, cfg)
    traj, u, z, sched = run["traj"], run["u"], run["z"], run["schedule"]
    t, dtr = traj["t"], pre.plant.drivetrain
    truth = truth_matrix(traj)
    win = cfg.segment_s
    res = {"run": run, "truth": truth, "est": {}, "p_diag": {}, "metrics": {}, "runtime_s": {}, "recoveries": {},
           "window": win}
    for name, cls, disc in (("ekf", EKF, "rk4"), ("ukf", UKF, "rk4"), ("ekf_euler", EKF, "euler")):
        x_hat, p_diag, wall, f = timed_run(lambda cls=cls, disc=disc: _estimator(cls, pre.plant, discretisation=disc),
                                           u, z, cfg.repeats)
        est = estimate_matrix(x_hat, dtr)
        res["est"][name], res["p_diag"][name] = est, p_diag
        res["metrics"][name] = state_metrics(t, truth, est, t_window=win)
        res["runtime_s"][name] = wall
        res["recoveries"][name] = f.recoveries
    res["segments"] = segments_report(t, res["est"]["ekf"][:, 6], truth[:, 6], traj, sched, cfg.a_duration)
    res["segments_ukf"] = segments_report(t, res["est"]["ukf"][:, 6], truth[:, 6], traj, sched, cfg.a_duration)
    res["running_rmse"] = {k: running_rmse(res["est"][k] - truth) for k in ("ekf", "ukf")}
    conv = t > 0.5
    res["running_rmse_converged"] = {k: running_rmse((res["est"][k] - truth)[conv]) for k in ("ekf", "ukf")}
    # The end-of-sample load torque, for the record: what the sample-average scoring removes.
    keep = t > 0.5
    res["t_l_end_minus_mean"] = float(np.mean(traj["t_l"][keep] - traj["t_l_mean"][keep]))
    res["filterpy"] = filterpy_reference(pre, u, z, res["est"], cfg)
    return res


def filterpy_reference(pre, u, z, est: dict, cfg: Config) -> dict:
    version = _filterpy_ref.available()
    if version is None:
        return {"version": None, "filterpy_ekf": None, "filterpy_ukf": None}
    n = u.shape[0] if cfg.filterpy_steps is None else min(cfg.filterpy_steps, u.shape[0])
    d = pre.plant.drivetrain
    m = pre.plant.motor.pack(d.j_eqv, d.c_v)
    out = {"version": version}
    for kind in ("ekf", "ukf"):
        x_hat, wall = _filterpy_ref.run_filterpy(kind, m, u[:n], z[:n], DEFAULT_X0, DEFAULT_P0, PAPER_Q, PAPER_R, 1e-3)
        diff = np.abs(x_hat - est[kind][:n, :6]).max(axis=0)
        out[f"filterpy_{kind}"] = {"runtime_s": wall * u.shape[0] / n, "steps_timed": n,
                                   "us_per_step": wall / n * 1e6,
                                   "max_abs_diff_vs_railgym": dict(zip(STATES[:6], diff.tolist(), strict=True))}
    return out


# ----------------------------------------------------------------------------------------------------
# A: the torque-step run.
# ----------------------------------------------------------------------------------------------------

STEP_COMMANDS = (30.0, 80.0, -40.0, 30.0)


def experiment_a_steps(pre, cfg: Config) -> dict:
    n_seg = int(round(cfg.steps_segment_s / pre.drive.sample_period))
    cmd = np.repeat(np.array(STEP_COMMANDS), n_seg)
    traj = Simulator(pre.plant, RailSchedule.constant("dry"), drive=pre.drive).run_torque(cmd)
    u, z = _inputs(traj, NOISE_SEED_STEPS)
    t = traj["t"]
    x_hat, p_diag, wall, f = timed_run(lambda: _estimator(EKF, pre.plant), u, z, 1)
    truth = truth_matrix(traj)
    est = estimate_matrix(x_hat, pre.plant.drivetrain)
    err = est - truth
    steps = []
    for k in range(1, len(STEP_COMMANDS)):
        te, tn = k * cfg.steps_segment_s, (k + 1) * cfg.steps_segment_s
        jump = float(traj["t_l_mean"][k * n_seg + n_seg // 2] - traj["t_l_mean"][k * n_seg - 1])
        w = (t > te) & (t <= tn)
        steps.append({"t_s": te, "command_from_nm": STEP_COMMANDS[k - 1], "command_to_nm": STEP_COMMANDS[k],
                      "t_l_jump_nm": jump,
                      "t_l_settle_2pct_s": settling_time(t, err[:, 5], te, tn, 0.02 * abs(jump)),
                      "speed_settle_0.1_s": settling_time(t, err[:, 4], te, tn, 0.1),
                      "max_abs_speed_error": float(np.abs(err[w, 4]).max()),
                      "max_abs_t_l_error": float(np.abs(err[w, 5]).max())})
    return {"traj": traj, "truth": truth, "est": est, "p_diag": p_diag, "u": u, "z": z,
            "metrics": state_metrics(t, truth, est, t_window=cfg.steps_segment_s), "runtime_s": wall,
            "recoveries": f.recoveries, "steps": steps}


# ----------------------------------------------------------------------------------------------------
# B: low speed.
# ----------------------------------------------------------------------------------------------------


def experiment_b(pre, cfg: Config) -> dict:
    rig = RollerRig()
    r = run_low_speed(pre, duration=cfg.b_duration, steps=cfg.b_steps, rig=rig, seed=NOISE_SEED_B)
    traj, e = r["plant"], r["est"]
    t = traj["t"]
    truth = truth_matrix(traj)
    x_hat = np.column_stack([e[c] for c in ("i_sa_hat", "i_sb_hat", "psi_ra_hat", "psi_rb_hat", "omega_m_hat",
                                            "T_L_hat")])
    est = estimate_matrix(x_hat, pre.plant.drivetrain)
    u = np.ascontiguousarray(np.c_[traj["u_sa"], traj["u_sb"]])
    z = np.ascontiguousarray(np.c_[e["z_a"], e["z_b"]])
    # The EKF replayed offline on the loop's record from the same start: identical estimates (a check
    # that the loop runs the library's filter), and its run time.
    replay, _, wall, _ = timed_run(lambda: EKF.from_plant(r["plant_params"], ts=r["ts"], x0=r["x0_est"],
                                                          P0=r["P0_est"]), u, z, cfg.repeats)
    events = [s for s, _ in cfg.b_steps[1:]]
    bounds = events + [cfg.b_duration]
    steady = t > 1.0
    for te in events:
        steady &= ~((t > te) & (t <= te + B_TRANSIENT_S))
    speed_err = est[:, 4] - truth[:, 4]
    track_err = e["omega_ref"] - truth[:, 4]
    reversals = []
    for k, te in enumerate(events):
        w = (t > te) & (t <= bounds[k + 1])
        reversals.append({"t_s": te, "to_rad_s": float(cfg.b_steps[k + 1][1]),
                          "estimate_settle_s": settling_time(t, speed_err, te, bounds[k + 1], B_SPEED_LIMIT),
                          "tracking_settle_s": settling_time(t, track_err, te, bounds[k + 1], B_SPEED_LIMIT),
                          "max_abs_estimate_error": float(np.abs(speed_err[w]).max()),
                          "max_abs_tracking_error": float(np.abs(track_err[w]).max())})
    return {"traj": traj, "est_log": e, "truth": truth, "est": est, "u": u, "z": z, "x0_est": r["x0_est"],
            "P0_est": r["P0_est"], "steady": steady,
            "metrics": state_metrics(t, truth, est, t_window=events[0] if events else t[-1], steady=steady),
            "runtime_s": wall, "loop_wall_s": r["wall_s"], "recoveries": r["recoveries"],
            "replay_max_abs_diff": float(np.abs(replay - x_hat).max()), "reversals": reversals,
            "rig": {"mass_kg": rig.mass, "load_damping_n_s_per_m": rig.load_damping, "j_total_kg_m2": r["j_total"],
                    "speed_pi_kp": r["gains"][0], "speed_pi_ki": r["gains"][1],
                    "torque_limit_nm": r["torque_limit"]},
            "plant_params": r["plant_params"], "plant_substeps_per_sample": r["substeps"] / t.size,
            "window": events[0] if events else float(t[-1])}


# ----------------------------------------------------------------------------------------------------
# D: robustness.
# ----------------------------------------------------------------------------------------------------


def _diverged(m: dict) -> bool:
    w = m["omega_m"]
    return bool(m["recoveries"] > 0 or not np.isfinite(w["rmse_converged"]) or w["rmse_converged"] > w["scale"])


def experiment_d(pre, a: dict, b: dict) -> dict:
    """The seven cases, EKF and UKF, on A's inputs and on B's record.

    On A's inputs the filters start *warm*, at the plant's known initial state (unmagnetised, at the
    vehicle's speed: ``x0 = [0, 0, 0, 0, V n_i / r, 0]``), so that the figures measure the steady effect of
    the parameter error; the cold start of A (x0 = 0) is run too and reported under ``cold_start`` with a
    ``diverged`` flag (a mismatched model can lose the initial convergence from x0 = 0). On B's record they
    start where B's EKF started.
    """
    x0_a = np.r_[pre.plant.initial_state()[:5], 0.0]
    out = {"cases": [c[0] for c in D_CASES], "x0_supply_run": x0_a, "supply_run": {}, "cold_start": {},
           "low_speed_record": {}}
    t_a, t_b = a["run"]["traj"]["t"], b["traj"]["t"]
    plant_b = b["plant_params"]
    ua, za = a["run"]["u"], a["run"]["z"]
    runs = (("supply_run", pre.plant, ua, za, t_a, a["truth"], a["window"], None, {"x0": x0_a}),
            ("cold_start", pre.plant, ua, za, t_a, a["truth"], a["window"], None, {}),
            ("low_speed_record", plant_b, b["u"], b["z"], t_b, b["truth"], b["window"], b["steady"],
             {"x0": b["x0_est"], "P0": b["P0_est"]}))
    for kind, cls in (("ekf", EKF), ("ukf", UKF)):
        for case, param, factor in D_CASES:
            for key, plant, u, z, t, truth, window, steady, start in runs:
                f = _estimator(cls, plant, case_param=param, factor=factor, **start)
                est = estimate_matrix(f.run(u, z), pre.plant.drivetrain)
                m = state_metrics(t, truth, est, t_window=window, steady=steady)
                m["recoveries"] = f.recoveries
                m["diverged"] = _diverged(m)
                out[key].setdefault(kind, {})[case] = m
    return out


def experiment_sweep(pre, cfg: Config, ac: dict) -> dict:
    """The divergence sweep (``estimator_sweep``) on A's inputs with the health monitor; the same for the
    EKF alone without it, for the record. ``cfg.sweep_full`` False: EKF and UKF, R_r 0.7 / 1.0 / 1.3,
    R_s 0.7 / 1.3 (24 runs)."""
    u, z, truth = ac["run"]["u"], ac["run"]["z"], ac["truth"]
    sub = {} if cfg.sweep_full else {"filters": ("ekf", "ukf"), "r_r_factors": (0.7, 1.0, 1.3),
                                     "r_s_factors": (0.7, 1.3)}
    out = run_sweep(pre, u, z, truth, cfg.sweep_s, level_s=cfg.sweep_level_s, **sub)
    base = dict(sub, filters=("ekf",))
    out["without_health"] = run_sweep(pre, u, z, truth, cfg.sweep_s, level_s=cfg.sweep_level_s, with_health=False,
                                      **base)
    return out


# ----------------------------------------------------------------------------------------------------
# Summary, acceptance, report, run.
# ----------------------------------------------------------------------------------------------------


def _with(metrics: dict, **extra) -> dict:
    return {**metrics, **extra}


def build_summary(pre, cfg: Config, ac: dict, steps: dict, b: dict, d: dict, bounds: dict | None = None) -> dict:
    fp = ac["filterpy"]
    eu, rk = ac["metrics"]["ekf_euler"], ac["metrics"]["ekf"]
    summary = {
        "config": {"preset": pre.name, "sample_period_s": 1e-3, "vehicle_speed_mps": pre.plant.vehicle.speed,
                   "a_duration_s": cfg.a_duration, "segment_s": cfg.segment_s, "b_duration_s": cfg.b_duration,
                   "b_speed_steps": [list(s) for s in cfg.b_steps], "noise_seeds": {"A": NOISE_SEED_A,
                   "A_torque_steps": NOISE_SEED_STEPS, "B": NOISE_SEED_B}, "t_skip_s": 0.5,
                   "convergence_band": "2 % of max |truth| over the run, within the initial window up to the "
                                       "first disturbance (A: first rail change; torque steps: first step; "
                                       "B: first reversal)",
                   "truth_for_T_L_and_F_a": "sample average over each 1 ms sample (work integral)"},
        "A": {
            "ekf": _with(rk, runtime_s=ac["runtime_s"]["ekf"], recoveries=ac["recoveries"]["ekf"]),
            "ekf_euler": _with(eu, runtime_s=ac["runtime_s"]["ekf_euler"], recoveries=ac["recoveries"]["ekf_euler"]),
            "euler_bias": {"T_L_nm": eu["T_L"]["mean_error_converged"],
                           "omega_m_rad_s": eu["omega_m"]["mean_error_converged"],
                           "rk4_T_L_nm": rk["T_L"]["mean_error_converged"],
                           "rk4_omega_m_rad_s": rk["omega_m"]["mean_error_converged"]},
            "segments": ac["segments"],
            "t_l_end_of_sample_minus_sample_mean_nm": ac["t_l_end_minus_mean"],
            "simulation_s": ac["run"]["sim_s"],
            "torque_steps": {"ekf": _with(steps["metrics"], runtime_s=steps["runtime_s"],
                                          recoveries=steps["recoveries"]),
                             "commands_nm": list(STEP_COMMANDS), "step_every_s": cfg.steps_segment_s,
                             "steps": steps["steps"]},
        },
        "B": {"ekf": _with(b["metrics"], runtime_s=b["runtime_s"], recoveries=b["recoveries"]),
              "reversals": b["reversals"], "rig": b["rig"], "loop_wall_s": b["loop_wall_s"],
              "replay_max_abs_diff": b["replay_max_abs_diff"],
              "plant_substeps_per_sample": b["plant_substeps_per_sample"]},
        "C": {"ekf": _with(rk, runtime_s=ac["runtime_s"]["ekf"], recoveries=ac["recoveries"]["ekf"]),
              "ukf": _with(ac["metrics"]["ukf"], runtime_s=ac["runtime_s"]["ukf"], recoveries=ac["recoveries"]["ukf"]),
              "filterpy_version": fp["version"], "filterpy_ekf": fp["filterpy_ekf"], "filterpy_ukf": fp["filterpy_ukf"],
              "n_steps": int(ac["run"]["u"].shape[0]), "segments_ukf": ac["segments_ukf"],
              "paper_table3_matlab_s": {"ekf": 2.6, "ukf": 9.2}},
        "D": {"cases": d["cases"], "start": "warm: x0 = the plant's initial state (see cold_start for x0 = 0)",
              "x0": d["x0_supply_run"], "ekf": d["supply_run"]["ekf"], "ukf": d["supply_run"]["ukf"],
              "cold_start": d["cold_start"], "low_speed_record": d["low_speed_record"]},
    }
    if bounds is not None:
        summary["bounds"] = strip_curves(bounds)
    summary["acceptance"] = acceptance(summary)
    return summary


def run(out="out/estimators", *, quick: bool = False, figures: bool = True, csv: bool = True) -> dict:
    """Run A-D, write figures, CSV trajectories and ``summary.json`` into ``out``; return the summary.

    ``quick``: the shortened ``QUICK`` configuration (A over four 2 s segments, B over one reversal,
    filterpy timed on 500 steps and scaled), for tests.
    """
    from railgym.experiments import estimator_figures
    from railgym.io import write_json

    t_start = time.perf_counter()
    cfg = QUICK if quick else FULL
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    pre = get_preset("paper")
    clock = {}

    def timed(name, fn, *args):
        t0 = time.perf_counter()
        res = fn(*args)
        clock[name] = time.perf_counter() - t0
        return res

    ac = timed("A_C", experiment_a_c, pre, cfg)
    steps = timed("A_torque_steps", experiment_a_steps, pre, cfg)
    b = timed("B", experiment_b, pre, cfg)
    d = timed("D", experiment_d, pre, ac, b)
    bounds = timed("bounds", run_bounds, pre, cfg, ac, b, cfg.bound_runs_a, cfg.bound_runs_b, NOISE_SEED_B + 1)
    sweep = timed("sweep", experiment_sweep, pre, cfg, ac)
    summary = build_summary(pre, cfg, ac, steps, b, d, bounds)
    summary["sweep"] = {k: v for k, v in sweep.items() if k != "runs"}
    summary["sweep"]["without_health"] = {k: v for k, v in sweep["without_health"].items() if k != "runs"}
    summary["acceptance"].update(sweep_acceptance(summary["sweep"]))
    if csv:
        summary["csv"] = timed("csv", estimator_figures.write_csvs, out, ac, steps, b, d)
    if figures:
        summary["figures"] = timed("figures", estimator_figures.write_figures, out, pre, cfg, ac, steps, b, d,
                                   summary["C"], bounds, sweep)
    summary["stage_wall_s"] = clock
    summary["wall_time_s"] = time.perf_counter() - t_start
    write_json(out / "summary.json", summary)
    return summary


__all__ = ["run", "report", "acceptance", "Config", "FULL", "QUICK", "experiment_a_c", "experiment_a_steps",
           "experiment_b", "experiment_d", "experiment_sweep"]
