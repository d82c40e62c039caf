"""Results of RL configurations across training seeds, from one evaluate.py run.

    python evaluate.py --controllers sensorless_pi --policy runs/seed_0/best --label rl_residual_s0 \\
        --policy runs/seed_1/best --label rl_residual_s1 ... --scenarios random:0 ... random:199 --out out/seeds
    python -m agents.seed_report out/seeds                      # groups every "<config>_s<seed>" label
    python -m agents.seed_report out/seeds --reference sensorless_pi --group held_out

Controllers labelled ``<config>_s<seed>`` are the runs (training seeds) of configuration ``<config>_s*``;
the other controllers are reported as they are (one run). For each configuration and metric the report gives
the mean and the interquartile mean over every run x episode score, each with a 95 % bootstrap interval
that resamples episodes and, per episode, runs (:func:`railgym.experiments.statistics.runs_summary`),
each run's own mean, and the paired difference from the reference controller on the same episodes
(mean, IQM, intervals, probability of improvement). Only the episodes of ``--group`` (default the
held-out ``random:N < 100000``) that every controller ran enter. Writes ``seeds.json`` and ``seeds.md`` to
the folder and prints the markdown.
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from pathlib import Path

import numpy as np

from railgym.experiments.benchmark import scenario_group
from railgym.experiments.statistics import N_RESAMPLES, runs_summary
from railgym.io import write_json, write_text

RUN_LABEL = re.compile(r"^(?P<config>.+)_s(?P<seed>\d+)$")
METRICS = {"utilisation": True, "time_past_peak_frac": False}  # metric -> higher is better


def group_runs(labels) -> dict[str, list[str]]:
    """Configuration -> its run labels (sorted by seed): the labels ``<config>_s<seed>`` form the
    configuration ``<config>_s*``; any other label is its own (so a shipped ``rl_residual`` beside its
    seeds ``rl_residual_s0 ...`` stays apart from them)."""
    configs: dict[str, list[tuple[int, str]]] = {}
    for label in labels:
        m = RUN_LABEL.match(label)
        key, seed = (m["config"] + "_s*", int(m["seed"])) if m else (label, 0)
        configs.setdefault(key, []).append((seed, label))
    return {k: [lab for _, lab in sorted(v)] for k, v in configs.items()}


def score_matrices(records: list[dict], group: str | None = "held_out"):
    """(episode keys, {controller: {metric: scores per episode}}) over the episodes of ``group`` (None:
    every episode) that every controller ran, in one order."""
    sel = [r for r in records if group is None or scenario_group(str(r["scenario"])) == group]
    by: dict[str, dict[tuple, dict]] = {}
    for r in sel:
        by.setdefault(r["controller"], {})[(str(r["scenario"]), int(r["seed"]))] = r
    if not by:
        raise ValueError(f"no episode of group {group!r} in the records")
    keys = sorted(set.intersection(*(set(v) for v in by.values())))
    if not keys:
        raise ValueError("no episode that every controller ran")
    return keys, {c: {m: np.array([float(v[k][m]) for k in keys]) for m in METRICS} for c, v in by.items()}


def report(records: list[dict], reference: str = "sensorless_pi", group: str | None = "held_out",
           n_resamples: int = N_RESAMPLES, seed: int = 0) -> dict:
    """The across-seeds summary of every configuration in ``records`` (see the module doc)."""
    keys, scores = score_matrices(records, group)
    if reference not in scores:
        raise ValueError(f"reference {reference!r} is not among the controllers {sorted(scores)}")
    out = {"group": group, "n_episodes": len(keys), "reference": reference, "configurations": {}}
    for config, labels in group_runs(scores).items():
        entry = {"runs": labels}
        for metric, higher in METRICS.items():
            x = np.stack([scores[lab][metric] for lab in labels])
            ref = None if labels == [reference] else scores[reference][metric]
            entry[metric] = runs_summary(x, ref, higher, n_resamples=n_resamples, seed=seed)
        out["configurations"][config] = entry
    return out


def markdown(rep: dict) -> str:
    ref = rep["reference"]
    lines = [f"Episodes: {rep['n_episodes']} ({rep['group'] or 'all'}); intervals: 95 % bootstrap over "
             "episodes and, per episode, runs.", "",
             f"| configuration | runs | utilisation mean [95 % CI] | IQM [95 % CI] | per run | - {ref} [95 % CI] "
             f"| P(better) | past peak [%] [95 % CI] | past peak - {ref} [points] [95 % CI] |",
             "|---|---|---|---|---|---|---|---|---|"]
    for config, e in rep["configurations"].items():
        u, p = e["utilisation"], e["time_past_peak_frac"]
        per_run = " ".join(f"{v:.3f}" for v in u["run_means"])
        du = (f"{u['diff_mean']:+.4f} [{u['diff_ci_low']:+.4f}, {u['diff_ci_high']:+.4f}]"
              if "diff_mean" in u else "-")
        poi = f"{u['probability_of_improvement']:.2f}" if "diff_mean" in u else "-"
        dp = (f"{100 * p['diff_mean']:+.2f} [{100 * p['diff_ci_low']:+.2f}, {100 * p['diff_ci_high']:+.2f}]"
              if "diff_mean" in p else "-")
        lines.append(f"| {config} | {len(e['runs'])} | {u['mean']:.3f} [{u['mean_ci_low']:.3f}, "
                     f"{u['mean_ci_high']:.3f}] | {u['iqm']:.3f} [{u['iqm_ci_low']:.3f}, {u['iqm_ci_high']:.3f}] | "
                     f"{per_run} | {du} | {poi} | {100 * p['mean']:.2f} [{100 * p['mean_ci_low']:.2f}, "
                     f"{100 * p['mean_ci_high']:.2f}] | {dp} |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("folder", type=Path, help="an evaluate.py output folder (its results.json)")
    ap.add_argument("--reference", default="sensorless_pi")
    ap.add_argument("--group", choices=("held_out", "validation", "all"), default="held_out")
    ap.add_argument("--n-resamples", type=int, default=N_RESAMPLES)
    args = ap.parse_args(argv)
    path = args.folder / "results.json"
    try:
        records = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        ap.error(f"{path}: cannot read the evaluation's records ({exc})")
    if args.n_resamples < 1:
        ap.error(f"--n-resamples must be >= 1, got {args.n_resamples}")
    try:
        rep = report(records, args.reference, None if args.group == "all" else args.group, args.n_resamples)
    except ValueError as exc:
        ap.error(str(exc))
    md = markdown(rep)
    write_json(args.folder / "seeds.json", rep)
    write_text(args.folder / "seeds.md", md)
    print(md, end="")
    return 0


if __name__ == "__main__":
    sys.exit(main())
