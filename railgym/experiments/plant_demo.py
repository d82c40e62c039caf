"""Plant demo: the adhesion curves of the four rail conditions (paper Fig. 3) and an uncontrolled slip.

``python evaluate.py plant --out DIR`` writes

- ``adhesion_curves.png``: F_a(xi) at V = 15 m/s for Table 1's conditions (paper formulation) and
  Polach's 2005 dry/wet sets, peaks marked;
- ``slip_transient.png`` / ``slip_transient.csv``: the ``traction`` preset at 10 m/s under a constant
  1.8 kN m torque command while the rail changes from dry to very low at t = 1 s: with no re-adhesion
  control the wheel runs past the adhesion peak and slips;
- ``plant_summary.json``: the peaks and the slip figures.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from railgym.io import save_figure, write_csv_columns, write_json
from railgym.physics.contact import CONDITIONS, CONDITIONS_POLACH2005, ContactParams, peak, polach_force
from railgym.physics.rail import RailSchedule
from railgym.physics.simulation import Simulator
from railgym.presets import get_preset

COLORS = {"dry": "tab:red", "wet": "tab:blue", "low": "tab:green", "very_low": "tab:purple"}


def adhesion_curves(out: Path, speed: float = 15.0) -> dict:
    import matplotlib.pyplot as plt

    xi = np.linspace(0.0, 0.4, 801)
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    summary = {}
    for name, cond in CONDITIONS.items():
        f = polach_force(xi, speed, cond)
        xs, fs = peak(cond, speed)
        summary[name] = {"peak_creepage": xs, "peak_force_n": fs, "mu_0": cond.mu_0}
        axes[0].plot(xi, f / 1e3, color=COLORS[name], label=f"{name} (mu0={cond.mu_0})")
        axes[0].plot([xs], [fs / 1e3], "o", color=COLORS[name])
    axes[0].set(xlabel="creepage xi [-]", ylabel="adhesion force per wheel [kN]",
                title=f"Paper eqs (20)-(22), Table 1, V = {speed:g} m/s")
    axes[0].legend()
    axes[0].grid(alpha=0.3)
    p2005 = ContactParams(formulation="polach2005")
    for name, cond in CONDITIONS_POLACH2005.items():
        f = polach_force(xi, speed, cond, p2005)
        xs, fs = peak(cond, speed, p2005)
        summary[f"polach2005_{name}"] = {"peak_creepage": xs, "peak_force_n": fs, "mu_0": cond.mu_0}
        axes[1].plot(xi, f / 1e3, "--", color=COLORS[name], label=f"Polach 2005 {name}")
        axes[1].plot(xi, polach_force(xi, speed, CONDITIONS[name]) / 1e3, color=COLORS[name], alpha=0.4,
                     label=f"paper {name}")
    axes[1].set(xlabel="creepage xi [-]", ylabel="adhesion force per wheel [kN]",
                title="Paper parameterisation vs Polach (2005)")
    axes[1].legend()
    axes[1].grid(alpha=0.3)
    save_figure(fig, out / "adhesion_curves.png")
    plt.close(fig)
    return summary


def slip_transient(out: Path) -> dict:
    import dataclasses

    import matplotlib.pyplot as plt

    pre = get_preset("traction")
    plant = dataclasses.replace(pre.plant, vehicle=dataclasses.replace(pre.plant.vehicle, speed=10.0))
    schedule = RailSchedule.from_segments([(0.0, "dry"), (1.0, "very_low")], axis="time", transition=0.05)
    sim = Simulator(plant, schedule, drive=pre.drive)
    traj = sim.run_torque(1800.0, duration=3.0)
    t = traj["t"]
    peaks = np.array([peak(schedule.segments[schedule.segment_index(tt)].condition, v, plant.contact)
                      for tt, v in zip(t[::40], traj["v"][::40], strict=True)])
    tp = t[::40]
    write_csv_columns(out / "slip_transient.csv", traj)
    fig, ax = plt.subplots(3, 1, figsize=(9, 8), sharex=True)
    ax[0].plot(t, traj["creepage"], label="creepage")
    ax[0].plot(tp, peaks[:, 0], "k--", label="creepage at the adhesion peak")
    ax[0].set(ylabel="creepage [-]", yscale="log", ylim=(1e-3, 2))
    ax[0].legend()
    ax[1].plot(t, traj["f_a"] / 1e3, label="adhesion force F_a")
    ax[1].plot(tp, peaks[:, 1] / 1e3, "k--", label="peak available")
    ax[1].set(ylabel="force per wheel [kN]")
    ax[1].legend()
    ax[2].plot(t, traj["omega_m"] * plant.drivetrain.r / plant.drivetrain.n_i, label="wheel surface speed")
    ax[2].plot(t, traj["v"], label="vehicle speed")
    ax[2].set(xlabel="time [s]", ylabel="speed [m/s]")
    ax[2].legend()
    for a in ax:
        a.grid(alpha=0.3)
        a.axvline(1.0, color="grey", lw=0.8)
    ax[0].set_title("traction preset, 1.8 kN m command, dry -> very low at t = 1 s, no re-adhesion control")
    save_figure(fig, out / "slip_transient.png")
    plt.close(fig)
    after = t > 1.5
    return {
        "torque_command_nm": 1800.0,
        "max_creepage": float(traj["creepage"].max()),
        "final_slip_speed_mps": float(traj["slip_speed"][-1]),
        "mean_force_after_drop_n": float(traj["f_a"][after].mean()),
        "peak_force_very_low_n": float(peak("very_low", float(traj["v"][-1]), plant.contact)[1]),
        "rk4_substeps_per_sample": sim.substeps / t.size,
    }


def run(out="out/plant") -> dict:
    import matplotlib

    matplotlib.use("Agg")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    summary = {"adhesion_peaks_15mps": adhesion_curves(out), "slip_transient": slip_transient(out)}
    write_json(out / "plant_summary.json", summary)
    return summary
