"""``railgym-evaluate`` (and ``python evaluate.py``): benchmark re-adhesion controllers on the same
scenarios and metrics.

    railgym-evaluate                        # every controller, paper + 3 held-out scenarios, seed 0
    railgym-evaluate --full                 # 200 held-out scenarios + every named one x 3 seeds
    railgym-evaluate --controllers sensorless_pi rl --scenarios paper leaves my_line.yaml --seeds 0 1
    railgym-evaluate --policy logs/ppo/run_1 --label mine       # a train.py run beside the shipped ones
    railgym-evaluate --policy model.zip --algo ppo --label sb3  # any SB3 model (json optional)
    railgym-evaluate --controller-module my_pkg.my_mod:MyController
    railgym-evaluate --full --backend ray --ray-address auto    # on a Ray cluster
    railgym-evaluate plant [--out DIR]      # adhesion curves (paper Fig. 3) and an uncontrolled slip
    railgym-evaluate estimators [--out D]   # the paper's estimator experiments A-D (EKF vs UKF)

Controllers: see agents/registry.py. Scenarios: names of railgym.list_scenarios(), random:N (N < 100000
are held out from training), random (a validation scenario drawn with each seed), or YAML/JSON files.
Every argument is checked (policies and scenario files loaded, every controller built once) before the
first episode runs; a bad one is a usage error (exit status 2) naming the option.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

SUBCOMMANDS = ("benchmark", "plant", "estimators")
DEFAULT_OUT = "out/benchmark"


def _int_at_least(lo: int):
    """An argparse type: an integer >= ``lo``."""
    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer >= {lo}, got {text!r}") from None
        if v < lo:
            raise argparse.ArgumentTypeError(f"expected an integer >= {lo}, got {text!r}")
        return v

    return parse


_nonneg_int = _int_at_least(0)
_pos_int = _int_at_least(1)


def default_jobs() -> int:
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


def parser() -> argparse.ArgumentParser:
    from agents.registry import controller_names
    from railgym.experiments.executors import BACKENDS

    ap = argparse.ArgumentParser(prog="railgym-evaluate", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--full", action="store_true",
                    help="the complete benchmark: random:0-199 (seed 0) and every named scenario x seeds 0 1 2")
    ap.add_argument("--controllers", nargs="+", default=None, metavar="NAME",
                    help=f"registry controllers, any of {list(controller_names())} (default: all)")
    ap.add_argument("--controller-module", action="append", default=[], metavar="MODULE:CLASS",
                    help="a user controller class (predictor protocol, optional from_env): package.module:Class or "
                         "path/to/file.py:Class; repeatable")
    ap.add_argument("--policy", action="append", default=[], metavar="PATH",
                    help="a saved SB3 policy: a model .zip, a prefix (PREFIX.zip, PREFIX_vecnormalize.pkl, "
                         "PREFIX.json) or a train.py run folder; repeatable. Labelled 'rl' (replacing the shipped "
                         "policy) unless --label is given")
    ap.add_argument("--algo", action="append", default=[], metavar="ALGO",
                    help="the algorithm of each --policy without a json (once for all, or once per --policy)")
    ap.add_argument("--label", action="append", default=[], metavar="NAME",
                    help="the table label of each --policy (once per --policy)")
    ap.add_argument("--scenarios", nargs="+", default=None, help="scenario names, random:N, random or files")
    ap.add_argument("--seeds", nargs="+", type=_nonneg_int, default=None, help="episode seeds (integers >= 0)")
    ap.add_argument("--episodes", type=_pos_int, default=1, help="episodes per controller, scenario and seed")
    ap.add_argument("--out", default=None, help=f"output folder (default {DEFAULT_OUT}; an earlier run there is "
                                                "kept and a numbered folder used instead)")
    ap.add_argument("--overwrite", action="store_true", help="replace an earlier run's results in --out")
    ap.add_argument("--reference", default=None, metavar="NAME",
                    help="the controller the paired differences are taken against (default sensorless_pi)")
    ap.add_argument("--jobs", type=_pos_int, default=None,
                    help=f"worker processes (default: the number of CPUs, here {default_jobs()})")
    ap.add_argument("--backend", choices=BACKENDS, default="process",
                    help="serial, a local process pool (default) or Ray (pip install 'railgym[distributed]')")
    ap.add_argument("--batch-size", type=_pos_int, default=None, metavar="N",
                    help="episodes of one controller run in lockstep on one vector env (default: up to 32, fewer "
                         "so that every worker gets two batches); the records do not depend on it")
    ap.add_argument("--ray-address", default=None, metavar="ADDR",
                    help="a running Ray cluster (e.g. auto); default: a local Ray instance with --jobs CPUs")
    ap.add_argument("--figure-scenario", nargs="+", default=None, metavar="SCENARIO",
                    help="the scenarios that get creepage and operating-point figures (default: every scenario of "
                         "a run with at most 12, else the named ones and three random ones)")
    ap.add_argument("--no-progress", action="store_true")
    return ap


def _out_dir(ap, out: str | None, overwrite: bool) -> Path:
    explicit = out is not None
    path = Path(out if explicit else DEFAULT_OUT)
    if path.exists() and not path.is_dir():
        ap.error(f"--out {str(path)!r} is a file, not a folder")
    if path.is_dir() and (path / "results.json").exists() and not overwrite:
        if explicit:
            ap.error(f"--out {str(path)!r} holds an earlier run's results; pass --overwrite to replace them or "
                     "choose another folder")
        k = 2
        while (Path(f"{path}_{k}") / "results.json").exists():
            k += 1
        path = Path(f"{path}_{k}")
        print(f"{DEFAULT_OUT}/ holds an earlier run: writing to {path}/ (--overwrite replaces it)")
    return path


def _factories(ap, args):
    from agents import registry

    names = list(registry.controller_names())
    chosen = args.controllers if args.controllers is not None else names
    bad = sorted(set(chosen) - set(names))
    if bad:
        ap.error(f"--controllers: unknown controller(s) {bad}; allowed: {names}")
    if len(args.label) not in (0, len(args.policy)):
        ap.error(f"--label: give one per --policy ({len(args.policy)}), got {len(args.label)}")
    if len(args.algo) not in (0, 1, len(args.policy)) or (args.algo and not args.policy):
        ap.error(f"--algo: give one for all --policy or one per --policy ({len(args.policy)}), got {len(args.algo)}")
    labels = args.label or (["rl"] if len(args.policy) == 1 else [f"policy_{k}" for k in range(len(args.policy))])
    algos = args.algo * len(args.policy) if len(args.algo) == 1 else (args.algo or [None] * len(args.policy))
    extra = []
    for path, algo, label in zip(args.policy, algos, labels, strict=True):
        try:
            extra.append(registry.policy_factory(path, algo=algo, label=label))
        except (ValueError, OSError) as exc:
            ap.error(f"--policy: {exc}")
    for target in args.controller_module:
        try:
            extra.append(registry.module_factory(target))
        except (ValueError, OSError, ImportError, SyntaxError) as exc:
            ap.error(f"--controller-module {target!r}: {exc}")
    extra_labels = {f.label for f in extra}
    factories = []
    for n in chosen:
        if n in extra_labels:
            continue  # e.g. --policy ... --label rl_residual replaces the shipped rl_residual
        try:
            factories.append(registry.factory(n))
        except (ValueError, OSError) as exc:
            ap.error(f"--controllers {n}: {exc}")
    factories += extra
    seen = [f.label for f in factories]
    dup = sorted({x for x in seen if seen.count(x) > 1})
    if dup:
        ap.error(f"--label / --controller-module: controller label(s) {dup} used twice")
    return factories


def _check_controllers(ap, factories) -> None:
    """Build every controller once and ask it for one action, so that no episode starts with a broken one."""
    import numpy as np

    from railgym.envs.readhesion import ReAdhesionEnv
    from railgym.experiments.benchmark import BASE_ENV

    for f in factories:
        option = ("--policy" if f.policy is not None else "--controller-module" if f.target else "--controllers")
        try:
            env = ReAdhesionEnv(**{**BASE_ENV, **dict(f.env_kwargs)})
            ctrl = f(env)
            obs, _ = env.reset(seed=0)
            action, _ = ctrl.predict(obs[None, :], state=None, episode_start=np.array([True]), deterministic=True)
            a = np.asarray(action, dtype=np.float64).reshape(-1)
            if a.shape != env.action_space.shape or not np.all(np.isfinite(a)):
                raise ValueError(f"predict returned an action of shape {np.shape(action)}, expected one finite "
                                 f"value per env of shape {env.action_space.shape}")
            env.close()
        except Exception as exc:  # noqa: BLE001 - any failure of a user's controller is a usage error
            ap.error(f"{option} {f.label}: cannot run: {type(exc).__name__}: {exc}")


def benchmark_main(argv) -> int:
    from railgym.experiments import benchmark

    ap = parser()
    args = ap.parse_args(argv)
    if args.ray_address is not None and args.backend != "ray":
        ap.error("--ray-address needs --backend ray")
    if args.backend == "ray":
        try:
            import ray  # noqa: F401
        except ImportError:
            ap.error("--backend ray needs Ray: pip install 'railgym[distributed]'")
    factories = _factories(ap, args)
    labels = [f.label for f in factories]
    reference = args.reference or benchmark.PAIRED_REFERENCE
    if args.reference is not None and reference not in labels:
        ap.error(f"--reference {reference!r} is not among the run's controllers {labels}")
    scenarios = args.scenarios or list(benchmark.FULL_SCENARIOS if args.full else benchmark.DEFAULT_SCENARIOS)
    seeds = args.seeds or [0]
    named_seeds = args.seeds or (list(benchmark.FULL_NAMED_SEEDS) if args.full else [0])
    try:
        pairs = benchmark.resolve_scenarios(scenarios, [0])
    except (ValueError, OSError, TypeError) as exc:
        ap.error(f"--scenarios: {exc}")
    names = [s.name for s, _ in pairs]
    if len(set(names)) != len(names) and "random" not in scenarios:
        ap.error(f"--scenarios: scenario names must be unique, got {names}")
    if args.figure_scenario is not None:
        unknown = [s for s in args.figure_scenario if s not in names]
        if unknown:
            ap.error(f"--figure-scenario: {unknown} not among the run's scenarios {names[:10]}"
                     f"{' ...' if len(names) > 10 else ''}")
    out = _out_dir(ap, args.out, args.overwrite)
    _check_controllers(ap, factories)
    jobs = args.jobs or default_jobs()
    res = benchmark.run(factories, scenarios, seeds, out=out, episodes=args.episodes, progress=not args.no_progress,
                        backend=args.backend, jobs=jobs, reference=reference, figure_scenarios=args.figure_scenario,
                        named_seeds=named_seeds, ray_address=args.ray_address, batch_size=args.batch_size)
    print(res["table"])
    s = res["summary"]
    print(f"{s['n_episodes']} episodes in {s['wall_time_s']:.1f} s ({args.backend}, {jobs} jobs); results in {out}/")
    return 0


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    command = argv.pop(0) if argv and argv[0] in SUBCOMMANDS else "benchmark"
    if command == "benchmark":
        return benchmark_main(argv)
    ap = argparse.ArgumentParser(prog=f"railgym-evaluate {command}")
    ap.add_argument("--out", default=f"out/{command}")
    args = ap.parse_args(argv)
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        ap.error(f"--out {str(out)!r} is a file, not a folder")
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
