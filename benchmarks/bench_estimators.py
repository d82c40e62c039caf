"""Estimator benchmark: the compiled EKF and UKF against filterpy 2.0.0 on the same inputs, in one run.

Inputs: the paper preset's 35 s supply run (35,000 samples of 1 ms) with current-sensor noise of the
paper's R (seeded). Every figure is the best of ``--repeats`` timings after a warm-up call (so numba's
compile or cache load is excluded), wall-clock, on whatever machine runs it:

* ``us_per_step_python_call``: one ``ekf_step_kernel`` / ``ukf_step_kernel`` call from Python
  (numba dispatch included), and one ``EKF.step`` / ``UKF.step`` call (input checks included);
* ``us_per_step_compiled_loop``: ``ekf_run_kernel`` / ``ukf_run_kernel`` over the 35,000 steps, per step;
* ``run_35s_s``: the paper's 35 s run (35,000 steps) in one compiled call (Table 3 of the paper: EKF
  2.6 s, UKF 9.2 s in Matlab);
* ``batched``: ``*_step_batch_kernel`` (plain loop) and ``*_step_batch_parallel_kernel`` (numba
  ``prange``) on ``--batch`` filters and on 4-256 filters, us per filter and step, best and median of
  15 timings (the threaded loop's cost is dominated by its per-call barrier on a shared 2-vCPU VM);
* filterpy 2.0.0's ``ExtendedKalmanFilter`` / ``UnscentedKalmanFilter`` on the same inputs and model, its f
  and Jacobian being our compiled kernels called directly (so the comparison is of the filter
  machinery), over ``--filterpy-steps`` steps, scaled to 35,000;
* a long run of ``--long-steps`` steps (default 10^6: the 35 s inputs repeated, with fresh noise)
  checking that the estimate stays finite and P positive definite throughout.

Usage::

    python benchmarks/bench_estimators.py [--out benchmarks/results/estimators.json] [--batch 1024]
        [--filterpy-steps 35000] [--long-steps 1000000] [--repeats 5]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

import numba as nb
import numpy as np
from machine import cpu_model

from railgym.estimation import (
    DEFAULT_P0,
    DEFAULT_X0,
    EKF,
    PAPER_Q,
    PAPER_R,
    UKF,
    CurrentSensor,
    ekf_run_kernel,
    ekf_step_kernel,
    ukf_run_kernel,
    ukf_step_kernel,
)
from railgym.estimation.ekf import ekf_step_batch_kernel, ekf_step_batch_parallel_kernel
from railgym.estimation.model import MODEL_WORK_ROWS, model_step_jacobian_kernel, model_step_kernel
from railgym.estimation.ukf import ukf_step_batch_kernel, ukf_step_batch_parallel_kernel
from railgym.physics.simulation import Simulator
from railgym.presets import get_preset

TS = 1e-3
RK4 = 1
ALPHA, BETA, KAPPA = 1.0, 0.0, 1.0


def timings(fn, repeats: int) -> list[float]:
    """Wall times [s] of ``repeats`` calls of ``fn`` (after one warm-up call)."""
    fn()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return times


def best(fn, repeats: int) -> float:
    """Best wall time [s] of ``repeats`` calls of ``fn`` (after one warm-up call)."""
    return min(timings(fn, repeats))


def inputs(seed: int = 1):
    pre = get_preset("paper")
    tr = Simulator(pre.plant, pre.schedule, supply=pre.supply).run_supply(35.0)
    u = np.ascontiguousarray(np.c_[tr["u_sa"], tr["u_sb"]])
    x = np.c_[tr["i_sa"], tr["i_sb"], tr["psi_ra"], tr["psi_rb"], tr["omega_m"], tr["t_l"]]
    z = CurrentSensor().measure(x[:, :2], np.random.default_rng(seed))
    return pre, u, z, x


def bench_python_calls(m, u, z, repeats: int, n_calls: int = 2000) -> dict:
    out = {}
    diag = np.zeros(4)

    def ekf_kernel_calls():
        x, p = DEFAULT_X0.copy(), DEFAULT_P0.copy()
        for k in range(n_calls):
            ekf_step_kernel(x, p, u[k, 0], u[k, 1], z[k, 0], z[k, 1], m, PAPER_Q, PAPER_R, TS, RK4, diag)

    def ukf_kernel_calls():
        x, p = DEFAULT_X0.copy(), DEFAULT_P0.copy()
        for k in range(n_calls):
            ukf_step_kernel(x, p, u[k, 0], u[k, 1], z[k, 0], z[k, 1], m, PAPER_Q, PAPER_R, TS, RK4, ALPHA, BETA,
                            KAPPA, diag)

    def class_calls(cls):
        f = cls()

        def run():
            f.reset()
            for k in range(n_calls):
                f.step(u[k], z[k])
        return run

    out["ekf_kernel"] = best(ekf_kernel_calls, repeats) / n_calls * 1e6
    out["ukf_kernel"] = best(ukf_kernel_calls, repeats) / n_calls * 1e6
    out["ekf_class_step"] = best(class_calls(EKF), repeats) / n_calls * 1e6
    out["ukf_class_step"] = best(class_calls(UKF), repeats) / n_calls * 1e6
    return out


def bench_runs(m, u, z, repeats: int) -> dict:
    n = u.shape[0]
    xh = np.empty((n, 6))
    e6, e4, d = np.empty((0, 6)), np.empty((0, 4)), np.zeros(4)

    def ekf():
        ekf_run_kernel(DEFAULT_X0.copy(), DEFAULT_P0.copy(), u, z, m, PAPER_Q, PAPER_R, TS, RK4, xh, e6, e4, d)

    def ukf():
        ukf_run_kernel(DEFAULT_X0.copy(), DEFAULT_P0.copy(), u, z, m, PAPER_Q, PAPER_R, TS, RK4, ALPHA, BETA, KAPPA,
                       False, xh, e6, e4, d)

    t_ekf, t_ukf = best(ekf, repeats), best(ukf, repeats)
    return {"n_steps": n, "ekf_run_s": t_ekf, "ukf_run_s": t_ukf,
            "ekf_us_per_step": t_ekf / n * 1e6, "ukf_us_per_step": t_ukf / n * 1e6}


BATCH_KERNELS = (
    ("ekf_serial", ekf_step_batch_kernel, ()),
    ("ekf_parallel", ekf_step_batch_parallel_kernel, ()),
    ("ukf_serial", ukf_step_batch_kernel, (ALPHA, BETA, KAPPA)),
    ("ukf_parallel", ukf_step_batch_parallel_kernel, (ALPHA, BETA, KAPPA)),
)


def bench_batch(m, u, z, n_filters: int, repeats: int, n_steps: int = 10) -> dict:
    """us per filter-step of the batched kernels: best and median over ``3 * repeats`` timings of
    ``n_steps`` calls, for ``n_filters`` and for small batches (where the thread barrier dominates)."""
    rng = np.random.default_rng(3)
    k = rng.integers(0, u.shape[0], size=n_filters)
    U, Z = np.ascontiguousarray(u[k]), np.ascontiguousarray(z[k])
    X0 = np.repeat(DEFAULT_X0[None], n_filters, axis=0)
    P0 = np.repeat(DEFAULT_P0[None], n_filters, axis=0)
    D = np.zeros((n_filters, 4))
    out = {"n_filters": n_filters, "threads": nb.get_num_threads()}
    sizes = sorted({4, 16, 64, 256, n_filters})
    for nf in sizes:
        for name, fn, extra in BATCH_KERNELS:
            Xs, Ps = X0[:nf].copy(), P0[:nf].copy()
            Us, Zs, Ds = U[:nf].copy(), Z[:nf].copy(), D[:nf].copy()

            def run(fn=fn, extra=extra, Xs=Xs, Ps=Ps, Us=Us, Zs=Zs, Ds=Ds):
                for _ in range(n_steps):
                    fn(Xs, Ps, Us, Zs, m, PAPER_Q, PAPER_R, TS, RK4, *extra, Ds)
            t = np.array(timings(run, 3 * repeats)) / (n_steps * nf) * 1e6
            out.setdefault("by_batch_size", {})[f"{name}_{nf}"] = {"best": float(t.min()),
                                                                   "median": float(np.median(t))}
            if nf == n_filters:
                out[name] = float(t.min())
                out[name + "_median"] = float(np.median(t))
    return out


def bench_filterpy(m, u, z, n_steps: int, repeats: int) -> dict:
    from filterpy.kalman import ExtendedKalmanFilter, MerweScaledSigmaPoints, UnscentedKalmanFilter

    work = np.empty((MODEL_WORK_ROWS, 6))
    jac = np.empty((6, 6))
    H = np.eye(2, 6)

    def fx(x, dt, u):
        out = np.empty(6)
        model_step_kernel(x, u[0], u[1], m, dt, RK4, out, work)
        return out

    class Ekf(ExtendedKalmanFilter):
        def predict_x(self, u=0):
            self.x = fx(self.x, TS, u)

    def ekf():
        f = Ekf(dim_x=6, dim_z=2)
        f.x, f.P, f.Q, f.R = DEFAULT_X0.copy(), DEFAULT_P0.copy(), PAPER_Q.copy(), PAPER_R.copy()
        out = np.empty(6)
        for k in range(n_steps):
            model_step_jacobian_kernel(f.x, u[k, 0], u[k, 1], m, TS, RK4, out, jac, work)
            f.F = jac.copy()
            f.predict(u=u[k])
            f.update(z[k], HJacobian=lambda _x: H, Hx=lambda x: H @ x)

    def ukf():
        pts = MerweScaledSigmaPoints(6, alpha=ALPHA, beta=BETA, kappa=KAPPA)
        f = UnscentedKalmanFilter(dim_x=6, dim_z=2, dt=TS, hx=lambda x: x[:2].copy(), fx=fx, points=pts)
        f.x, f.P, f.Q, f.R = DEFAULT_X0.copy(), DEFAULT_P0.copy(), PAPER_Q.copy(), PAPER_R.copy()
        for k in range(n_steps):
            f.predict(u=u[k])
            f.update(z[k])

    reps = max(1, min(repeats, 2))
    t_ekf, t_ukf = best(ekf, reps), best(ukf, reps)
    import filterpy

    return {"version": filterpy.__version__, "n_steps": n_steps,
            "ekf_us_per_step": t_ekf / n_steps * 1e6, "ukf_us_per_step": t_ukf / n_steps * 1e6,
            "ekf_run_35000_s": t_ekf / n_steps * 35_000, "ukf_run_35000_s": t_ukf / n_steps * 35_000}


def long_run(m, u, z_true_i, n_steps: int) -> dict:
    """``n_steps`` filter steps over the 35 s inputs repeated (fresh noise each repeat)."""
    reps = -(-n_steps // u.shape[0])
    uu = np.ascontiguousarray(np.tile(u, (reps, 1))[:n_steps])
    zz = CurrentSensor().measure(np.tile(z_true_i, (reps, 1))[:n_steps], np.random.default_rng(99))
    out = {"n_steps": n_steps}
    for name, cls in (("ekf", EKF), ("ukf", UKF)):
        f = cls()
        t0 = time.perf_counter()
        x_hat, p_diag, diag = f.run(uu, zz, return_covariance=True, return_diagnostics=True)
        dt = time.perf_counter() - t0
        p = f.P
        d = 1.0 / np.sqrt(np.diag(p))
        out[name] = {
            "wall_s": dt,
            "finite": bool(np.all(np.isfinite(x_hat)) and np.all(np.isfinite(p_diag))),
            "recoveries": int(f.recoveries),
            "min_p_diag": float(p_diag.min()),
            "final_p_symmetric": bool(np.array_equal(p, p.T)),
            "final_p_min_corr_eig": float(np.linalg.eigvalsh(p * d[:, None] * d[None, :]).min()),
            # The inputs jump back to the start every 35,000 steps (a hard transient with huge
            # innovations), so the mean NIS is dominated by the seams; the median is the steady figure.
            "median_nis": float(np.median(diag[:, 0])),
            "max_nis": float(diag[:, 0].max()),
        }
    return out


def markdown(res: dict) -> str:
    py, runs, bat, fp = res["python_call"], res["compiled_run"], res["batched"], res["filterpy"]
    lines = [
        "| measure | EKF | UKF |",
        "|---|---|---|",
        f"| us/step, kernel call from Python | {py['ekf_kernel']:.2f} | {py['ukf_kernel']:.2f} |",
        f"| us/step, `EKF.step` / `UKF.step` | {py['ekf_class_step']:.2f} | {py['ukf_class_step']:.2f} |",
        f"| us/step, inside the compiled run loop | {runs['ekf_us_per_step']:.2f} | {runs['ukf_us_per_step']:.2f} |",
        f"| us/filter-step, batched x{bat['n_filters']}, plain loop (best / median) | "
        f"{bat['ekf_serial']:.2f} / {bat['ekf_serial_median']:.2f} | "
        f"{bat['ukf_serial']:.2f} / {bat['ukf_serial_median']:.2f} |",
        f"| us/filter-step, batched x{bat['n_filters']}, prange, {bat['threads']} threads (best / median) | "
        f"{bat['ekf_parallel']:.2f} / {bat['ekf_parallel_median']:.2f} | "
        f"{bat['ukf_parallel']:.2f} / {bat['ukf_parallel_median']:.2f} |",
        f"| paper's 35 s run (35,000 steps) [s] | {runs['ekf_run_s']:.4f} | {runs['ukf_run_s']:.4f} |",
        f"| filterpy {fp['version']} us/step | {fp['ekf_us_per_step']:.1f} | {fp['ukf_us_per_step']:.1f} |",
        f"| filterpy {fp['version']} 35 s run [s] | {fp['ekf_run_35000_s']:.3f} | {fp['ukf_run_35000_s']:.3f} |",
        f"| speed-up vs filterpy (compiled run) | {fp['ekf_run_35000_s'] / runs['ekf_run_s']:.0f}x | "
        f"{fp['ukf_run_35000_s'] / runs['ukf_run_s']:.0f}x |",
    ]
    if "long_run" in res:
        lr = res["long_run"]
        lines.append(f"| {lr['n_steps']:,} steps: wall [s] / recoveries / finite | "
                     f"{lr['ekf']['wall_s']:.2f} / {lr['ekf']['recoveries']} / {lr['ekf']['finite']} | "
                     f"{lr['ukf']['wall_s']:.2f} / {lr['ukf']['recoveries']} / {lr['ukf']['finite']} |")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", default="benchmarks/results/estimators.json", help="JSON output path")
    ap.add_argument("--batch", type=int, default=1024, help="filters in the batched measurement")
    ap.add_argument("--filterpy-steps", type=int, default=35_000, help="steps timed for filterpy")
    ap.add_argument("--long-steps", type=int, default=1_000_000, help="steps of the long run (0: skip)")
    ap.add_argument("--repeats", type=int, default=5, help="timings per figure (the best is kept)")
    args = ap.parse_args(argv)

    pre, u, z, x_true = inputs()
    d = pre.plant.drivetrain
    m = pre.plant.motor.pack(d.j_eqv, d.c_v)
    def loadavg():
        try:
            return Path("/proc/loadavg").read_text().split()[:3]
        except OSError:
            return None

    res = {
        "load_average_at_start": loadavg(),
        "machine": {"python": sys.version.split()[0], "numpy": np.__version__, "numba": nb.__version__,
                    "platform": platform.platform(), "cpu_count": os.cpu_count(),
                    "numba_threads": nb.get_num_threads(), "processor": cpu_model()},
        "command": " ".join([Path(sys.argv[0]).as_posix()] + (argv if argv is not None else sys.argv[1:])),
    }
    res["compiled_run"] = bench_runs(m, u, z, args.repeats)
    res["python_call"] = bench_python_calls(m, u, z, args.repeats)
    res["batched"] = bench_batch(m, u, z, args.batch, args.repeats)
    res["filterpy"] = bench_filterpy(m, u, z, min(args.filterpy_steps, u.shape[0]), args.repeats)
    if args.long_steps > 0:
        res["long_run"] = long_run(m, u, x_true[:, :2], args.long_steps)
    runs, fp = res["compiled_run"], res["filterpy"]
    res["targets"] = {
        "ekf_run_le_0.1s": runs["ekf_run_s"] <= 0.1,
        "ukf_run_le_0.3s": runs["ukf_run_s"] <= 0.3,
        "ekf_ge_10x_filterpy": fp["ekf_run_35000_s"] / runs["ekf_run_s"] >= 10.0,
        "ukf_ge_10x_filterpy": fp["ukf_run_35000_s"] / runs["ukf_run_s"] >= 10.0,
    }
    res["load_average_at_end"] = loadavg()
    print(markdown(res))
    print()
    print("targets:", res["targets"])
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_suffix(out.suffix + ".tmp")
    tmp.write_text(json.dumps(res, indent=2) + "\n")
    tmp.replace(out)
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
