"""Figures and CSV files of the estimator experiments (``railgym.experiments.estimators``).

One PNG per group of the paper's figures (file names in ``FIGURES``); time axes in seconds; truth in
black, EKF blue, UKF orange, the Euler EKF red. T_L and F_a truth is the sample average.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from railgym.experiments.estimator_metrics import STATES, UNITS
from railgym.io import save_figure, write_csv_columns, write_csv_records
from railgym.physics.contact import CONDITIONS, peak, polach_force

FIGURES = {
    "fig03_adhesion_curves.png": "Fig. 3: adhesion force vs creepage per condition (15 m/s; 4.5 m/s with A's "
                                 "operating points)",
    "figA_currents.png": "Figs 4-5: stator currents, actual vs EKF, and their errors",
    "figA_fluxes.png": "Figs 6-7: rotor fluxes, actual vs EKF, and their errors",
    "figA_speed_torque.png": "Figs 8-11: speed and load torque, actual vs EKF, and their errors",
    "figA_adhesion.png": "Fig. 12: estimated adhesion force (+-2 sigma) vs the actual, per rail segment",
    "figA_euler_bias.png": "A: the paper's forward-Euler EKF against RK4 (bias in T_L and speed)",
    "figA_torque_steps.png": "A, added: torque-command steps through the RFOC drive, EKF tracking of T_L",
    "figB_currents_fluxes.png": "Figs 13-14: low speed, currents and fluxes",
    "figB_speed_torque_adhesion.png": "Figs 15-17: low speed, speed (ref/actual/EKF), load torque, adhesion force",
    "figC_trajectories.png": "Figs 18-22: EKF and UKF vs actual",
    "figC_errors.png": "Figs 23-26: EKF and UKF estimation errors (|e|, log-log)",
    "figC_running_rmse.png": "Figs 27-30 and Table 3: running RMSE over time, run times",
    "figD_robustness.png": "D: RMSE after 0.5 s with R_r, R_s, J_eqv off by +-20 %",
    "fig_pcrlb.png": "EKF and UKF RMSE over Monte Carlo runs against sqrt(PCRLB), speed and load torque",
    "fig_sweep.png": "Divergence sweep: time to converge and resets per R_r, R_s mismatch, filter and start",
}
C_TRUE, C_EKF, C_UKF, C_EULER = "k", "tab:blue", "tab:orange", "tab:red"
SEG_COLORS = {"dry": "tab:red", "wet": "tab:blue", "low": "tab:green", "very_low": "tab:purple"}


def _grid(axes):
    for a in np.ravel(axes):
        a.grid(alpha=0.3)


def _window(t, lo, hi):
    return (t >= lo) & (t <= hi)


def _ylim_after(ax, t, *series, t_skip=0.5, pad=0.15):
    keep = t > t_skip
    vals = np.concatenate([s[keep] for s in series])
    lo, hi = float(vals.min()), float(vals.max())
    span = max(hi - lo, 1e-12)
    ax.set_ylim(lo - pad * span, hi + pad * span)


def _shade_segments(ax, segments):
    for s in segments:
        ax.axvspan(s["t_start_s"], s["t_end_s"], color=SEG_COLORS.get(s["name"], "grey"), alpha=0.06, lw=0)


def fig_adhesion_curves(out: Path, ac: dict, plant) -> None:
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 2, figsize=(12, 4.2), layout="constrained")
    xi = np.linspace(0.0, 0.4, 801)
    for name, cond in CONDITIONS.items():
        f = polach_force(xi, 15.0, cond, plant.contact)
        xs, fs = peak(cond, 15.0, plant.contact)
        ax[0].plot(xi, f / 1e3, color=SEG_COLORS[name], label=f"{name} (mu0 = {cond.mu_0})")
        ax[0].plot([xs], [fs / 1e3], "o", color=SEG_COLORS[name])
    ax[0].set(xlabel="creepage [-]", ylabel="adhesion force per wheel [kN]",
              title="(a) paper eqs (20)-(22), Table 1, V = 15 m/s (as Fig. 3)")
    ax[0].legend()
    v = plant.vehicle.speed
    xl = np.geomspace(1e-5, 1.0, 600)
    traj = ac["run"]["traj"]
    t = traj["t"]
    for s in ac["segments"]:
        cond = CONDITIONS[s["name"]]
        ax[1].plot(xl, polach_force(xl, v, cond, plant.contact) / 1e3, color=SEG_COLORS[s["name"]],
                   label=f"{s['name']}: peak {peak(cond, v, plant.contact)[1] / 1e3:.1f} kN")
        w = (t > max(s["t_start_s"], 0.5)) & (t <= s["t_end_s"])
        ax[1].plot(traj["creepage"][w][::500], traj["f_a_mean"][w][::500] / 1e3, "o", ms=6, mec="k",
                   color=SEG_COLORS[s["name"]])
    xo, fo = float(np.mean(traj["creepage"][t > 0.5])), float(np.mean(traj["f_a_mean"][t > 0.5]))
    ax[1].annotate(f"experiment A: creepage {xo:.2g}, F_a {fo:.0f} N\n(far below every peak)", (xo, fo / 1e3),
                   xytext=(2e-5, 3.0), arrowprops={"arrowstyle": "->"}, fontsize=8)
    ax[1].set(xscale="log", yscale="log", ylim=(1e-2, 50), xlabel="creepage [-]",
              ylabel="adhesion force per wheel [kN]",
              title=f"(b) V = {v:g} m/s (paper preset), log-log; dots: experiment A's operating points")
    ax[1].legend(fontsize=8)
    _grid(ax)
    save_figure(fig, out / "fig03_adhesion_curves.png")
    plt.close(fig)


def fig_pair(out: Path, name: str, t, truth, est, idx, labels, zoom=(0.0, 0.1), title="") -> None:
    """2 x 2: actual vs estimate over ``zoom`` (top), the error over the whole run (bottom)."""
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(2, 2, figsize=(12, 6.5), layout="constrained")
    w = _window(t, *zoom)
    for c, (j, lab) in enumerate(zip(idx, labels, strict=True)):
        ax[0, c].plot(t[w], truth[w, j], color=C_TRUE, lw=1.6, label="actual")
        ax[0, c].plot(t[w], est[w, j], "--", color=C_EKF, lw=1.2, label="EKF")
        ax[0, c].set(title=f"({'ab'[c]}) {lab}, first {zoom[1]:g} s", ylabel=f"{lab} [{UNITS[j]}]")
        ax[0, c].legend(loc="upper right", fontsize=8)
        e = est[:, j] - truth[:, j]
        k = t > 0.5
        ax[1, c].plot(t[k], e[k], color=C_EKF, lw=0.6)
        ax[1, c].set(title=f"error e_{lab} after 0.5 s", xlabel="time [s]", ylabel=f"[{UNITS[j]}]")
    fig.suptitle(title)
    _grid(ax)
    save_figure(fig, out / name)
    plt.close(fig)


def fig_speed_torque(out: Path, ac: dict) -> None:
    import matplotlib.pyplot as plt

    t, truth, est = ac["run"]["traj"]["t"], ac["truth"], ac["est"]["ekf"]
    fig, ax = plt.subplots(4, 2, figsize=(12, 11), layout="constrained", sharex="col")
    w = _window(t, 0.0, 0.5)
    for r, j in ((0, 4), (2, 5)):
        e = est[:, j] - truth[:, j]
        for c, sel in ((0, w), (1, t > 0.5)):
            ax[r, c].plot(t[sel], est[sel, j], color=C_EKF, lw=0.5 + 0.5 * (c == 0), label="EKF")
            ax[r, c].plot(t[sel], truth[sel, j], color=C_TRUE, lw=1.2, label="actual", zorder=3)
            ax[r, c].set(ylabel=f"{STATES[j]} [{UNITS[j]}]")
            ax[r + 1, c].plot(t[sel], e[sel], color=C_EKF, lw=0.6)
            ax[r + 1, c].set(ylabel=f"e_{STATES[j]} [{UNITS[j]}]")
        ax[r, 0].legend(fontsize=8)
    ax[0, 0].set_title("first 0.5 s (convergence from x0 = 0)")
    ax[0, 1].set_title("after 0.5 s")
    for c in range(2):
        ax[3, c].set_xlabel("time [s]")
        _shade_segments(ax[2, 1], ac["segments"])
    fig.suptitle("Experiment A: speed (Figs 8-9) and load torque (Figs 10-11); T_L truth = sample average")
    _grid(ax)
    save_figure(fig, out / "figA_speed_torque.png")
    plt.close(fig)


def fig_adhesion(out: Path, ac: dict) -> None:
    import matplotlib.pyplot as plt

    t, truth, est = ac["run"]["traj"]["t"], ac["truth"], ac["est"]["ekf"]
    g = est[:, 6] / np.where(est[:, 5] != 0.0, est[:, 5], 1.0)  # n_i / (2 r)
    sd = np.abs(g) * np.sqrt(np.maximum(ac["p_diag"]["ekf"][:, 5], 0.0))
    fig, ax = plt.subplots(2, 1, figsize=(11, 6.5), layout="constrained", sharex=True)
    ax[0].fill_between(t, est[:, 6] - 2 * sd, est[:, 6] + 2 * sd, color=C_EKF, alpha=0.25, lw=0,
                       label="EKF +- 2 sigma")
    ax[0].plot(t, est[:, 6], color=C_EKF, lw=0.5, label="EKF, F_a = n_i T_L / (2 r)")
    ax[0].plot(t, truth[:, 6], color=C_TRUE, lw=1.2, label="actual (sample average)", zorder=3)
    _ylim_after(ax[0], t, truth[:, 6], est[:, 6])
    ax[0].set(ylabel="F_a per wheel [N]", title="Experiment A: estimated adhesion force (Fig. 12)")
    ax[0].legend(fontsize=8)
    keep = t > 0.5
    rel = 100 * (est[:, 6] - truth[:, 6]) / truth[:, 6]
    ax[1].plot(t[keep], rel[keep], color=C_EKF, lw=0.6)
    for s in ac["segments"]:
        ax[1].axvspan(s["t_end_s"] - 1.0, s["t_end_s"], color="grey", alpha=0.2, lw=0)
        label = f"{s['name']}\nmax {100 * s['max_rel_error_last_second']:.2f} % (last s)"
        ax[1].text(0.5 * (s["t_start_s"] + s["t_end_s"]), 0.0, label, ha="center", va="bottom", fontsize=8)
    ax[1].set(xlabel="time [s]", ylabel="relative error [%]",
              title="relative error after 0.5 s (grey: the last second of each segment, acceptance 5 %)")
    for a in ax:
        _shade_segments(a, ac["segments"])
    _grid(ax)
    save_figure(fig, out / "figA_adhesion.png")
    plt.close(fig)


def fig_euler(out: Path, ac: dict) -> None:
    import matplotlib.pyplot as plt

    t, truth = ac["run"]["traj"]["t"], ac["truth"]
    fig, ax = plt.subplots(2, 1, figsize=(11, 6), layout="constrained", sharex=True)
    for a, j in zip(ax, (4, 5), strict=True):
        a.plot(t, truth[:, j], color=C_TRUE, lw=1.6, label="actual")
        a.plot(t, ac["est"]["ekf"][:, j], "--", color=C_EKF, lw=1.0, label="EKF rk4 (default)")
        a.plot(t, ac["est"]["ekf_euler"][:, j], color=C_EULER, lw=0.8, label="EKF forward Euler (as printed)")
        _ylim_after(a, t, truth[:, j], ac["est"]["ekf_euler"][:, j])
        a.set(ylabel=f"{STATES[j]} [{UNITS[j]}]")
        a.legend(fontsize=8)
    ax[0].set_title("Euler at 1 ms is not the continuous motor: biased estimates on the same inputs")
    ax[1].set_xlabel("time [s]")
    _grid(ax)
    save_figure(fig, out / "figA_euler_bias.png")
    plt.close(fig)


def fig_torque_steps(out: Path, steps: dict) -> None:
    import matplotlib.pyplot as plt

    tr, truth, est = steps["traj"], steps["truth"], steps["est"]
    t = tr["t"]
    fig, ax = plt.subplots(4, 1, figsize=(11, 10), layout="constrained", sharex=True)
    ax[0].plot(t, tr["t_ref"], color="grey", lw=1.0, label="drive torque reference")
    ax[0].plot(t, truth[:, 5], color=C_TRUE, lw=1.6, label="T_L actual (sample average)")
    ax[0].plot(t, est[:, 5], "--", color=C_EKF, lw=1.0, label="T_L EKF")
    _ylim_after(ax[0], t, truth[:, 5], tr["t_ref"])
    ax[0].set(ylabel="torque [N m]", title="Experiment A, added: torque-command steps (paper preset, RFOC "
                                          "drive, true flux; EKF open loop)")
    ax[0].legend(fontsize=8)
    ax[1].plot(t, est[:, 5] - truth[:, 5], color=C_EKF, lw=0.7)
    _ylim_after(ax[1], t, est[:, 5] - truth[:, 5])
    ax[1].set(ylabel="e_T_L [N m]")
    ax[2].plot(t, truth[:, 4], color=C_TRUE, lw=1.6, label="actual")
    ax[2].plot(t, est[:, 4], "--", color=C_EKF, lw=1.0, label="EKF")
    _ylim_after(ax[2], t, truth[:, 4], est[:, 4])
    ax[2].set(ylabel="omega_m [rad/s]")
    ax[2].legend(fontsize=8)
    ax[3].plot(t, truth[:, 6], color=C_TRUE, lw=1.6, label="actual (sample average)")
    ax[3].plot(t, est[:, 6], "--", color=C_EKF, lw=1.0, label="EKF")
    _ylim_after(ax[3], t, truth[:, 6], est[:, 6])
    ax[3].set(ylabel="F_a per wheel [N]", xlabel="time [s]")
    ax[3].legend(fontsize=8)
    _grid(ax)
    save_figure(fig, out / "figA_torque_steps.png")
    plt.close(fig)


def fig_low_speed(out: Path, b: dict) -> None:
    import matplotlib.pyplot as plt

    tr, truth, est, e = b["traj"], b["truth"], b["est"], b["est_log"]
    t = tr["t"]
    t_rev = b["reversals"][0]["t_s"] if b["reversals"] else 0.0
    w = _window(t, t_rev - 0.5, t_rev + 1.5)
    fig, ax = plt.subplots(3, 2, figsize=(12, 9), layout="constrained")
    for a, j in zip(ax[:2].ravel(), range(4), strict=True):
        a.plot(t[w], truth[w, j], color=C_TRUE, lw=1.6, label="actual")
        a.plot(t[w], est[w, j], "--", color=C_EKF, lw=1.0, label="EKF")
        a.axvline(t_rev, color="grey", lw=0.8)
        a.set(ylabel=f"{STATES[j]} [{UNITS[j]}]", xlabel="time [s]")
        a.legend(fontsize=8, loc="upper right")
    for a, j in zip(ax[2], (0, 2), strict=True):
        a.plot(t, est[:, j] - truth[:, j], color=C_EKF, lw=0.6, label=f"e_{STATES[j]}")
        a.plot(t, est[:, j + 1] - truth[:, j + 1], color=C_UKF, lw=0.6, alpha=0.8, label=f"e_{STATES[j + 1]}")
        a.set(ylabel=f"error [{UNITS[j]}]", xlabel="time [s]", title="estimation errors, whole run")
        a.legend(fontsize=8, loc="upper right")
    fig.suptitle(f"Experiment B, sensorless low speed on a roller rig: currents (Fig. 13) and rotor fluxes (Fig. 14) "
                 f"around the reversal at {t_rev:g} s (the phase sequence reverses)")
    _grid(ax)
    save_figure(fig, out / "figB_currents_fluxes.png")
    plt.close(fig)

    fig, ax = plt.subplots(4, 1, figsize=(11, 11), layout="constrained", sharex=True)
    ax[0].plot(t, e["omega_ref"], color="grey", lw=1.0, label="reference")
    ax[0].plot(t, truth[:, 4], color=C_TRUE, lw=1.6, label="actual")
    ax[0].plot(t, est[:, 4], "--", color=C_EKF, lw=1.0, label="EKF (the speed loop's feedback)")
    ax[0].set(ylabel="omega_m [rad/s]", title="Experiment B: speed (Fig. 15), load torque (Fig. 16), adhesion "
                                             "force (Fig. 17)")
    ax[0].legend(fontsize=8)
    err = est[:, 4] - truth[:, 4]
    ax[1].plot(t, err, color=C_EKF, lw=0.7, label="omega_hat - omega")
    ax[1].plot(t, e["omega_ref"] - truth[:, 4], color="grey", lw=0.7, label="omega_ref - omega")
    for s in (-0.2, 0.2):
        ax[1].axhline(s, color="k", ls=":", lw=0.8)
    ax[1].set(ylabel="speed error [rad/s]", ylim=(-1.0, 1.0))
    for r in b["reversals"]:
        ax[1].axvspan(r["t_s"], r["t_s"] + 1.0, color="tab:green", alpha=0.1, lw=0)
        ax[1].text(r["t_s"] + 1.05, 0.6, f"settles in {r['estimate_settle_s']:.2f} s", fontsize=8)
    ax[1].legend(fontsize=8, loc="lower right")
    ax[2].plot(t, truth[:, 5], color=C_TRUE, lw=1.6, label="actual (sample average)")
    ax[2].plot(t, est[:, 5], "--", color=C_EKF, lw=1.0, label="EKF")
    ax[2].plot(t, e["t_cmd"], color="grey", lw=0.7, label="speed-loop torque command")
    ax[2].set(ylabel="T_L [N m]")
    ax[2].legend(fontsize=8)
    ax[3].plot(t, truth[:, 6], color=C_TRUE, lw=1.6, label="actual (sample average)")
    ax[3].plot(t, est[:, 6], "--", color=C_EKF, lw=1.0, label="EKF")
    ax[3].set(ylabel="F_a per wheel [N]", xlabel="time [s]")
    ax[3].legend(fontsize=8)
    _grid(ax)
    save_figure(fig, out / "figB_speed_torque_adhesion.png")
    plt.close(fig)


def fig_c(out: Path, ac: dict, summary_c: dict | None = None) -> None:
    import matplotlib.pyplot as plt

    t, truth = ac["run"]["traj"]["t"], ac["truth"]
    ekf, ukf = ac["est"]["ekf"], ac["est"]["ukf"]
    fig, ax = plt.subplots(4, 2, figsize=(12, 12), layout="constrained")
    for a, j in zip(ax.ravel()[:6], range(6), strict=True):
        w = _window(t, 0.0, 0.1 if j < 4 else 0.5)
        a.plot(t[w], truth[w, j], color=C_TRUE, lw=1.8, label="actual")
        a.plot(t[w], ekf[w, j], "--", color=C_EKF, lw=1.2, label="EKF")
        a.plot(t[w], ukf[w, j], ":", color=C_UKF, lw=1.4, label="UKF")
        a.set(ylabel=f"{STATES[j]} [{UNITS[j]}]")
    ax[0, 0].legend(fontsize=8)
    for a, lo, hi in ((ax[3, 0], 0.0, 0.5), (ax[3, 1], 0.5, t[-1])):
        w = _window(t, lo, hi)
        a.plot(t[w], ekf[w, 6], "--", color=C_EKF, lw=1.0, label="EKF")
        a.plot(t[w], ukf[w, 6], ":", color=C_UKF, lw=1.2, label="UKF")
        a.plot(t[w], truth[w, 6], color=C_TRUE, lw=1.4, label="actual (sample average)", zorder=3)
        a.set(ylabel="F_a per wheel [N]", xlabel="time [s]")
    ax[3, 1].legend(fontsize=8)
    fig.suptitle("Experiment C: EKF and UKF vs actual (Figs 18-22); currents/fluxes first 0.1 s, speed/T_L first "
                 "0.5 s")
    _grid(ax)
    save_figure(fig, out / "figC_trajectories.png")
    plt.close(fig)

    fig, ax = plt.subplots(4, 2, figsize=(12, 12), layout="constrained", sharex=True)
    for a, j in zip(ax.ravel()[:7], range(7), strict=True):
        a.loglog(t, np.abs(ekf[:, j] - truth[:, j]) + 1e-300, color=C_EKF, lw=0.5, label="EKF")
        a.loglog(t, np.abs(ukf[:, j] - truth[:, j]) + 1e-300, color=C_UKF, lw=0.5, alpha=0.7, label="UKF")
        m = ac["metrics"]["ekf"][STATES[j]]
        a.axhline(m["band"], color="k", ls=":", lw=0.8, label="2 % of max |truth|")
        lo = max(float(np.percentile(np.abs(ekf[:, j] - truth[:, j]), 1)), 1e-12 * m["scale"])
        a.set_ylim(lo, None)
        a.set(ylabel=f"|e_{STATES[j]}| [{UNITS[j]}]")
    ax[0, 0].legend(fontsize=8)
    ax[3, 1].axis("off")
    ax[2, 1].xaxis.set_tick_params(labelbottom=True)
    ax[2, 1].set_xlabel("time [s]")
    for a in ax[3]:
        a.set_xlabel("time [s]")
    fig.suptitle("Experiment C: absolute estimation errors (Figs 23-26), log-log")
    _grid(ax)
    save_figure(fig, out / "figC_errors.png")
    plt.close(fig)

    fig, ax = plt.subplots(4, 2, figsize=(12, 12), layout="constrained")
    rr, rc = ac["running_rmse"], ac["running_rmse_converged"]
    k = t > 0.5
    for a, j in zip(ax.ravel()[:7], range(7), strict=True):
        a.loglog(t, rr["ekf"][:, j], color=C_EKF, label="EKF, from t = 0")
        a.loglog(t, rr["ukf"][:, j], "--", color=C_UKF, label="UKF, from t = 0")
        a.loglog(t[k], rc["ekf"][:, j], color=C_EKF, lw=0.8, alpha=0.6, label="EKF, from t = 0.5 s")
        a.loglog(t[k], rc["ukf"][:, j], "--", color=C_UKF, lw=0.8, alpha=0.8, label="UKF, from t = 0.5 s")
        a.set(ylabel=f"RMSE {STATES[j]} [{UNITS[j]}]", xlabel="time [s]")
    ax[0, 0].legend(fontsize=8)
    a = ax[3, 1]
    if summary_c is not None:
        names, vals = ["EKF\nrailgym", "UKF\nrailgym"], [summary_c["ekf"]["runtime_s"], summary_c["ukf"]["runtime_s"]]
        for key, lab in (("filterpy_ekf", "EKF\nfilterpy"), ("filterpy_ukf", "UKF\nfilterpy")):
            if summary_c[key] is not None:
                names.append(lab)
                vals.append(summary_c[key]["runtime_s"])
        names += ["EKF\npaper", "UKF\npaper"]
        vals += [2.6, 9.2]
        bars = a.bar(names, vals, color=[C_EKF, C_UKF] * ((len(vals) + 1) // 2))
        for bar, v in zip(bars, vals, strict=True):
            a.text(bar.get_x() + bar.get_width() / 2, v, f"{v:.3g} s", ha="center", va="bottom", fontsize=8)
        a.set(yscale="log", ylabel="run time [s]", title=f"Table 3: {summary_c['n_steps']:,} steps (paper: Matlab)")
    fig.suptitle("Experiment C: RMSE from t = 0 up to t (Figs 27-30) and the run times (Table 3)")
    _grid(ax)
    save_figure(fig, out / "figC_running_rmse.png")
    plt.close(fig)


def fig_robustness(out: Path, d: dict) -> None:
    import matplotlib.pyplot as plt

    cases = d["cases"]
    series = (("EKF, A inputs (after 0.5 s)", d["supply_run"]["ekf"], C_EKF, "rmse_converged"),
              ("UKF, A inputs (after 0.5 s)", d["supply_run"]["ukf"], C_UKF, "rmse_converged"),
              ("EKF, B record (steady parts)", d["low_speed_record"]["ekf"], "tab:green", "rmse_steady"))
    fig, ax = plt.subplots(1, 3, figsize=(15, 4.5), layout="constrained")
    x = np.arange(len(cases))
    wdt = 0.27
    for a, s in zip(ax, ("omega_m", "T_L", "F_a"), strict=True):
        for k, (lab, m, col, key) in enumerate(series):
            a.bar(x + (k - 1) * wdt, [m[c][s][key] for c in cases], wdt, color=col, label=lab)
        a.set_xticks(x, cases, rotation=30, ha="right")
        a.set(yscale="log", title=f"RMSE {s} [{UNITS[STATES.index(s)]}]")
    ax[0].legend(fontsize=8)
    fig.suptitle("Experiment D: estimator parameters off by +-20 % (plant unchanged)")
    _grid(ax)
    save_figure(fig, out / "figD_robustness.png")
    plt.close(fig)


def fig_pcrlb(out: Path, bounds: dict) -> None:
    """Per case (rows): RMSE over the Monte Carlo runs of speed and T_L against sqrt(PCRLB), log scale."""
    import matplotlib.pyplot as plt

    titles = {"A_model": "A, filters' own model (truth = model)", "A_plant": "A, real plant, cold start",
              "B_plant": "B, low-speed loop, real plant (ratio: steady parts)"}
    cases = [c for c in ("A_model", "A_plant", "B_plant") if c in bounds]
    fig, ax = plt.subplots(len(cases), 2, figsize=(12, 3.2 * len(cases)), layout="constrained", squeeze=False)
    for row, case in enumerate(cases):
        c = bounds[case]
        for col, (j, lab) in enumerate(((4, "omega_m [rad/s]"), (5, "T_L [N m]"))):
            a = ax[row, col]
            a.semilogy(c["t"], c["sqrt_bound"][:, j], color="k", lw=1.5, label="sqrt(PCRLB)")
            for kind, colr in (("ekf", C_EKF), ("ukf", C_UKF)):
                r = c[kind]["ratio"][("omega_m", "T_L")[col]]
                a.semilogy(c["t"], c[kind]["rmse_t"][:, j], color=colr, lw=0.8, alpha=0.85,
                           label=f"{kind.upper()} RMSE (ratio {r:.2f})")
            a.set(title=f"{titles[case]}: {lab}", xlabel="t [s]")
            a.legend(fontsize=7)
    fig.suptitle("RMSE over Monte Carlo runs vs the posterior Cramer-Rao bound")
    _grid(ax.ravel())
    save_figure(fig, out / "fig_pcrlb.png")
    plt.close(fig)


def fig_sweep(out: Path, sweep: dict) -> None:
    """One panel per filter and start: the worst time to converge (colour) and the number of resets (text)
    over the R_r x R_s grid."""
    import matplotlib.pyplot as plt

    runs = sweep["runs"]
    filters = sorted({r["filter"] for r in runs}, key=("ekf", "ukf", "ukf_redraw").index)
    rr = sorted({r["r_r_factor"] for r in runs})
    rs = sorted({r["r_s_factor"] for r in runs})
    fig, ax = plt.subplots(len(filters), 2, figsize=(12, 2.6 * len(filters) + 0.6), layout="constrained",
                           squeeze=False)
    im = None
    for i, kind in enumerate(filters):
        for j, start in enumerate(("cold", "warm")):
            grid = np.full((len(rs), len(rr)), np.nan)
            a = ax[i, j]
            for r in runs:
                if r["filter"] != kind or r["start"] != start:
                    continue
                y, x = rs.index(r["r_s_factor"]), rr.index(r["r_r_factor"])
                v = r["time_to_converge_s"]
                grid[y, x] = 2.0 if v is None else v
                a.text(x, y, str(r["resets"]), ha="center", va="center", fontsize=7,
                       color="w" if r["diverged_too_long"] else "k")
            im = a.imshow(grid, origin="lower", aspect="auto", vmin=0.0, vmax=1.0, cmap="viridis")
            a.set_xticks(range(len(rr)), [f"{v:.2f}" for v in rr], fontsize=7)
            a.set_yticks(range(len(rs)), [f"{v:.2f}" for v in rs], fontsize=7)
            a.set(title=f"{kind.upper().replace('_', ' ')}, {start} start", xlabel="R_r factor", ylabel="R_s factor")
    fig.colorbar(im, ax=ax, label="worst time to converge after start / reset [s] (numbers: resets)")
    fig.suptitle(f"Divergence sweep with the health monitor: {sweep['n_runs']} runs, "
                 f"{sweep['not_converged_within_1s']} not converged within 1 s, "
                 f"{sweep['diverged_over_0.5s']} diverged > 0.5 s")
    save_figure(fig, out / "fig_sweep.png")
    plt.close(fig)


def write_figures(out: Path, pre, cfg, ac: dict, steps: dict, b: dict, d: dict, summary_c: dict | None = None,
                  bounds: dict | None = None, sweep: dict | None = None) -> dict:
    import matplotlib

    matplotlib.use("Agg")
    t, truth, est = ac["run"]["traj"]["t"], ac["truth"], ac["est"]["ekf"]
    fig_adhesion_curves(out, ac, pre.plant)
    fig_pair(out, "figA_currents.png", t, truth, est, (0, 1), ("i_sa", "i_sb"),
             title="Experiment A: stator currents (Fig. 4) and their errors (Fig. 5)")
    fig_pair(out, "figA_fluxes.png", t, truth, est, (2, 3), ("psi_ra", "psi_rb"),
             title="Experiment A: rotor fluxes (Fig. 6) and their errors (Fig. 7)")
    fig_speed_torque(out, ac)
    fig_adhesion(out, ac)
    fig_euler(out, ac)
    fig_torque_steps(out, steps)
    fig_low_speed(out, b)
    fig_c(out, ac, summary_c)
    fig_robustness(out, d)
    if bounds is not None:
        fig_pcrlb(out, bounds)
    if sweep is not None:
        fig_sweep(out, sweep)
    skip = {"fig_pcrlb.png"} if bounds is None else set()
    skip |= {"fig_sweep.png"} if sweep is None else set()
    return {k: v for k, v in FIGURES.items() if k not in skip}


def _cols(prefix: str, m: np.ndarray) -> dict:
    return {f"{s}{prefix}": m[:, j] for j, s in enumerate(STATES)}


def write_csvs(out: Path, ac: dict, steps: dict, b: dict, d: dict) -> list[str]:
    """CSV trajectories (truth and estimates per sample) and the robustness table."""
    tr = ac["run"]["traj"]
    cols = {"t": tr["t"], "mu_0": tr["mu_0"], "u_sa": tr["u_sa"], "u_sb": tr["u_sb"],
            "z_a": ac["run"]["z"][:, 0], "z_b": ac["run"]["z"][:, 1], **_cols("", ac["truth"]),
            "t_l_end_of_sample": tr["t_l"], "creepage": tr["creepage"]}
    for k in ("ekf", "ukf", "ekf_euler"):
        cols.update(_cols(f"_{k}", ac["est"][k]))
    write_csv_columns(out / "A_C_supply_run.csv", cols)
    st = steps["traj"]
    write_csv_columns(out / "A_torque_steps.csv", {"t": st["t"], "t_ref": st["t_ref"], "u_sa": st["u_sa"],
                                                    "u_sb": st["u_sb"], "z_a": steps["z"][:, 0],
                                                    "z_b": steps["z"][:, 1], **_cols("", steps["truth"]),
                                                    **_cols("_ekf", steps["est"])})
    bt, be = b["traj"], b["est_log"]
    write_csv_columns(out / "B_low_speed.csv", {"t": bt["t"], "omega_ref": be["omega_ref"], "t_cmd": be["t_cmd"],
                                                 "t_ref": bt["t_ref"], "u_sa": bt["u_sa"], "u_sb": bt["u_sb"],
                                                 "z_a": be["z_a"], "z_b": be["z_b"], "v": bt["v"],
                                                 "creepage": bt["creepage"], **_cols("", b["truth"]),
                                                 **_cols("_ekf", b["est"])})
    dec = slice(9, None, 10)
    rr = ac["running_rmse"]
    write_csv_columns(out / "C_running_rmse.csv", {"t": tr["t"][dec], **_cols("_ekf", rr["ekf"][dec]),
                                                    **_cols("_ukf", rr["ukf"][dec])})
    recs = []
    for inputs in ("supply_run", "cold_start", "low_speed_record"):
        for kind, cases in d[inputs].items():
            for case, m in cases.items():
                rec = {"inputs": inputs, "estimator": kind, "case": case, "recoveries": m["recoveries"],
                       "diverged": m["diverged"]}
                for s in STATES:
                    rec[f"{s}_rmse_converged"] = m[s]["rmse_converged"]
                    rec[f"{s}_mean_error_converged"] = m[s]["mean_error_converged"]
                recs.append(rec)
    write_csv_records(out / "D_robustness.csv", recs)
    return ["A_C_supply_run.csv", "A_torque_steps.csv", "B_low_speed.csv", "C_running_rmse.csv", "D_robustness.csv"]
