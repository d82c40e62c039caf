"""The re-adhesion benchmark: every controller x scenarios x seeds, the same env and metrics for all.

Run by ``python evaluate.py`` (the default job). Each episode uses the ``traction`` preset with the EKF
in the loop (sensorless drive), ``control_period = 0.01`` and no runaway-slip termination, so every
controller is measured over the whole scenario (railgym.evaluation documents the metrics). Held-out
scenarios are ``random:N`` with N < 100000, which training (scenario ``random``) never draws.

Outputs in ``--out`` (default ``out/benchmark``): ``results.json`` (a list of episode records),
``results.csv``, ``results.md`` (mean per controller and scenario), ``summary.json`` (per controller over
the held-out scenarios and on ``paper``), and figures ``utilisation.png``, ``creepage_paper.png``,
``operating_points.png``.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from railgym.evaluation import Episode, run_episode
from railgym.io import save_figure, write_csv_records, write_json, write_text
from railgym.scenarios import HELD_OUT_SEEDS

DEFAULT_SCENARIOS = ("paper", "random:0", "random:1", "random:2")
FULL_SCENARIOS = ("paper", "dry_to_very_low", "leaves", "oil", "wet", "low", "very_low") + tuple(
    f"random:{k}" for k in range(8))
BASE_ENV = {"preset": "traction", "estimator": "ekf", "control_period": 0.01, "max_creepage": None}
METRICS = ("utilisation", "time_past_peak_frac", "max_creepage", "recovery_time_s", "traction_lost_ns",
           "wear_energy_j", "torque_rms_nm", "torque_rate_rms_nmps", "adhesion_force_rmse_n")


def run(controllers, scenarios, seeds, out="out/benchmark", episodes: int = 1, progress: bool = True,
        policy=None) -> dict:
    from agents.registry import env_kwargs_for, make_controller
    from railgym.envs.readhesion import ReAdhesionEnv
    from railgym.scenarios import get_scenario

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    scen_objs = [get_scenario(s) for s in scenarios]
    jobs = [(c, s, seed + 1000 * e) for c in controllers for s in scen_objs for seed in seeds for e in range(episodes)]
    try:
        from tqdm import tqdm

        bar = tqdm(total=len(jobs), desc="benchmark", unit="ep", disable=not progress)
    except ImportError:  # pragma: no cover - tqdm is a dependency of the rl extra
        bar = None
    records: list[dict] = []
    keep: dict[tuple[str, str], Episode] = {}
    t0 = time.perf_counter()
    envs: dict[str, object] = {}
    ctrls: dict[str, object] = {}
    for name, scen, seed in jobs:
        if name not in envs:
            envs[name] = ReAdhesionEnv(**BASE_ENV, **env_kwargs_for(name, policy))
            ctrls[name] = make_controller(name, envs[name], policy=policy)
        ep = run_episode(ctrls[name], envs[name], seed=seed, scenario=scen)
        rec = {"controller": name, **ep.record}
        records.append(rec)
        if (name, scen.name) not in keep:
            keep[(name, scen.name)] = ep
        if bar is not None:
            bar.update(1)
            bar.set_postfix_str(f"{name} {scen.name} eta={rec['utilisation']:.3f}")
    if bar is not None:
        bar.close()
    wall = time.perf_counter() - t0
    write_json(out / "results.json", records)
    write_csv_records(out / "results.csv", records)
    table = markdown_table(records, controllers, [s.name for s in scen_objs])
    paired = paired_differences(records, controllers)
    table += paired_table(paired)
    write_text(out / "results.md", table)
    summary = summarise(records, controllers)
    summary["paired_vs_" + PAIRED_REFERENCE] = paired
    summary["wall_time_s"] = wall
    summary["n_episodes"] = len(records)
    write_json(out / "summary.json", summary)
    figures(out, records, keep, controllers, [s.name for s in scen_objs])
    return {"records": records, "summary": summary, "table": table}


def _mean(records, key):
    vals = [r[key] for r in records if r.get(key) is not None and np.isfinite(r[key])]
    return float(np.mean(vals)) if vals else float("nan")


def _random_group(scenario: str) -> str | None:
    """'held_out' for random:N with N < HELD_OUT_SEEDS (never trained or tuned on), 'validation' for the
    training distribution's random:N >= HELD_OUT_SEEDS, None for a named scenario."""
    if not scenario.startswith("random:") or not scenario[7:].isdigit():
        return None
    return "held_out" if int(scenario[7:]) < HELD_OUT_SEEDS else "validation"


def summarise(records: list[dict], controllers) -> dict:
    out = {}
    for c in controllers:
        rc = [r for r in records if r["controller"] == c]
        paper = [r for r in rc if r["scenario"] == "paper"]
        out[c] = {"paper": {m: _mean(paper, m) for m in METRICS}}
        for group in ("held_out", "validation"):
            rg = [r for r in rc if _random_group(r["scenario"]) == group]
            if rg or group == "held_out":
                out[c][group] = {m: _mean(rg, m) for m in METRICS}
        out[c]["all"] = {m: _mean(rc, m) for m in METRICS}
    return out


PAIRED_REFERENCE = "sensorless_pi"


def paired_differences(records: list[dict], controllers, reference: str = PAIRED_REFERENCE) -> dict:
    """Per controller, the mean and standard error of (controller - reference) over the held-out episodes
    both ran (same scenario and seed): the paired comparison removes the scenario-to-scenario spread, which
    is larger than the differences between good controllers."""
    ref = {(r["scenario"], r["seed"]): r for r in records
           if r["controller"] == reference and _random_group(r["scenario"]) == "held_out"}
    out = {}
    for c in controllers:
        if c == reference:
            continue
        pairs = [(r, ref[(r["scenario"], r["seed"])]) for r in records
                 if r["controller"] == c and (r["scenario"], r["seed"]) in ref]
        if len(pairs) < 2:
            continue
        entry = {"n_episodes": len(pairs)}
        for m in ("utilisation", "time_past_peak_frac"):
            d = np.array([a[m] - b[m] for a, b in pairs], dtype=float)
            entry[m] = {"mean": float(d.mean()), "se": float(d.std(ddof=1) / np.sqrt(d.size))}
        out[c] = entry
    return out


def paired_table(paired: dict, reference: str = PAIRED_REFERENCE) -> str:
    if not paired:
        return ""
    lines = ["", f"Paired differences against {reference} over the held-out episodes both ran (mean +- standard "
             "error):", "", "| controller | episodes | utilisation | time past peak [points] |", "|---|---|---|---|"]
    for c, e in paired.items():
        u, p = e["utilisation"], e["time_past_peak_frac"]
        lines.append(f"| {c} | {e['n_episodes']} | {u['mean']:+.4f} +- {u['se']:.4f} | "
                     f"{100 * p['mean']:+.2f} +- {100 * p['se']:.2f} |")
    return "\n".join(lines) + "\n"


def markdown_table(records: list[dict], controllers, scenarios) -> str:
    lines = ["| controller | scenario | utilisation | time past peak | max creepage | recovery [s] | "
             "wear [MJ] | F_a RMSE [N] |", "|---|---|---|---|---|---|---|---|"]
    for c in controllers:
        for s in scenarios:
            rs = [r for r in records if r["controller"] == c and r["scenario"] == s]
            if not rs:
                continue
            lines.append(
                f"| {c} | {s} | {_mean(rs, 'utilisation'):.3f} | {100 * _mean(rs, 'time_past_peak_frac'):.1f} % | "
                f"{_mean(rs, 'max_creepage'):.3f} | {_mean(rs, 'recovery_time_s'):.2f} | "
                f"{_mean(rs, 'wear_energy_j') / 1e6:.3f} | {_mean(rs, 'adhesion_force_rmse_n'):.0f} |")
        for group, label in (("held_out", "held-out mean"), ("validation", "validation mean")):
            rg = [r for r in records if r["controller"] == c and _random_group(r["scenario"]) == group]
            if rg and len({r["scenario"] for r in rg}) > 1:
                lines.append(f"| {c} | **{label}** | {_mean(rg, 'utilisation'):.3f} | "
                             f"{100 * _mean(rg, 'time_past_peak_frac'):.1f} % | {_mean(rg, 'max_creepage'):.3f} | "
                             f"{_mean(rg, 'recovery_time_s'):.2f} | {_mean(rg, 'wear_energy_j') / 1e6:.3f} | "
                             f"{_mean(rg, 'adhesion_force_rmse_n'):.0f} |")
    return "\n".join(lines) + "\n"


def figures(out: Path, records, keep: dict, controllers, scenarios) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from railgym.physics.contact import CONDITIONS, peak, polach_force

    # 1. Utilisation per controller and scenario.
    fig, ax = plt.subplots(figsize=(max(7, 1.2 * len(scenarios) * len(controllers) / 3), 4))
    width = 0.8 / len(controllers)
    x = np.arange(len(scenarios))
    for k, c in enumerate(controllers):
        vals = [_mean([r for r in records if r["controller"] == c and r["scenario"] == s], "utilisation")
                for s in scenarios]
        ax.bar(x + k * width - 0.4 + width / 2, vals, width, label=c)
    ax.axhline(1.0, color="k", lw=0.8)
    ax.set_xticks(x, scenarios, rotation=30, ha="right")
    ax.set(ylabel="adhesion utilisation eta", title="Utilisation per controller and scenario (traction, EKF)")
    ax.legend(fontsize=8, ncol=len(controllers))
    ax.grid(axis="y", alpha=0.3)
    save_figure(fig, out / "utilisation.png")
    plt.close(fig)

    # 2. Creepage against the peak creepage over time, paper scenario.
    paper = [(c, keep[(c, "paper")]) for c in controllers if (c, "paper") in keep]
    if paper:
        fig, axes = plt.subplots(len(paper), 1, figsize=(9, 1.8 * len(paper) + 0.6), sharex=True, squeeze=False)
        for ax, (c, ep) in zip(axes[:, 0], paper, strict=True):
            tr = ep.trace
            ax.plot(tr["time_s"], tr["creepage"], lw=0.8, label="creepage")
            ax.plot(tr["time_s"], tr["peak_creepage"], "k--", lw=0.8, label="peak creepage")
            ax.set(ylabel=c, yscale="log", ylim=(1e-3, 3))
        axes[0, 0].legend(fontsize=7, loc="upper left")
        axes[0, 0].set_title("paper scenario (dry / wet / low / very low, 15 m/s): creepage vs the adhesion peak")
        axes[-1, 0].set_xlabel("time [s]")
        save_figure(fig, out / "creepage_paper.png")
        plt.close(fig)

        # 3. Operating points on the adhesion curves of the paper scenario.
        fig, axes = plt.subplots(1, 4, figsize=(15, 3.6))
        xi = np.linspace(0, 0.4, 400)
        for ax, (name, lo, hi) in zip(axes, [("dry", 0, 10), ("wet", 10, 20), ("low", 20, 30),
                                             ("very_low", 30, 35)], strict=True):
            ax.plot(xi, polach_force(xi, 15.0, CONDITIONS[name]) / 1e3, "k-", lw=1)
            xs, fs = peak(name, 15.0)
            ax.plot([xs], [fs / 1e3], "k^")
            for c, ep in paper:
                tr = ep.trace
                m = (tr["time_s"] > lo + 1.0) & (tr["time_s"] <= hi)
                ax.plot(tr["creepage"][m], tr["adhesion_force_n"][m] / 1e3, ".", ms=2, alpha=0.4, label=c)
            ax.set(title=name, xlabel="creepage", xlim=(0, 0.4))
        axes[0].set_ylabel("F_a per wheel [kN]")
        axes[-1].legend(fontsize=7, markerscale=4)
        save_figure(fig, out / "operating_points.png")
        plt.close(fig)
