#!/usr/bin/env python
"""railgym's main job: benchmark re-adhesion controllers on the same scenarios and metrics.

    python evaluate.py                       # every controller, paper + 3 held-out scenarios, 1 seed
    python evaluate.py --full                # the complete benchmark (more scenarios and seeds)
    python evaluate.py --controllers sensorless_pi rl --scenarios paper leaves my_line.yaml --seeds 0 1
    python evaluate.py plant [--out DIR]     # adhesion curves (paper Fig. 3) and an uncontrolled slip
    python evaluate.py estimators [--out D]  # the paper's estimator experiments A-D (EKF vs UKF)

Controllers: see agents/registry.py. Scenarios: names of railgym.list_scenarios(), random:N (N < 100000
are held out from training), or YAML/JSON files.
"""

from __future__ import annotations

import argparse
import sys

SUBCOMMANDS = ("benchmark", "plant", "estimators")


def benchmark_main(argv) -> int:
    from agents.registry import controller_names
    from railgym.experiments import benchmark

    ap = argparse.ArgumentParser(prog="evaluate.py", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--full", action="store_true", help="the complete benchmark (15 scenarios x 3 seeds)")
    ap.add_argument("--controllers", nargs="+", default=None, help=f"any of {list(controller_names())}")
    ap.add_argument("--scenarios", nargs="+", default=None, help="scenario names, random:N or files")
    ap.add_argument("--seeds", nargs="+", type=int, default=None)
    ap.add_argument("--episodes", type=int, default=1, help="episodes per controller, scenario and seed")
    ap.add_argument("--out", default="out/benchmark")
    ap.add_argument("--policy", default=None, metavar="PREFIX",
                    help="evaluate this policy as 'rl' instead of the shipped agents/policies/readhesion: a prefix "
                         "(PREFIX.zip, PREFIX_vecnormalize.pkl, PREFIX.json) or a train.py run folder")
    ap.add_argument("--no-progress", action="store_true")
    args = ap.parse_args(argv)
    controllers = args.controllers or list(controller_names())
    bad = sorted(set(controllers) - set(controller_names()))
    if bad:
        ap.error(f"unknown controller(s) {bad}; allowed: {list(controller_names())}")
    scenarios = args.scenarios or list(benchmark.FULL_SCENARIOS if args.full else benchmark.DEFAULT_SCENARIOS)
    seeds = args.seeds or ([0, 1, 2] if args.full else [0])
    if args.episodes < 1:
        ap.error("--episodes must be >= 1")
    res = benchmark.run(controllers, scenarios, seeds, out=args.out, episodes=args.episodes,
                        progress=not args.no_progress, policy=args.policy)
    print(res["table"])
    s = res["summary"]
    print(f"{s['n_episodes']} episodes in {s['wall_time_s']:.1f} s; results in {args.out}/")
    return 0


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    command = argv.pop(0) if argv and argv[0] in SUBCOMMANDS else "benchmark"
    if command == "benchmark":
        return benchmark_main(argv)
    ap = argparse.ArgumentParser(prog=f"evaluate.py {command}")
    ap.add_argument("--out", default=f"out/{command}")
    args = ap.parse_args(argv)
    if command == "plant":
        from railgym.experiments import plant_demo

        summary = plant_demo.run(args.out)
        s = summary["slip_transient"]
        print(f"plant demo written to {args.out}/")
        for name, pk in summary["adhesion_peaks_15mps"].items():
            print(f"  peak {name:>18}: creepage {pk['peak_creepage']:.4f}, force {pk['peak_force_n'] / 1e3:7.2f} kN")
        print(f"  uncontrolled slip after dry -> very low: max creepage {s['max_creepage']:.3f}, "
              f"final slip speed {s['final_slip_speed_mps']:.2f} m/s")
        return 0
    from railgym.experiments import estimators

    summary = estimators.run(args.out)
    print(estimators.report(summary))
    print(f"estimator experiments written to {args.out}/")
    return 0


if __name__ == "__main__":
    sys.exit(main())
