"""Pick a train.py run's checkpoint on validation scenarios and export it as a policy prefix.

    python -m agents.select_checkpoint logs/ppo/my_run --out my_policy            # every checkpoint of the run
    python -m agents.select_checkpoint logs/ppo/my_run --steps 300000 700000 --out my_policy
    python -m agents.select_checkpoint logs/ppo/my_run --list                     # the checkpoints it has
    python -m agents.select_checkpoint logs/ppo/my_run --climb-guard 1.0 --out my_shielded   # a residual run,
                                                                                  # its climb shielded

Each complete checkpoint (``checkpoints/step_<steps>/``: the model and its VecNormalize statistics,
agents/checkpoints.py; ``--steps`` chooses some, default all) is evaluated by
the benchmark (railgym.experiments.benchmark: traction, EKF, 10 ms, no early termination) on
``random:100000 .. 100000 + n - 1`` (default n = 100): scenarios of the *training* distribution, never the
held-out ``random:N < 100000`` that the benchmark reports. The reference controller (default
``sensorless_pi``, the policy's residual base) runs on the same scenarios. The chosen checkpoint is the one
with the highest mean utilisation among those whose mean time past the peak is at most the reference's
(or ``--past-peak-limit``); with ``--rule paired``, among those whose time past the peak is not
significantly above the reference's: the 95 % bootstrap CI of the paired per-episode difference (checkpoint
- reference, the benchmark's statistics) does not lie above zero, the benchmark's own test for "no more
time past the peak" applied to the validation episodes;
when none qualifies, the one with the highest ``utilisation - penalty x past-peak fraction``. The choice,
every score and the reference are written to ``<out>.json`` (``selection``) next to the exported
``<out>.zip`` and ``<out>_vecnormalize.pkl``.
``--climb-guard G`` evaluates (and exports) a residual policy with its integrator action shielded
(:mod:`agents.residual`'s ``climb_guard``): a deployment option of a policy trained without it.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import tempfile
from pathlib import Path

import numpy as np
import yaml

from agents.checkpoints import checkpoint_path, list_checkpoints

VALIDATION_FIRST = 100_000


def available(run: Path) -> list[int]:
    """The step counts of the run's complete checkpoints."""
    return [s for s, _ in list_checkpoints(run)]


def _scores(records: list[dict]) -> tuple[float, float]:
    return (float(np.mean([r["utilisation"] for r in records])),
            float(np.mean([r["time_past_peak_frac"] for r in records])))


def past_peak_vs(records: list[dict], reference: list[dict]) -> dict:
    """The paired difference of the time past the peak, ``records`` - ``reference`` over the scenarios both
    ran: mean and 95 % stratified bootstrap CI (railgym.experiments.statistics, as the benchmark pairs)."""
    from railgym.experiments import statistics
    from railgym.experiments.benchmark import family

    ref = {r["scenario"]: r["time_past_peak_frac"] for r in reference}
    pairs = [(r, ref[r["scenario"]]) for r in records if r["scenario"] in ref]
    if len(pairs) < 2:
        raise ValueError(f"the paired rule needs at least 2 scenarios both ran, got {len(pairs)}")
    cmp = statistics.paired_comparison([r["time_past_peak_frac"] for r, _ in pairs], [b for _, b in pairs],
                                       [family(r["scenario"]) for r, _ in pairs], higher_is_better=False)
    return {k: cmp[k] for k in ("n_episodes", "mean", "ci_low", "ci_high")}


def choose(scores: dict, limit: float, penalty: float, paired: dict | None = None) -> tuple[int, bool]:
    """The chosen step count and whether it qualified: the highest utilisation among the checkpoints with a
    mean time past the peak at most ``limit`` (``paired`` given: those whose paired difference's CI does not
    lie above zero, ``ci_low <= 0``); when none does, the highest ``utilisation - penalty x past-peak``.
    ``scores``: step -> (utilisation, past-peak fraction)."""
    ok = [s for s, (_, p) in scores.items() if (paired[s]["ci_low"] <= 0.0 if paired is not None else p <= limit)]
    if ok:
        return max(ok, key=lambda s: scores[s][0]), True
    return max(scores, key=lambda s: scores[s][0] - penalty * scores[s][1]), False


def export(run: Path, steps: int, prefix: Path, climb_guard: float | None = None) -> Path:
    """Copy checkpoint ``steps`` of ``run`` to ``prefix.zip``/``prefix_vecnormalize.pkl`` with its policy.json.
    ``climb_guard``: deploy the residual policy with that shield on its integrator action (its json's
    ``residual`` block; the block it trained with is kept as ``trained_with.residual``)."""
    unit = checkpoint_path(run, steps)
    model, vn = unit / "model.zip", unit / "vecnormalize.pkl"
    if steps not in available(run):
        raise SystemExit(f"{run}: no complete checkpoint at {steps} steps; available: {available(run) or 'none'}")
    prefix.parent.mkdir(parents=True, exist_ok=True)
    cfg = yaml.safe_load((run / "config.yml").read_text())
    hp = cfg["hyperparams"]
    env_kwargs = dict(hp.get("env_kwargs", {}))
    if hp.get("privileged_critic"):
        # The critic read the truth in training; the policy deployed is the actor alone, on the sensorless
        # observation (agents/asymmetric.py).
        from agents.asymmetric import export_checkpoint

        export_checkpoint(model, vn, prefix.with_suffix(".zip"), prefix.parent / (prefix.name + "_vecnormalize.pkl"))
        env_kwargs.pop("privileged", None)
    else:
        shutil.copyfile(model, prefix.with_suffix(".zip"))
        if vn.is_file():
            shutil.copyfile(vn, prefix.parent / (prefix.name + "_vecnormalize.pkl"))
    residual = hp.get("residual")
    meta = {"algo": cfg["algo"], "env_kwargs": env_kwargs, "residual": residual,
            "trained_with": {"run": str(run), "command": (run / "command.txt").read_text().strip()
                             if (run / "command.txt").is_file() else None, "seed": cfg.get("seed"),
                             "steps": int(steps),
                             **({"critic": "privileged"} if hp.get("privileged_critic") else {})}}
    if climb_guard is not None:
        from agents.residual import ResidualSpec

        if not residual:
            raise SystemExit(f"--climb-guard: {run} is no residual run (its config has no residual block)")
        guarded = {**residual, "climb_guard": float(climb_guard)}
        try:
            ResidualSpec.from_dict(guarded)
        except ValueError as e:
            raise SystemExit(f"--climb-guard: {e}") from None
        meta["residual"], meta["trained_with"]["residual"] = guarded, residual
    prefix.with_suffix(".json").write_text(json.dumps(meta, indent=2) + "\n")
    return prefix


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("run", type=Path, help="a train.py run folder")
    ap.add_argument("--steps", type=int, nargs="+", default=None,
                    help="checkpoint step counts to compare (default: every checkpoint of the run)")
    ap.add_argument("--out", type=Path, default=None, help="export prefix of the chosen checkpoint")
    ap.add_argument("--list", action="store_true", help="list the run's checkpoints and exit")
    ap.add_argument("--n-scenarios", type=int, default=100,
                    help="validation scenarios random:100000.. (default 100: 24 did not resolve a checkpoint's "
                         "time past the peak)")
    ap.add_argument("--reference", default="sensorless_pi")
    ap.add_argument("--penalty", type=float, default=2.0)
    ap.add_argument("--past-peak-limit", type=float, default=None, metavar="FRACTION",
                    help="qualify the checkpoints with at most this fraction of the time past the peak "
                         "(default: the reference's)")
    ap.add_argument("--rule", choices=("mean", "paired"), default="mean",
                    help="qualify the checkpoints by their mean time past the peak (mean, default) or by the paired "
                         "difference's CI against the reference (paired: not significantly above it)")
    ap.add_argument("--climb-guard", type=float, default=None, metavar="G",
                    help="evaluate and export a residual policy with its integrator action shielded at deployment "
                         "(agents/residual.py's climb_guard, in [0, 10]; 0 switches a trained-in shield off)")
    args = ap.parse_args(argv)
    if args.climb_guard is not None and not 0.0 <= args.climb_guard <= 10.0:
        ap.error(f"--climb-guard must be in [0, 10], got {args.climb_guard}")
    if args.past_peak_limit is not None and not 0.0 <= args.past_peak_limit <= 1.0:
        ap.error(f"--past-peak-limit must be in [0, 1], got {args.past_peak_limit}")
    if args.rule == "paired" and args.past_peak_limit is not None:
        ap.error("--past-peak-limit applies to --rule mean; --rule paired compares with the reference")
    if args.rule == "paired" and args.n_scenarios < 2:
        ap.error(f"--rule paired needs --n-scenarios >= 2 (a paired CI), got {args.n_scenarios}")
    if args.n_scenarios < 1:
        ap.error(f"--n-scenarios must be >= 1, got {args.n_scenarios}")
    if not (args.run / "config.yml").is_file():
        ap.error(f"run: {args.run} is not a train.py run folder (no config.yml)")
    have = available(args.run)
    if args.list:
        print("\n".join(str(s) for s in have) if have else f"{args.run}: no complete checkpoint")
        return 0
    if args.out is None:
        ap.error("--out is required (the export prefix of the chosen checkpoint)")
    if not have:
        ap.error(f"run: {args.run} has no complete checkpoint")
    chosen = have if args.steps is None else list(dict.fromkeys(args.steps))
    missing = [s for s in chosen if s not in have]
    if missing:
        ap.error(f"--steps: no checkpoint at {', '.join(map(str, missing))} in {args.run}; "
                 f"available: {' '.join(map(str, have))}")
    from agents import registry
    from railgym.experiments import benchmark

    scenarios = [f"random:{VALIDATION_FIRST + k}" for k in range(args.n_scenarios)]
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        ref = benchmark.run([registry.factory(args.reference)], scenarios, [0], out=tmp / "ref",
                            progress=False)["records"]
        ref_u, ref_p = _scores(ref)
        print(f"{args.reference}: utilisation {ref_u:.4f}, past the peak {100 * ref_p:.2f} %", flush=True)
        scores, paired = {}, {}
        for steps in chosen:
            prefix = export(args.run, steps, tmp / f"ck_{steps}", args.climb_guard)
            recs = benchmark.run([registry.policy_factory(prefix, label="rl")], scenarios, [0],
                                 out=tmp / f"val_{steps}", progress=False)["records"]
            scores[steps] = _scores(recs)
            line = f"{steps}: utilisation {scores[steps][0]:.4f}, past the peak {100 * scores[steps][1]:.2f} %"
            if len(scenarios) >= 2:  # (--rule paired needs it; informative otherwise)
                paired[steps] = past_peak_vs(recs, ref)
                d = paired[steps]
                line += f" ({100 * d['mean']:+.2f} [{100 * d['ci_low']:+.2f}, {100 * d['ci_high']:+.2f}] points)"
            print(line, flush=True)
    limit = ref_p if args.past_peak_limit is None else args.past_peak_limit
    if args.rule == "paired":
        within = f"a time past the peak not significantly above the {args.reference}'s (paired 95 % CI)"
    elif args.past_peak_limit is None:
        within = "no more time past the peak"
    else:
        within = f"at most {100 * limit:g} % of the time past the peak"
    best, qualified = choose(scores, limit, args.penalty, paired if args.rule == "paired" else None)
    rule = (f"highest utilisation with {within}" if qualified else
            f"none has {within}: highest utilisation - {args.penalty} x past-peak fraction")
    export(args.run, best, args.out, args.climb_guard)
    meta = json.loads(args.out.with_suffix(".json").read_text())
    meta["selection"] = {"rule": rule, "scenarios": f"{scenarios[0]} .. {scenarios[-1]}", "seed": 0,
                         "reference": {"controller": args.reference, "utilisation": ref_u,
                                       "time_past_peak_frac": ref_p},
                         "checkpoints": {str(s): {"utilisation": u, "time_past_peak_frac": p,
                                                  **({"past_peak_vs_reference": paired[s]} if s in paired else {})}
                                         for s, (u, p) in scores.items()},
                         "chosen": int(best)}
    args.out.with_suffix(".json").write_text(json.dumps(meta, indent=2) + "\n")
    print(f"chosen: {best} steps ({rule}); exported to {args.out}.zip")
    return 0


if __name__ == "__main__":
    sys.exit(main())
