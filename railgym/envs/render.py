"""Rendering of ``ReAdhesion-v0``: recent trajectories and the operating point on the adhesion curve.

The frame has three panels: creepage against the creepage at the adhesion peak (top left), the true and
estimated adhesion force per wheel against the peak force (bottom left), and the current adhesion curve
with the operating point (right). matplotlib is imported here only, when a frame is drawn. A frame drawn
right after ``reset()`` (no step yet) shows the empty trajectory axes and the adhesion curve.
"""

from __future__ import annotations

import numpy as np

from railgym.physics.contact import PolachCondition, polach_force
from railgym.physics.plant import X_S, X_V


def _legend(ax, **kw) -> None:
    """A legend only when the axes hold labelled artists (matplotlib warns on an empty one)."""
    if ax.get_legend_handles_labels()[0]:
        ax.legend(**kw)


def draw_frame(env, fig=None, interactive: bool = False):
    """Draw the env's recent trace into ``fig`` (created if None); return (RGB array (H, W, 3), fig)."""
    import matplotlib

    if not interactive:
        matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    if fig is None:
        fig = plt.figure(figsize=(8, 6), dpi=80)
    fig.clf()
    ax1 = fig.add_subplot(2, 2, 1)
    ax2 = fig.add_subplot(2, 2, 3, sharex=ax1)
    ax3 = fig.add_subplot(1, 2, 2)
    tr = env._trace
    core = env.core
    if tr:
        t = np.array([r["time_s"] for r in tr])
        ax1.plot(t, [r["creepage"] for r in tr], label="creepage")
        ax1.plot(t, [r["peak_creepage"] for r in tr], "k--", label="at the peak")
        ax2.plot(t, np.array([r["adhesion_force_n"] for r in tr]) / 1e3, label="true F_a")
        ax2.plot(t, np.array([r["adhesion_force_est_n"] for r in tr]) / 1e3, label="estimated F_a")
        ax2.plot(t, np.array([r["peak_force_n"] for r in tr]) / 1e3, "k--", label="peak")
    ax1.set(ylabel="creepage [-]")
    _legend(ax1, loc="upper left", fontsize=7)
    ax2.set(xlabel="time [s]", ylabel="force per wheel [kN]")
    _legend(ax2, loc="upper left", fontsize=7)
    # The current adhesion curve with the operating point.
    x = core.x[0]
    scen = env.scenario
    if scen is not None:
        key = core.t[0] if scen.schedule.axis == "time" else x[X_S]
        cond = PolachCondition(**dict(zip(("mu_0", "k_a", "k_s", "d", "b"),
                                          scen.schedule.condition_at(key).tolist(), strict=True)))
        contact = core.preset.plant.contact
        v = x[X_V]
        xi = np.linspace(0.0, max(0.3, 1.2 * abs(tr[-1]["creepage"]) if tr else 0.3), 300)
        ax3.plot(xi, polach_force(xi, v, cond, contact) / 1e3, "k-", label=f"mu0 = {cond.mu_0:.3f}")
        if tr:
            ax3.plot([tr[-1]["creepage"]], [tr[-1]["adhesion_force_n"] / 1e3], "ro", label="operating point")
        ax3.set_title(f"{scen.name}: V = {v:.1f} m/s, t = {core.t[0]:.2f} s", fontsize=9)
    ax3.set(xlabel="creepage [-]", ylabel="adhesion force per wheel [kN]")
    _legend(ax3, loc="lower right", fontsize=7)
    ax3.grid(alpha=0.3)
    fig.tight_layout()
    fig.canvas.draw()
    frame = np.asarray(fig.canvas.buffer_rgba())[..., :3].copy()
    if interactive:
        plt.pause(0.001)
    return frame, fig
