"""Acceptance checks and the markdown report of the estimator experiments.

The acceptance targets: experiment A's EKF speed RMSE after 0.5 s within 0.5 % of the maximum speed and
its T_L RMSE within 2 % of the maximum |T_L|, the adhesion force within 5 % over the last second of each
rail segment, experiment B's speed estimate back within 0.2 rad/s of the truth within 1 s of each
reversal, and the EKF's speed and T_L RMSE within 1.5x sqrt(PCRLB) on A (``estimator_bounds``).

``acceptance(summary)`` measures them on a summary built by
``railgym.experiments.estimators.build_summary``; ``report(summary)`` is the short markdown text that
``python evaluate.py estimators`` prints.
"""

from __future__ import annotations

from railgym.experiments.estimator_metrics import STATES, UNITS

B_SPEED_LIMIT = 0.2  # rad/s
PCRLB_RATIO_LIMIT = 1.5
B_SETTLE_LIMIT = 1.0  # s


def acceptance(summary: dict) -> dict:
    """The acceptance numbers, measured (plus extra checks, marked ``target: False``)."""
    a = summary["A"]["ekf"]
    w, tl = a["omega_m"], a["T_L"]
    seg = max(s["max_rel_error_last_second"] for s in summary["A"]["segments"])
    rev = summary["B"]["reversals"]

    def worst(key):
        vals = [r[key] for r in rev]
        return None if not vals or any(v is None for v in vals) else max(vals)

    def check(value, limit, unit, definition, target=True):
        ok = value is not None and value <= limit
        return {"value": value, "limit": limit, "pass": bool(ok), "unit": unit, "definition": definition,
                "target": target}

    out = {
        "A_speed_rmse": check(w["rmse_converged"], 0.005 * w["scale"], "rad/s",
                              "EKF speed RMSE after 0.5 s <= 0.5 % of the maximum speed"),
        "A_T_L_rmse": check(tl["rmse_converged"], 0.02 * tl["scale"], "N m",
                            "EKF T_L RMSE after 0.5 s (vs the sample-average load torque) <= 2 % of max |T_L|"),
        "A_F_a_last_second": check(seg, 0.05, "-", "worst |F_hat - F| / |F| over the last second of each rail "
                                   "segment (F the sample-average adhesion force) <= 5 %"),
        "B_speed_error_settling": check(worst("estimate_settle_s"), B_SETTLE_LIMIT, "s",
                                        "after each reversal |omega_hat - omega| stays below 0.2 rad/s within 1 s"),
        "B_speed_tracking_settling": check(worst("tracking_settle_s"), B_SETTLE_LIMIT, "s",
                                           "extra: after each reversal |omega_ref - omega| stays below 0.2 rad/s "
                                           "within 1 s (the sensorless loop itself)", target=False),
    }
    if "bounds" in summary:
        bd = summary["bounds"]["A_plant"]["ekf"]["ratio"]
        out["A_pcrlb_ratio"] = check(max(bd["omega_m"], bd["T_L"]), PCRLB_RATIO_LIMIT, "-",
                                     "experiment A (real plant, cold start): the larger of the EKF's speed and "
                                     "T_L RMSE / sqrt(PCRLB) after 0.5 s <= 1.5")
        bm = summary["bounds"]["A_model"]["ekf"]["ratio"]
        out["A_model_pcrlb_ratio"] = check(max(bm["omega_m"], bm["T_L"]), PCRLB_RATIO_LIMIT, "-",
                                           "extra: the same on the filters' own model (truth = model)",
                                           target=False)
    return out


def sweep_acceptance(sw: dict) -> dict:
    """The divergence sweep's targets: every run converged within 1 s of its start and of each reset,
    none diverged for more than 0.5 s."""
    def check(value, limit, unit, definition):
        return {"value": value, "limit": limit, "pass": bool(value is not None and value <= limit), "unit": unit,
                "definition": definition, "target": True}

    return {"sweep_time_to_converge": check(sw["worst_time_to_converge_s"], 1.0, "s",
                                            f"worst time to converge after the start or a reset, {sw['n_runs']} "
                                            "runs (R_r, R_s -30..+30 %, cold and warm, health monitor on)"),
            "sweep_diverged": check(sw["worst_longest_diverged_s"], 0.5, "s",
                                    "longest diverged stretch of any run of the sweep")}


def _fmt(v, spec=".3g"):
    return "n/a" if v is None else format(v, spec)


def report(summary: dict) -> str:
    """A short markdown report: RMSE table, run-time table, robustness, acceptance checks."""
    a, b, c, d = summary["A"], summary["B"], summary["C"], summary["D"]
    cols = (("A EKF", a["ekf"]), ("C UKF", c["ukf"]), ("A EKF Euler", a["ekf_euler"]),
            ("A torque steps EKF", a["torque_steps"]["ekf"]), ("B low speed EKF", b["ekf"]))
    lines = ["### RMSE after 0.5 s (T_L, F_a against the sample-average truth); convergence time [s]", "",
             "B (low speed): RMSE over the whole run after 0.5 s, reversal transients included; steady parts "
             "in brackets [ ].", "",
             "| state | unit | " + " | ".join(n for n, _ in cols) + " |", "|---|---|" + "---|" * len(cols)]
    for s, unit in zip(STATES, UNITS, strict=True):
        cells = [f"{_fmt(m[s]['rmse_converged'])} ({_fmt(m[s]['convergence_time_s'], '.3f')})"
                 + (f" [{_fmt(m[s]['rmse_steady'])}]" if "rmse_steady" in m[s] else "") for _, m in cols]
        lines.append(f"| {s} | {unit} | " + " | ".join(cells) + " |")
    n = c["n_steps"]
    lines += ["", f"### Run time, {n:,} steps of 1 ms (Table 3; paper: Matlab, hardware unknown)", "",
              "| estimator | railgym [s] | us/step | paper [s] |", "|---|---|---|---|"]
    for name, key, paper in (("EKF (railgym)", "ekf", 2.6), ("UKF (railgym)", "ukf", 9.2)):
        rt = c[key]["runtime_s"]
        lines.append(f"| {name} | {rt:.4f} | {rt / n * 1e6:.2f} | {paper} |")
    for key in ("filterpy_ekf", "filterpy_ukf"):
        fp = c[key]
        if fp is None:
            lines.append(f"| {key} | not installed | | |")
        else:
            note = "" if fp["steps_timed"] == n else f" (timed on {fp['steps_timed']} steps, scaled)"
            lines.append(f"| {key.replace('_', ' ')} {c['filterpy_version']}{note} | {fp['runtime_s']:.3f} | "
                         f"{fp['us_per_step']:.1f} | |")
    lines += ["", "### D: robustness, RMSE: speed [rad/s] / T_L [N m] / F_a [N]", "",
              "A: after 0.5 s; B record: steady parts (without the first 1 s and 1.5 s after each reversal).", "",
              "| case | EKF A (warm) | UKF A (warm) | EKF B record | A cold start (x0 = 0): EKF, UKF |",
              "|---|---|---|---|---|"]
    for case in d["cases"]:
        cells = []
        for m, key in ((d["ekf"][case], "rmse_converged"), (d["ukf"][case], "rmse_converged"),
                       (d["low_speed_record"]["ekf"][case], "rmse_steady")):
            cells.append(" / ".join(_fmt(m[s][key]) for s in ("omega_m", "T_L", "F_a")))
        cold = [d["cold_start"][k][case] for k in ("ekf", "ukf")]
        cells.append(", ".join("diverged" if m["diverged"] else "converged" for m in cold))
        lines.append(f"| {case} | " + " | ".join(cells) + " |")
    if "bounds" in summary:
        lines += ["", "### RMSE / sqrt(PCRLB) after 0.5 s (Monte Carlo runs; 1 = efficient)", "",
                  "| case | runs | EKF speed | EKF T_L | UKF speed | UKF T_L | sqrt(PCRLB) speed [rad/s] | "
                  "sqrt(PCRLB) T_L [N m] |", "|---|---|---|---|---|---|---|---|"]
        for case, c in summary["bounds"].items():
            e, u, sb = c["ekf"]["ratio"], c["ukf"]["ratio"], c["sqrt_pcrlb_converged"]
            lines.append(f"| {case} | {c['n_runs']} | {e['omega_m']:.3f} | {e['T_L']:.3f} | {u['omega_m']:.3f} | "
                         f"{u['T_L']:.3f} | {sb['omega_m']:.3g} | {sb['T_L']:.3g} |")
    if "sweep" in summary:
        sw, nb = summary["sweep"], summary["sweep"]["without_health"]
        lines += ["", f"### Divergence sweep: {sw['n_runs']} runs, {sw['duration_s']:g} s of A's inputs "
                  "(R_r, R_s -30..+30 %, cold / warm, EKF / UKF / UKF redraw)", "",
                  "| | runs | not converged within 1 s | diverged > 0.5 s | worst time to converge [s] | "
                  "longest diverged [s] | runs with resets | resets |", "|---|---|---|---|---|---|---|---|"]
        for name, r in (("health monitor", sw), ("EKF without it", nb)):
            lines.append(f"| {name} | {r['n_runs']} | {r['not_converged_within_1s']} | {r['diverged_over_0.5s']} | "
                         f"{_fmt(r['worst_time_to_converge_s'])} | {r['worst_longest_diverged_s']:.3g} | "
                         f"{r['runs_with_resets']} | {r['total_resets']} |")
    eb = a["euler_bias"]
    lines += ["", f"Euler as printed: mean error after 0.5 s T_L {eb['T_L_nm']:+.1f} N m, speed "
                  f"{eb['omega_m_rad_s']:+.2f} rad/s (rk4: {eb['rk4_T_L_nm']:+.3f} N m, "
                  f"{eb['rk4_omega_m_rad_s']:+.4f} rad/s).",
              "", "### Acceptance", "", "| check | measured | limit | pass |", "|---|---|---|---|"]
    for name, chk in summary["acceptance"].items():
        tag = "" if chk["target"] else " (extra)"
        lines.append(f"| {name}{tag} | {_fmt(chk['value'], '.4g')} {chk['unit']} | {chk['limit']:.4g} {chk['unit']} | "
                     f"{'PASS' if chk['pass'] else 'FAIL'} |")
    return "\n".join(lines)
