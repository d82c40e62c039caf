"""Plant + torque-drive benchmark: simulated seconds per wall-clock second, on one core.

For each preset at its default substep (``PlantParams.substep``; the integrator may take more substeps
where the creep mode needs them), the preset's plant and RFOC drive run a fixed scenario: the paper's rail
schedule (dry, then wet at 10 s) under a constant torque command below the wet adhesion limit (traction
800 N m on its dynamic 50 t vehicle, paper 40 N m at its held 4.5 m/s), for ``--seconds`` simulated
seconds. Three ways of driving the same compiled kernels:

* ``chunked_simulator``: ``Simulator.run_torque`` once per 10 ms control step (one compiled call per control
  step, as an environment does), trajectory logging and the Python front end included;
* ``chunked_kernel``: ``run_torque_drive_kernel`` once per 10 ms control step, no log (the floor of the
  per-call cost);
* ``one_call``: ``Simulator.run_torque`` with the whole command sequence in one call.

Every figure is the best of ``--repeats`` timings after a warm-up run (numba compilation or cache load
excluded): wall-clock (``sim_s_per_wall_s``) and the process's CPU time (``sim_s_per_cpu_s``, which a busy
machine does not inflate). ``substeps_per_sample`` is the average number of RK4 substeps per drive sample
over the run. Everything runs on one thread (numba too); ``--pin CPU`` also pins the process to one CPU
(on a machine shared with other jobs, leaving the scheduler free is usually faster).

Usage::

    python benchmarks/bench_plant.py [--out benchmarks/results/plant.json] [--seconds 20] [--repeats 3]
        [--pin CPU]
"""

from __future__ import annotations

import os

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import argparse  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numba as nb  # noqa: E402
import numpy as np  # noqa: E402
from machine import cpu_model  # noqa: E402

from railgym.physics.sample import AxleState  # noqa: E402
from railgym.physics.simulation import LOG_SIZE, Simulator, run_torque_drive_kernel  # noqa: E402
from railgym.presets import get_preset  # noqa: E402

CONTROL_STEP = 0.01  # [s]
COMMANDS = {"traction": 800.0, "paper": 40.0}  # [N m], below the wet adhesion limit of each


def _pin(cpu: int | None) -> str:
    if cpu is None:
        return "not pinned (one thread)"
    os.sched_setaffinity(0, {cpu})
    return f"pinned to cpu {cpu}"


def _simulator(name: str) -> Simulator:
    pre = get_preset(name)
    return Simulator(pre.plant, pre.schedule, drive=pre.drive)


def _chunked_simulator(sim: Simulator, cmd: float, n_steps: int, per_step: int) -> None:
    chunk = np.full(per_step, cmd)
    for _ in range(n_steps):
        sim.run_torque(chunk)


def _chunked_kernel(sim: Simulator, cmd: float, n_steps: int, per_step: int) -> None:
    chunk = np.full(per_step, cmd)
    no_log = np.empty((0, LOG_SIZE))
    state = AxleState(sim.x, sim.dstate, np.zeros(6), np.zeros((6, 6)), np.zeros(2), sim.work)
    ts = sim.drive.sample_period
    for _ in range(n_steps):
        sim.substeps += run_torque_drive_kernel(sim.t, chunk, state, sim._model, sim._rail, no_log)
        sim.t += per_step * ts


def _one_call(sim: Simulator, cmd: float, n_steps: int, per_step: int) -> None:
    sim.run_torque(np.full(n_steps * per_step, cmd))


MODES = {"chunked_simulator": _chunked_simulator, "chunked_kernel": _chunked_kernel, "one_call": _one_call}


def bench(name: str, seconds: float, repeats: int) -> dict:
    sim = _simulator(name)
    ts = sim.drive.sample_period
    per_step = int(round(CONTROL_STEP / ts))
    n_steps = int(round(seconds / CONTROL_STEP))
    cmd = COMMANDS[name]
    # warm-up: compile (or load from cache) every kernel on the exact argument types
    for fn in MODES.values():
        sim.reset()
        fn(sim, cmd, 2, per_step)
    out = {"preset": name, "sample_period_s": ts, "substep_s": sim.plant.substep, "control_step_s": CONTROL_STEP,
           "samples_per_control_step": per_step, "simulated_s": n_steps * per_step * ts, "torque_command_nm": cmd}
    for mode, fn in MODES.items():
        best, best_cpu = float("inf"), float("inf")
        for _ in range(repeats):
            sim.reset()
            t0, c0 = time.perf_counter(), time.process_time()
            fn(sim, cmd, n_steps, per_step)
            best = min(best, time.perf_counter() - t0)
            best_cpu = min(best_cpu, time.process_time() - c0)
        n_samples = n_steps * per_step
        simulated = n_samples * ts
        out[mode] = {"wall_s": best, "cpu_s": best_cpu, "sim_s_per_wall_s": simulated / best,
                     "sim_s_per_cpu_s": simulated / best_cpu, "us_per_control_step": best / n_steps * 1e6,
                     "substeps_per_sample": sim.substeps / n_samples}
        assert np.all(np.isfinite(sim.x)), f"{name}/{mode}: non-finite state"
    out["final_speed_mps"] = float(sim.x[5])
    return out


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, default=Path("benchmarks/results/plant.json"))
    ap.add_argument("--seconds", type=float, default=20.0, help="simulated seconds per timing")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--presets", nargs="+", default=["traction", "paper"])
    ap.add_argument("--pin", type=int, default=None, metavar="CPU", help="pin the process to this CPU")
    args = ap.parse_args(argv)

    pinned = _pin(args.pin)
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    results = {"machine": {"python": platform.python_version(), "numba": nb.__version__, "numpy": np.__version__,
                           "processor": cpu_model(), "cpus": os.cpu_count(),
                           "pinned": pinned, "numba_threads": nb.config.NUMBA_NUM_THREADS,
                           "load_average_1min_at_start": load},
               "presets": {name: bench(name, args.seconds, args.repeats) for name in args.presets}}

    print("| preset | T_s [ms] | max substep [us] | substeps / sample | mode | simulated s / wall s "
          "| simulated s / CPU s | us / 10 ms step |")
    print("|---|---|---|---|---|---|---|---|")
    for name, r in results["presets"].items():
        for mode in MODES:
            m = r[mode]
            print(f"| {name} | {r['sample_period_s'] * 1e3:g} | {r['substep_s'] * 1e6:g} | "
                  f"{m['substeps_per_sample']:.2f} | {mode} | {m['sim_s_per_wall_s']:,.0f} | "
                  f"{m['sim_s_per_cpu_s']:,.0f} | {m['us_per_control_step']:.1f} |")
    print(f"\n{pinned}, numba threads {results['machine']['numba_threads']}, load average {load:.2f}; best of "
          f"{args.repeats}, {args.seconds:g} simulated s each, warm-up excluded")

    args.out.parent.mkdir(parents=True, exist_ok=True)
    tmp = args.out.with_suffix(args.out.suffix + ".tmp")
    tmp.write_text(json.dumps(results, indent=2) + "\n")
    tmp.replace(args.out)
    print(f"wrote {args.out}")
    return results


if __name__ == "__main__":
    main()
