"""The re-adhesion benchmark: controllers x scenarios x seeds, the same env and metrics for all.

Run by ``python evaluate.py`` (the default job). Each episode uses the ``traction`` preset with the EKF
in the loop (sensorless drive), ``control_period = 0.01`` and no runaway-slip termination, so every
controller is measured over the whole scenario (railgym.evaluation documents the metrics). Held-out
scenarios are ``random:N`` with N < 100000, which training (scenario ``random``) never draws; ``random``
alone is a validation scenario drawn from the training distribution with the episode's seed.

Controllers come as *factories* (the library never imports the application): objects with ``label``,
``env_kwargs`` (the env options the controller needs), ``information`` (``sensorless``, ``ground_speed``
or ``privileged``) and ``__call__(env) -> controller`` (the predictor protocol). ``agents.registry``
provides them for the shipped controllers, saved SB3 policies and user classes.

Outputs in ``out``: ``results.json`` (a list of episode records), ``results.csv``, ``results.md`` (tables
and a legend), ``summary.json`` (per controller: means over the held-out scenarios, ``paper``, the
validation scenarios and all; interval estimates; paired differences against the reference; headroom to
the ceiling; traction lost and time past the peak by phase) and figures: ``utilisation.png``, ``intervals.png``,
``phases.png``, and per figure scenario ``creepage_<scenario>.png`` and ``operating_points_<scenario>.png``.
"""

from __future__ import annotations

import time
import zlib
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from railgym.experiments import statistics
from railgym.experiments.executors import EpisodeJob, auto_batch_size, execute
from railgym.experiments.phases import PHASES
from railgym.io import save_figure, write_csv_records, write_json, write_text
from railgym.scenarios import HELD_OUT_SEEDS

DEFAULT_SCENARIOS = ("paper", "random:0", "random:1", "random:2")
NAMED_FULL = ("paper", "dry", "wet", "low", "very_low", "dry_to_very_low", "leaves", "oil")
FULL_HELD_OUT = 200
FULL_SCENARIOS = NAMED_FULL + tuple(f"random:{k}" for k in range(FULL_HELD_OUT))
FULL_NAMED_SEEDS = (0, 1, 2)
BASE_ENV = {"preset": "traction", "estimator": "ekf", "control_period": 0.01, "max_creepage": None}
METRICS = ("utilisation", "time_past_peak_frac", "max_creepage", "recovery_time_s", "traction_lost_ns",
           "wear_energy_j", "torque_rms_nm", "torque_rate_rms_nmps", "adhesion_force_rmse_n")
INTERVAL_METRICS = {"utilisation": True, "time_past_peak_frac": False}  # metric -> higher is better
PAIRED_REFERENCE = "sensorless_pi"
CEILING = "oracle_ceiling"
INFORMATION_ORDER = ("sensorless", "ground_speed", "privileged")
INFORMATION_LABEL = {"sensorless": "sensorless (estimator only)", "ground_speed": "ground-speed sensor",
                     "privileged": "privileged (truth)"}
MAX_AUTO_FIGURE_SCENARIOS = 12
#: Fixed colours, so that a controller looks the same in every figure whatever the run's list.
COLOURS = {"no_control": "#7f7f7f", "creep_pi": "#1f77b4", "sensorless_pi": "#d62728", "pattern": "#9467bd",
           "rl_residual": "#2ca02c", "rl_residual_shielded": "#006400", "rl_scratch": "#17becf",
           "adaptive_creep": "#ff7f0e", "oracle_ceiling": "#000000"}
_EXTRA_COLOURS = ("#8c564b", "#e377c2", "#bcbd22", "#17becf", "#aec7e8", "#98df8a", "#ffbb78", "#c5b0d5")

LEGEND = """
Legend: utilisation eta = delivered / achievable traction over the episode (achievable = min(demand, the
drive's steady-state torque capability at the vehicle's speed, the adhesion peak); 1 is the limit).
"past peak" = share of the time with the creepage right of the adhesion peak. "max creepage" = the
largest creepage. "recovery" = mean time [s] from an adhesion drop (the peak force falls by >= 20 % within
0.5 s) to recovery (creepage back left of the peak and F_mean >= 0.9 F_target for 0.2 s); a drop never
recovered from counts the rest of the episode, so a recovery time equal to the time left after the drop
(e.g. 15.00 s on paper's very-low segment at 20 s) means the controller never recovered ("unrecov." counts
such drops); 0.00 = no drop in the scenario. "wear" = sum of F_a x slip speed x dt over both wheels.
"F_a RMSE" = RMS error of the estimated adhesion force. Held-out = random:N with N < 100000 (never used in
training or tuning); validation = random:N with N >= 100000. CI = 95 % stratified bootstrap confidence
interval of the mean over episodes (strata = scenario families); IQM = interquartile mean. P(A>B) = share
of paired episodes in which A is better (ties count one half).
"""


# ---------------------------------------------------------------------------------------------------------
# Scenarios and jobs


def scenario_group(scenario: str) -> str | None:
    """'held_out' for random:N with N < HELD_OUT_SEEDS (never trained or tuned on), 'validation' for the
    training distribution's random:N >= HELD_OUT_SEEDS, None for a named or file scenario."""
    if not scenario.startswith("random:") or not scenario[7:].isdigit():
        return None
    return "held_out" if int(scenario[7:]) < HELD_OUT_SEEDS else "validation"


_random_group = scenario_group  # the former private name


def family(scenario: str) -> str:
    """The stratum of a scenario for the bootstrap: every random:N is one family, any other its own."""
    return "random" if scenario.startswith("random:") else scenario


def resolve_scenarios(specs: Sequence, seeds: Sequence[int]) -> list[tuple[object, int]]:
    """(Scenario, seed) pairs of a run. ``random`` becomes, per seed, the validation scenario random:N
    with N drawn from a generator seeded by the seed (reproducible, never held out)."""
    from railgym.scenarios import get_scenario, random_scenario

    out = []
    for spec in specs:
        if isinstance(spec, str) and spec == "random":
            for seed in seeds:
                n = int(np.random.default_rng(seed).integers(HELD_OUT_SEEDS, 2**31 - 1))
                out.append((random_scenario(n), seed))
        else:
            scen = get_scenario(spec)
            out.extend((scen, seed) for seed in seeds)
    return out


def make_jobs(labels: Sequence[str], pairs: Sequence[tuple[object, int]], episodes: int = 1,
              figure_scenarios: set | None = None) -> list[EpisodeJob]:
    """One job per controller, (scenario, seed) pair and episode (episode e uses seed + 1000 e). The first
    episode of each controller and figure scenario keeps its trace."""
    jobs = []
    kept = set()
    for c in labels:
        for scen, seed in pairs:
            for e in range(episodes):
                keep = (figure_scenarios is None or scen.name in figure_scenarios) and (c, scen.name) not in kept
                kept.add((c, scen.name)) if keep else None
                jobs.append(EpisodeJob(len(jobs), c, scen, int(seed) + 1000 * e, keep))
    return jobs


def default_figure_scenarios(names: Sequence[str]) -> list[str]:
    """Figures for every scenario of a run with at most MAX_AUTO_FIGURE_SCENARIOS scenarios; otherwise for
    every named or file scenario and the first three random ones."""
    names = list(dict.fromkeys(names))
    if len(names) <= MAX_AUTO_FIGURE_SCENARIOS:
        return names
    return [s for s in names if not s.startswith("random:")] + [s for s in names if s.startswith("random:")][:3]


# ---------------------------------------------------------------------------------------------------------
# The run


def run(factories, scenarios, seeds, out="out/benchmark", episodes: int = 1, progress: bool = True,
        backend: str = "serial", jobs: int = 1, reference: str = PAIRED_REFERENCE, figure_scenarios=None,
        named_seeds=None, n_resamples: int = statistics.N_RESAMPLES, **backend_options) -> dict:
    """Benchmark ``factories`` (controller factories, see the module doc) on ``scenarios`` x ``seeds``.

    ``named_seeds``: seeds for the named and file scenarios if they differ from ``seeds`` (``--full``
    runs 200 random scenarios on seed 0 and the named ones on three seeds). ``figure_scenarios``: the
    scenario names that get figures (default :func:`default_figure_scenarios`). ``backend``/``jobs``:
    :func:`railgym.experiments.executors.execute`. Returns the records, the summary and the markdown.
    """
    factories = list(factories)
    bad = [f for f in factories if not (callable(f) and isinstance(getattr(f, "label", None), str))]
    if bad:
        raise TypeError(f"controllers must be controller factories (label, env_kwargs, information, __call__(env)), "
                        f"e.g. agents.registry.factory(name); got {bad!r}")
    labels = [f.label for f in factories]
    if len(set(labels)) != len(labels):
        raise ValueError(f"controller labels must be unique, got {labels}")
    if isinstance(episodes, bool) or not isinstance(episodes, int) or episodes < 1:
        raise ValueError(f"episodes must be an integer >= 1, got {episodes!r}")
    out = Path(out)
    pairs = []
    for spec in scenarios:
        is_random = isinstance(spec, str) and spec.startswith("random")
        pairs += resolve_scenarios([spec], seeds if is_random or named_seeds is None else named_seeds)
    order = list(dict.fromkeys(scen.name for scen, _ in pairs))
    fig_names = default_figure_scenarios(order) if figure_scenarios is None else list(figure_scenarios)
    job_list = make_jobs(labels, pairs, episodes, set(fig_names))
    by_label = {f.label: f for f in factories}
    out.mkdir(parents=True, exist_ok=True)
    from railgym.envs.readhesion import compile_kernels

    compile_kernels(**BASE_ENV)  # so that the progress bar's rate (and ETA) counts episodes, not compilation
    bar = _progress(len(job_list), progress)
    records: list[dict | None] = [None] * len(job_list)
    keep: dict[tuple[str, str], tuple[dict, dict]] = {}
    t0 = time.perf_counter()
    if backend_options.get("batch_size") is None:  # the size execute() would choose, so that the summary names it
        backend_options["batch_size"] = auto_batch_size(len(job_list), jobs)
    for index, rec, trace in execute(job_list, by_label, BASE_ENV, backend=backend, n_jobs=jobs, **backend_options):
        records[index] = rec
        if trace is not None:
            keep[(rec["controller"], rec["scenario"])] = (rec, trace)
        if bar is not None:
            bar.update(1)
            bar.set_postfix_str(f"{rec['controller']} {rec['scenario']} eta={rec['utilisation']:.3f}")
    if bar is not None:
        bar.close()
    wall = time.perf_counter() - t0
    write_json(out / "results.json", records)  # the records first: nothing is lost if a report step fails
    write_csv_records(out / "results.csv", records)
    info = {f.label: f.information for f in factories}
    summary = summarise(records, labels, n_resamples=n_resamples)
    paired = paired_differences(records, labels, reference, n_resamples=n_resamples)
    headroom = headroom_to_ceiling(records, labels, n_resamples=n_resamples)
    summary["paired_vs_" + reference] = paired
    summary["headroom_to_" + CEILING] = headroom
    summary["information"] = info
    summary["phases"] = phase_summary(records, labels)
    summary["wall_time_s"] = wall
    summary["n_episodes"] = len(records)
    summary["backend"] = {"name": backend, "jobs": jobs, "batch_size": backend_options["batch_size"]}
    table = markdown_report(records, labels, order, summary, reference)
    write_text(out / "results.md", table)
    write_json(out / "summary.json", summary)
    figures(out, records, keep, labels, order, info, summary, fig_names)
    return {"records": records, "summary": summary, "table": table, "figure_scenarios": fig_names}


def _progress(total: int, enabled: bool):
    try:
        from tqdm import tqdm
    except ImportError:  # pragma: no cover - tqdm comes with the rl extra
        return None
    return tqdm(total=total, desc="benchmark", unit="ep", disable=not enabled)


# ---------------------------------------------------------------------------------------------------------
# Statistics over the records


def _mean(records, key):
    vals = [r[key] for r in records if r.get(key) is not None and np.isfinite(r[key])]
    return float(np.mean(vals)) if vals else float("nan")


def _groups(rc: list[dict]) -> dict[str, list[dict]]:
    g = {"paper": [r for r in rc if r["scenario"] == "paper"]}
    for group in ("held_out", "validation"):
        rg = [r for r in rc if scenario_group(r["scenario"]) == group]
        if rg or group == "held_out":
            g[group] = rg
    g["all"] = rc
    return g


def summarise(records: list[dict], controllers, n_resamples: int = statistics.N_RESAMPLES) -> dict:
    """Per controller and group (paper, held_out, validation, all): the mean of every metric, and under
    ``intervals`` the mean, IQM and stratified bootstrap CI of utilisation and time past the peak."""
    out = {}
    for c in controllers:
        rc = [r for r in records if r["controller"] == c]
        groups = _groups(rc)
        out[c] = {g: {m: _mean(rg, m) for m in METRICS} for g, rg in groups.items()}
        out[c]["intervals"] = {
            g: {m: statistics.describe([r[m] for r in rg], [family(r["scenario"]) for r in rg],
                                       n_resamples=n_resamples) for m in INTERVAL_METRICS}
            for g, rg in groups.items() if rg and g != "paper"}
    return out


def _pairs(records, a: str, b: str, group: str | None = "held_out") -> list[tuple[dict, dict]]:
    ref = {(r["scenario"], r["seed"]): r for r in records if r["controller"] == b
           and (group is None or scenario_group(r["scenario"]) == group)}
    return [(r, ref[(r["scenario"], r["seed"])]) for r in records
            if r["controller"] == a and (r["scenario"], r["seed"]) in ref]


def paired_differences(records: list[dict], controllers, reference: str = PAIRED_REFERENCE,
                       n_resamples: int = statistics.N_RESAMPLES) -> dict:
    """Per controller, (controller - reference) over the held-out episodes both ran (same scenario and
    seed): mean, standard error, 95 % CI and the probability of improvement, for utilisation and time past
    the peak (lower is better). Pairing removes the scenario-to-scenario spread, which is larger than the
    differences between good controllers."""
    out = {}
    for c in controllers:
        if c == reference:
            continue
        pairs = _pairs(records, c, reference)
        if len(pairs) < 2:
            continue
        entry = {"n_episodes": len(pairs)}
        strata = [family(a["scenario"]) for a, _ in pairs]
        for m, higher in INTERVAL_METRICS.items():
            entry[m] = statistics.paired_comparison([a[m] for a, _ in pairs], [b[m] for _, b in pairs], strata,
                                                    higher_is_better=higher, n_resamples=n_resamples)
            entry[m]["sd"] = float(np.std([a[m] - b[m] for a, b in pairs], ddof=1))
        out[c] = entry
    return out


def headroom_to_ceiling(records: list[dict], controllers, ceiling: str = CEILING,
                        n_resamples: int = statistics.N_RESAMPLES) -> dict:
    """Per controller, the ceiling's utilisation minus its own on the same episodes (held-out, and all
    episodes): mean with 95 % CI."""
    if ceiling not in controllers:
        return {}
    out = {}
    for c in controllers:
        if c == ceiling:
            continue
        entry = {}
        for group, key in (("held_out", "held_out"), (None, "all")):
            pairs = _pairs(records, ceiling, c, group)
            if len(pairs) >= 2:
                cmp = statistics.paired_comparison([a["utilisation"] for a, _ in pairs],
                                                   [b["utilisation"] for _, b in pairs],
                                                   [family(a["scenario"]) for a, _ in pairs], n_resamples=n_resamples)
                entry[key] = {k: cmp[k] for k in ("n_episodes", "mean", "ci_low", "ci_high")}
        if entry:
            out[c] = entry
    return out


def phase_summary(records: list[dict], controllers) -> dict:
    """Per controller and group (held_out, all): the mean traction lost per episode in each phase [N s] and
    each phase's share of the total; and the mean share of the episode time spent past the peak in each
    phase (``past_peak_frac``; the phases sum to the mean time past the peak)."""
    out = {}
    for c in controllers:
        rc = [r for r in records if r["controller"] == c]
        out[c] = {}
        for group, rg in (("held_out", [r for r in rc if scenario_group(r["scenario"]) == "held_out"]), ("all", rc)):
            if not rg:
                continue
            lost = {p: _mean(rg, f"traction_lost_{p}_ns") for p in PHASES}
            total = sum(lost.values())
            out[c][group] = {"traction_lost_ns": lost,
                             "share": {p: (v / total if total > 0 else 0.0) for p, v in lost.items()}}
            if all(f"past_peak_{p}_s" in r for r in rg for p in PHASES):  # records from before the split lack it
                out[c][group]["past_peak_frac"] = {
                    p: float(np.mean([r[f"past_peak_{p}_s"] / r["duration_s"] for r in rg])) for p in PHASES}
    return out


# ---------------------------------------------------------------------------------------------------------
# Tables


def _ordered(controllers, info: dict) -> list[str]:
    return sorted(controllers, key=lambda c: (INFORMATION_ORDER.index(info.get(c, "sensorless")),
                                              list(controllers).index(c)))


def markdown_table(records: list[dict], controllers, scenarios) -> str:
    """Mean per controller and scenario, with held-out and validation means."""
    lines = ["| controller | scenario | episodes | utilisation | time past peak | max creepage | recovery [s] | "
             "unrecov. | wear [MJ] | F_a RMSE [N] |", "|---|---|---|---|---|---|---|---|---|---|"]

    def row(c, label, rs):
        return (f"| {c} | {label} | {len(rs)} | {_mean(rs, 'utilisation'):.3f} | "
                f"{100 * _mean(rs, 'time_past_peak_frac'):.1f} % | {_mean(rs, 'max_creepage'):.3f} | "
                f"{_mean(rs, 'recovery_time_s'):.2f} | {sum(r.get('n_unrecovered_drops', 0) for r in rs)} | "
                f"{_mean(rs, 'wear_energy_j') / 1e6:.3f} | {_mean(rs, 'adhesion_force_rmse_n'):.0f} |")

    for c in controllers:
        rc = [r for r in records if r["controller"] == c]
        named = [s for s in scenarios if scenario_group(s) is None]
        for s in named:
            rs = [r for r in rc if r["scenario"] == s]
            if rs:
                lines.append(row(c, s, rs))
        for group, label in (("held_out", "held-out mean"), ("validation", "validation mean")):
            rg = [r for r in rc if scenario_group(r["scenario"]) == group]
            few = len({r["scenario"] for r in rg}) <= 8
            if few:  # list the random scenarios one by one when there are few
                for s in scenarios:
                    rs = [r for r in rg if r["scenario"] == s]
                    if rs:
                        lines.append(row(c, s, rs))
            if rg and len({r["scenario"] for r in rg}) > 1:
                lines.append(row(c, f"**{label}**", rg))
    return "\n".join(lines) + "\n"


def _ci(d: dict, scale: float = 1.0, fmt: str = ".3f") -> str:
    return (f"{scale * d['mean']:{fmt}} [{scale * d['ci_low']:{fmt}}, {scale * d['ci_high']:{fmt}}]"
            if d.get("n", d.get("n_episodes", 0)) else "-")


def interval_table(summary: dict, controllers, info: dict, group: str = "held_out") -> str:
    rows = [c for c in _ordered(controllers, info) if group in summary[c].get("intervals", {})]
    if not rows:
        return ""
    lines = ["", f"Interval estimates over the {group.replace('_', '-')} episodes (mean [95 % CI], IQM):", "",
             "| information | controller | episodes | utilisation | IQM | time past peak [%] | IQM [%] |",
             "|---|---|---|---|---|---|---|"]
    for c in rows:
        iv = summary[c]["intervals"][group]
        u, p = iv["utilisation"], iv["time_past_peak_frac"]
        lines.append(f"| {INFORMATION_LABEL[info.get(c, 'sensorless')]} | {c} | {u['n']} | {_ci(u)} | {u['iqm']:.3f} | "
                     f"{_ci(p, 100, '.2f')} | {100 * p['iqm']:.2f} |")
    return "\n".join(lines) + "\n"


def paired_table(paired: dict, reference: str = PAIRED_REFERENCE) -> str:
    if not paired:
        return ""
    lines = ["", f"Paired differences against {reference} over the held-out episodes both ran (mean [95 % CI], "
             "+- standard error; P = probability of improvement):", "",
             "| controller | episodes | utilisation | +- SE | P(better) | time past peak [points] | P(less) |",
             "|---|---|---|---|---|---|---|"]
    for c, e in paired.items():
        u, p = e["utilisation"], e["time_past_peak_frac"]
        lines.append(f"| {c} | {e['n_episodes']} | {u['mean']:+.4f} [{u['ci_low']:+.4f}, {u['ci_high']:+.4f}] | "
                     f"{u['se']:.4f} | {u['probability_of_improvement']:.2f} | "
                     f"{100 * p['mean']:+.2f} [{100 * p['ci_low']:+.2f}, {100 * p['ci_high']:+.2f}] | "
                     f"{p['probability_of_improvement']:.2f} |")
    return "\n".join(lines) + "\n"


def headroom_table(headroom: dict) -> str:
    if not headroom:
        return ""
    lines = ["", f"Headroom to the privileged ceiling ({CEILING} - controller, utilisation, same episodes; "
             "mean [95 % CI]):", "", "| controller | held-out | all episodes |", "|---|---|---|"]
    for c, e in headroom.items():
        cells = [_ci(e[k]) if k in e else "-" for k in ("held_out", "all")]
        lines.append(f"| {c} | {cells[0]} | {cells[1]} |")
    return "\n".join(lines) + "\n"


def phase_table(phases: dict, controllers) -> str:
    header = ["| controller | " + " | ".join(PHASES) + " | total |", "|---" * (len(PHASES) + 2) + "|"]
    lines = ["", "Traction lost by phase (mean per episode [kN s], and share of the total), over "
             "the held-out episodes (all episodes where none is held out):", "", *header]
    past_rows = []
    for c in controllers:
        e = phases.get(c, {})
        e = e.get("held_out", e.get("all"))
        if not e:
            continue
        total = sum(e["traction_lost_ns"].values())
        cells = [f"{e['traction_lost_ns'][p] / 1e3:.1f} ({100 * e['share'][p]:.0f} %)" for p in PHASES]
        lines.append(f"| {c} | " + " | ".join(cells) + f" | {total / 1e3:.1f} |")
        if "past_peak_frac" in e:
            f = e["past_peak_frac"]
            past_rows.append(f"| {c} | " + " | ".join(f"{100 * f[p]:.2f}" for p in PHASES)
                             + f" | {100 * sum(f.values()):.2f} |")
    if past_rows:
        lines += ["", "Time past the peak by phase (mean share of the episode time [%]; the phases sum to the "
                  "controller's time past the peak), same episodes:", "", *header, *past_rows]
    return "\n".join(lines) + "\n"


def markdown_report(records, controllers, scenarios, summary, reference=PAIRED_REFERENCE) -> str:
    info = summary.get("information", {})
    ordered = _ordered(controllers, info)
    text = markdown_table(records, ordered, scenarios)
    text += interval_table(summary, controllers, info, "held_out")
    text += paired_table(summary.get("paired_vs_" + reference, {}), reference)
    text += headroom_table(summary.get("headroom_to_" + CEILING, {}))
    text += phase_table(summary.get("phases", {}), ordered)
    return text + LEGEND


# ---------------------------------------------------------------------------------------------------------
# Figures


def colour(label: str) -> str:
    """The fixed colour of a controller (shipped ones by name, others by a hash of the label)."""
    if label in COLOURS:
        return COLOURS[label]
    return _EXTRA_COLOURS[zlib.crc32(label.encode()) % len(_EXTRA_COLOURS)]


def _slug(name: str) -> str:
    return "".join(ch if ch.isalnum() or ch in "-_" else "_" for ch in name)


def figures(out: Path, records, keep: dict, controllers, scenarios, info, summary, fig_scenarios) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ordered = _ordered(controllers, info)
    _utilisation_figure(plt, out, records, ordered, scenarios)
    _interval_figure(plt, out, summary, ordered, info)
    _phase_figure(plt, out, summary.get("phases", {}), ordered)
    for s in fig_scenarios:
        eps = [(c, keep[(c, s)]) for c in ordered if (c, s) in keep]
        if eps:
            _creepage_figure(plt, out, s, eps)
            _operating_points_figure(plt, out, s, eps)


def _utilisation_figure(plt, out, records, controllers, scenarios) -> None:
    """Utilisation per controller: each named scenario, and the held-out / validation means with CI bars."""
    cols = [s for s in scenarios if scenario_group(s) is None]
    for group, label in (("held_out", "held-out mean"), ("validation", "validation mean")):
        if any(scenario_group(r["scenario"]) == group for r in records):
            cols.append(label)
    fig, ax = plt.subplots(figsize=(max(7.0, 0.25 * len(cols) * len(controllers) + 2), 4))
    width = 0.8 / len(controllers)
    x = np.arange(len(cols))
    for k, c in enumerate(controllers):
        vals, err = [], [[], []]
        for s in cols:
            group = {"held-out mean": "held_out", "validation mean": "validation"}.get(s)
            rs = [r for r in records if r["controller"] == c and (
                scenario_group(r["scenario"]) == group if group else r["scenario"] == s)]
            v = np.array([r["utilisation"] for r in rs])
            m = float(v.mean()) if v.size else float("nan")
            ci = statistics.bootstrap_ci(v, n_resamples=1000) if v.size > 1 else None
            vals.append(m)
            err[0].append(m - ci.low if ci else 0.0)
            err[1].append(ci.high - m if ci else 0.0)
        ax.bar(x + k * width - 0.4 + width / 2, vals, width, yerr=err, capsize=2, label=c, color=colour(c))
    ax.axhline(1.0, color="k", lw=0.8)
    ax.set_xticks(x, cols, rotation=30, ha="right")
    ax.set(ylabel="adhesion utilisation eta", ylim=(0, 1.05),
           title="Utilisation per controller and scenario (traction, EKF; bars: 95 % CI over episodes)")
    ax.legend(fontsize=8, ncol=min(len(controllers), 4), loc="lower left")
    ax.grid(axis="y", alpha=0.3)
    save_figure(fig, out / "utilisation.png")
    plt.close(fig)


def _interval_figure(plt, out, summary, controllers, info) -> None:
    """One row per controller: mean with its 95 % CI (and the IQM) for utilisation and time past the peak."""
    group = "held_out" if any("held_out" in summary[c].get("intervals", {}) and
                              summary[c]["intervals"]["held_out"]["utilisation"]["n"] for c in controllers) else "all"
    rows = [c for c in controllers if summary[c].get("intervals", {}).get(group)]
    if not rows:
        return
    fig, axes = plt.subplots(1, 2, figsize=(10, 0.45 * len(rows) + 1.4), sharey=True)
    y = np.arange(len(rows))[::-1]
    for ax, (m, scale, xlabel) in zip(axes, (("utilisation", 1.0, "utilisation eta"),
                                             ("time_past_peak_frac", 100.0, "time past the peak [%]")), strict=True):
        for yi, c in zip(y, rows, strict=True):
            d = summary[c]["intervals"][group][m]
            ax.errorbar([scale * d["mean"]], [yi], xerr=[[scale * (d["mean"] - d["ci_low"])],
                                                         [scale * (d["ci_high"] - d["mean"])]],
                        fmt="o", color=colour(c), capsize=4)
            ax.plot([scale * d["iqm"]], [yi], "x", color=colour(c))
        ax.set(xlabel=xlabel)
        ax.grid(axis="x", alpha=0.3)
    axes[0].set_yticks(y, [f"{c} ({info.get(c, 'sensorless').replace('_', ' ')})" for c in rows])
    fig.suptitle(f"{group.replace('_', '-')} episodes: mean (o) with 95 % stratified bootstrap CI, IQM (x)")
    save_figure(fig, out / "intervals.png")
    plt.close(fig)


def _phase_figure(plt, out, phases, controllers) -> None:
    """Stacked bars: mean traction lost per episode, split by phase, per controller."""
    rows = [c for c in controllers if phases.get(c)]
    if not rows:
        return
    group = "held_out" if all("held_out" in phases[c] for c in rows) else "all"
    fig, ax = plt.subplots(figsize=(max(6.0, 1.1 * len(rows) + 2), 4))
    bottom = np.zeros(len(rows))
    shades = {"startup": "#c6dbef", "steady": "#6baed6", "after_drop": "#d62728", "after_rise": "#fdae6b"}
    for p in PHASES:
        v = np.array([phases[c][group]["traction_lost_ns"][p] / 1e3 for c in rows])
        ax.bar(rows, v, bottom=bottom, label=p.replace("_", " "), color=shades[p], edgecolor="k", lw=0.4)
        bottom += v
    ax.set_yscale("symlog", linthresh=10.0)
    ax.set(ylabel="traction lost per episode [kN s] (symlog)",
           title=f"Where traction is lost ({group.replace('_', '-')} episodes)")
    ax.tick_params(axis="x", rotation=20)
    ax.legend(fontsize=8)
    ax.grid(axis="y", alpha=0.3)
    save_figure(fig, out / "phases.png")
    plt.close(fig)


def _creepage_figure(plt, out, scenario, eps) -> None:
    """Creepage against the peak creepage over time, one row per controller."""
    fig, axes = plt.subplots(len(eps), 1, figsize=(9, 1.6 * len(eps) + 0.8), sharex=True, squeeze=False)
    for ax, (c, (rec, tr)) in zip(axes[:, 0], eps, strict=True):
        ax.plot(tr["time_s"], np.maximum(np.abs(tr["creepage"]), 1e-4), lw=0.8, color=colour(c), label="creepage")
        ax.plot(tr["time_s"], tr["peak_creepage"], "k--", lw=0.8, label="peak creepage")
        ax.set(yscale="log", ylim=(1e-3, max(3.0, 1.5 * float(np.max(np.abs(tr["creepage"]))))))
        ax.set_ylabel(c, fontsize=8)
        ax.text(0.99, 0.9, f"eta {rec['utilisation']:.3f}, past peak {100 * rec['time_past_peak_frac']:.1f} %",
                transform=ax.transAxes, ha="right", va="top", fontsize=7)
    axes[0, 0].legend(fontsize=7, loc="upper left")
    seed = eps[0][1][0]["seed"]
    axes[0, 0].set_title(f"scenario {scenario}, seed {seed}: creepage (log) against the adhesion peak's")
    axes[-1, 0].set_xlabel("time [s]")
    save_figure(fig, out / f"creepage_{_slug(scenario)}.png")
    plt.close(fig)


def _operating_points_figure(plt, out, scenario, eps) -> None:
    """Operating points relative to the adhesion peak: creepage / peak creepage (log) against F_a / F_peak.
    Every controller is drawn as its median point with 10-90 % whiskers (no cloud hides another), on one
    log axis spanning all of them; the peak is at (1, 1)."""
    fig, ax = plt.subplots(figsize=(7.5, 4.5))
    lo = 1.0
    hi = 1.0
    for k, (c, (_, tr)) in enumerate(eps):
        m = tr["time_s"] > 1.0
        if not m.any():
            continue
        x = np.maximum(np.abs(tr["creepage"][m]) / np.maximum(tr["peak_creepage"][m], 1e-6), 1e-3)
        y = tr["adhesion_force_n"][m] / np.maximum(tr["peak_force_n"][m], 1.0)
        xq = np.quantile(x, [0.1, 0.5, 0.9])
        yq = np.quantile(y, [0.1, 0.5, 0.9])
        lo, hi = min(lo, xq[0]), max(hi, xq[2])
        ax.errorbar([xq[1]], [yq[1]], xerr=[[xq[1] - xq[0]], [xq[2] - xq[1]]], yerr=[[yq[1] - yq[0]], [yq[2] - yq[1]]],
                    fmt="o", color=colour(c), capsize=3, label=c, zorder=3 + k)
    ax.axvline(1.0, color="k", lw=0.8, ls="--")
    ax.axhline(1.0, color="k", lw=0.8, ls=":")
    ax.set(xscale="log", xlim=(lo / 1.5, hi * 1.5), ylim=(0, 1.1), xlabel="creepage / peak creepage (log)",
           ylabel="F_a / F_peak", title=f"scenario {scenario}, seed {eps[0][1][0]['seed']}: operating points "
                                        "(median, 10-90 % whiskers)")
    ax.legend(fontsize=7, loc="lower right")
    ax.grid(alpha=0.3, which="both")
    save_figure(fig, out / f"operating_points_{_slug(scenario)}.png")
    plt.close(fig)
