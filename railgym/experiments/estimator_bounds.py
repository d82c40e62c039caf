"""How close are the filters to the best possible? Their RMSE against the posterior Cramér-Rao bound.

Part of ``python evaluate.py estimators`` (``railgym.experiments.estimators``). The bound is
``railgym.estimation.pcrlb`` (the Tichavský-Muravchik-Nehorai recursion in its covariance form, with the
exact RK4-map Jacobians at the true states, averaged over the Monte Carlo truth trajectories); the RMSE is
over the same Monte Carlo runs, per sample. Three cases:

* ``A_model``: experiment A's supply voltages drive the filters' own model (``railgym.estimation.
  consistency.simulate_model``, the paper's Q and R), ``n_runs`` truth trajectories started at the plant's
  initial state plus a draw from ``P0_MODEL``; the filters start at the plant's initial state with
  ``P0_MODEL``. Here the model is the truth, so the bound is a bound for every estimator.
* ``A_plant``: experiment A itself: the real plant's trajectory (T_L the sample-average contact torque),
  ``n_runs`` independent seeded sensor-noise records, the filters cold-started as in A (x0 = 0,
  ``DEFAULT_P0``). The bound is the filters' model's bound along the true trajectory; the real load
  torque does not random-walk, so a filter can be below it in T_L.
* ``B_plant``: experiment B's closed low-speed loop (EKF in the loop) with ``n_runs`` sensor-noise seeds,
  so that each run's truth differs; the UKF replays each run's record offline from the same start. The
  ratio is taken over B's steady parts (without the first second and 1.5 s after each reversal);
  ``B_plant_with_reversals`` over all samples after 0.5 s. In a reversal the roller's inertial reaction
  moves the true load torque by tens of N m within 0.1 s, which the random-walk model (0.013 N m per
  sample) calls all but impossible: there the bound says nothing about the real plant.

``summary["bounds"][case][kind]`` holds ``ratio`` = RMSE / sqrt(PCRLB) per state after ``T_SKIP`` (the
square root of the mean-square error over runs and samples over the mean bound), and the RMSE and
sqrt(PCRLB) themselves.
"""

from __future__ import annotations

import numpy as np

from railgym.estimation import DEFAULT_P0, EKF, PAPER_Q, PAPER_R, UKF, CurrentSensor
from railgym.estimation.consistency import mc_filter_run, simulate_model
from railgym.estimation.pcrlb import pcrlb, rmse_to_bound_ratio
from railgym.experiments.estimator_metrics import truth_matrix
from railgym.experiments.low_speed import run_low_speed

P0_MODEL = np.diag([1e-2, 1e-2, 1e-4, 1e-4, 1.0, 10.0])
T_SKIP = 0.5
SEED_MODEL, SEED_PLANT = 11, 12
DECIMATE = 10  # the per-sample curves kept for the figure: every 10 ms
STATE_KEYS = ("i_sa", "i_sb", "psi_ra", "psi_rb", "omega_m", "T_L")


def _case(t, err: dict, bound: np.ndarray, k_from: int, mask: np.ndarray | None = None) -> dict:
    """Ratios over the samples from ``k_from`` on (and inside ``mask`` where given)."""
    dec = slice(DECIMATE - 1, None, DECIMATE)
    keep = np.arange(t.size) >= k_from
    if mask is not None:
        keep &= mask
    out = {"t": t[dec], "sqrt_bound": np.sqrt(np.diagonal(bound, axis1=1, axis2=2))[dec]}
    for kind, e in err.items():
        ratio = rmse_to_bound_ratio(e[:, keep], bound[keep])
        rmse = np.sqrt(np.mean(e[:, keep] ** 2, axis=(0, 1)))
        out[kind] = {"ratio": dict(zip(STATE_KEYS, ratio.tolist(), strict=True)),
                     "rmse_converged": dict(zip(STATE_KEYS, rmse.tolist(), strict=True)),
                     "rmse_t": np.sqrt(np.mean(e**2, axis=0))[dec]}
    out["sqrt_bound_converged"] = dict(zip(STATE_KEYS, np.sqrt(np.mean(np.diagonal(
        bound[keep], axis1=1, axis2=2), axis=0)).tolist(), strict=True))
    return out


def bounds_a(pre, ac: dict, n_runs: int) -> dict:
    traj = ac["run"]["traj"]
    t = traj["t"]
    u = ac["run"]["u"]
    d = pre.plant.drivetrain
    m = pre.plant.motor.pack(d.j_eqv, d.c_v)
    x_init = np.r_[pre.plant.initial_state()[:5], 0.0]
    k_from = int(np.searchsorted(t, T_SKIP + 1e-9))
    rng = np.random.default_rng(SEED_MODEL)
    x0s, xt, z = simulate_model(x_init, u, m, PAPER_Q, PAPER_R, 1e-3, rng, n_runs=n_runs, P0=P0_MODEL)
    b = pcrlb(x0s, xt, u, m, PAPER_Q, PAPER_R, P0_MODEL, 1e-3)["bound"]
    err = {k: mc_filter_run(k, xt, z, u, x_init, P0_MODEL, m, PAPER_Q, PAPER_R, 1e-3)["err"] for k in ("ekf", "ukf")}
    model = _case(t, err, b, k_from)
    del xt, z, err
    x = ac["truth"][:, :6]
    xtp = np.ascontiguousarray(np.broadcast_to(x, (n_runs,) + x.shape))
    zp = CurrentSensor(R=PAPER_R).measure(np.tile(x[:, :2], (n_runs, 1)),
                                          np.random.default_rng(SEED_PLANT)).reshape(n_runs, -1, 2)
    bp = pcrlb(x_init, xtp[:1], u, m, PAPER_Q, PAPER_R, DEFAULT_P0, 1e-3)["bound"]
    errp = {k: mc_filter_run(k, xtp, zp, u, np.zeros(6), DEFAULT_P0, m, PAPER_Q, PAPER_R, 1e-3)["err"]
            for k in ("ekf", "ukf")}
    return {"A_model": model, "A_plant": _case(t, errp, bp, k_from)}


def bounds_b(pre, cfg, b: dict, n_runs: int, seed0: int) -> dict:
    """B's loop with ``n_runs`` noise seeds (``seed0``, ``seed0 + 1``, ...); the EKF in the loop, the UKF
    replayed on each record."""
    xs, us, err_e, err_u = [], [], [], []
    plant_b, x0, p0 = b["plant_params"], b["x0_est"], b["P0_est"]
    for s in range(n_runs):
        r = run_low_speed(pre, duration=cfg.b_duration, steps=cfg.b_steps, seed=seed0 + s)
        traj, e = r["plant"], r["est"]
        truth = truth_matrix(traj)[:, :6]
        x_hat = np.column_stack([e[c] for c in ("i_sa_hat", "i_sb_hat", "psi_ra_hat", "psi_rb_hat", "omega_m_hat",
                                                "T_L_hat")])
        u = np.ascontiguousarray(np.c_[traj["u_sa"], traj["u_sb"]])
        z = np.ascontiguousarray(np.c_[e["z_a"], e["z_b"]])
        ukf = UKF.from_plant(plant_b, ts=r["ts"], x0=x0, P0=p0)
        xs.append(truth)
        us.append(u)
        err_e.append(truth - x_hat)
        err_u.append(truth - ukf.run(u, z))
    t = r["plant"]["t"]
    ekf = EKF.from_plant(plant_b, ts=r["ts"])
    bound = pcrlb(x0, np.stack(xs), np.stack(us), ekf.motor_block, ekf.Q, ekf.R, p0, r["ts"])["bound"]
    k_from = int(np.searchsorted(t, T_SKIP + 1e-9))
    errs = {"ekf": np.stack(err_e), "ukf": np.stack(err_u)}
    return {"B_plant": _case(t, errs, bound, k_from, b["steady"]),
            "B_plant_with_reversals": _case(t, errs, bound, k_from)}


def strip_curves(bounds: dict) -> dict:
    """The summary entry: ratios, RMSE and sqrt(PCRLB) after T_SKIP (no per-sample curves)."""
    out = {}
    for case, c in bounds.items():
        out[case] = {"sqrt_pcrlb_converged": c["sqrt_bound_converged"]}
        for kind in ("ekf", "ukf"):
            out[case][kind] = {"ratio": c[kind]["ratio"], "rmse_converged": c[kind]["rmse_converged"]}
        out[case]["n_runs"] = int(c.get("n_runs", 0))
    return out


def run_bounds(pre, cfg, ac: dict, b: dict, n_runs_a: int, n_runs_b: int, seed_b: int) -> dict:
    out = bounds_a(pre, ac, n_runs_a)
    out["A_model"]["n_runs"] = out["A_plant"]["n_runs"] = n_runs_a
    out.update(bounds_b(pre, cfg, b, n_runs_b, seed_b))
    out["B_plant"]["n_runs"] = out["B_plant_with_reversals"]["n_runs"] = n_runs_b
    return out
