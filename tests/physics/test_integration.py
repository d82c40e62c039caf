"""Integration accuracy: the compiled RK4 plant against scipy's DOP853 (rtol 1e-10) over a 2 s slip transient
on each preset.

The reference right-hand side is written here from the paper's equations (6)-(10), (18), (20)-(23) and the
vehicle equation M dV/dt = 2 F_a - R(V) - M g sin(grade), not by calling the kernels. It replays the voltage
sequence the Simulator logged, held over each sample (solve_ivp restarted on every sample interval), with
the rail condition of the segment that covers the interval. Every state must stay within 1e-3 of the
reference, relative to that state's largest magnitude over the run.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from railgym.physics.contact import CONDITIONS
from railgym.physics.rail import RailSchedule
from railgym.physics.simulation import Simulator
from railgym.presets import paper, traction

from ._closed_forms import GRAVITY, motor_params_tuple, paper_motor_rhs, polach

STATES = ("i_sa", "i_sb", "psi_ra", "psi_rb", "omega_m", "v", "s")
BOUND = 1e-3


def _reference_rhs(pre):
    plant = pre.plant
    mp = motor_params_tuple(plant.motor)
    dt, c, veh = plant.drivetrain, plant.contact, plant.vehicle
    j_eqv = dt.j_m + (dt.j_g + dt.j_x + dt.j_w_r + dt.j_w_l) / dt.n_i**2  # (19)
    with_pi = c.formulation == "polach2005"

    def rhs(t, y, u_a, u_b, cond):
        x = y[:7]
        v = x[5]
        wheel_speed = x[4] / dt.n_i * dt.r  # (16)
        v_ref = max(abs(v), c.v_reg)
        xi = (wheel_speed - v) / v_ref  # (23), regularised
        f = polach(xi, v, *cond, c.f_n, c.g, c.a, c.b, c.c11, c.v_reg, with_pi)
        t_load = 2.0 * dt.r * f / dt.n_i  # (18)
        dm = paper_motor_rhs(x[:5], u_a, u_b, t_load, *mp, j_eqv, dt.c_v)
        if veh.mode == "dynamic":
            resistance = veh.davis_a * math.tanh(v / 0.05) + veh.davis_b * v + veh.davis_c * v * abs(v)
            dv = (2.0 * f - resistance) / veh.mass - GRAVITY * math.sin(veh.grade)
        else:
            dv = 0.0
        # states, then the work integrals per wheel: int F dt, int F (omega_w r - V) dt
        return [*dm, dv, v, f, f * (wheel_speed - v)]

    return rhs


def _condition_at(segments, t):
    """The (mu_0, k_a, k_s, d, b) of the last segment starting at or before t (abrupt changes)."""
    name = [n for start, n in segments if start <= t][-1]
    c = CONDITIONS[name]
    return (c.mu_0, c.k_a, c.k_s, c.d, c.b)


def _replay(pre, segments, x0, t0, ts, traj):
    rhs = _reference_rhs(pre)
    n = traj["t"].size
    y = np.r_[x0, 0.0, 0.0]
    scale = np.r_[np.max(np.abs(np.column_stack([traj[k] for k in STATES])), axis=0), 1.0, 1.0]
    atol = 1e-12 * np.maximum(scale, 1e-3)
    out = np.empty((n, 9))
    for k in range(n):
        ta, tb = t0 + k * ts, t0 + (k + 1) * ts
        cond = _condition_at(segments, 0.5 * (ta + tb))
        sol = solve_ivp(rhs, (ta, tb), y, method="DOP853", rtol=1e-10, atol=atol,
                        args=(traj["u_sa"][k], traj["u_sb"][k], cond))
        assert sol.success, sol.message
        y = sol.y[:, -1]
        out[k] = y
    return out


def _traction_case():
    """Traction: dry rail under 1800 N m (below the dry limit at 10 m/s), then very low rail at 1.0 s: the
    wheel runs away (creepage past 1), the drive goes into field weakening and voltage saturation."""
    pre = traction()
    segments = [(0.0, "dry"), (1.0, "very_low")]
    sim = Simulator(pre.plant, RailSchedule.from_segments(segments), drive=pre.drive)
    x0, t0 = sim.x.copy(), sim.t
    traj = sim.run_torque(1800.0, duration=2.0)
    return pre, segments, x0, t0, pre.drive.sample_period, traj, sim


def _paper_case():
    """Paper: the 400 V, 50 Hz supply switched onto the unmagnetised motor at 9 s of the paper's schedule, so
    the 2 s window holds the start-up transient and the dry -> wet change at 10 s."""
    pre = paper()
    segments = [(0.0, "dry"), (10.0, "wet"), (20.0, "low"), (30.0, "very_low")]
    sim = Simulator(pre.plant, RailSchedule.paper(), supply=pre.supply)
    sim.reset(t0=9.0)
    x0, t0 = sim.x.copy(), sim.t
    traj = sim.run_supply(2.0)
    return pre, segments, x0, t0, pre.supply.sample_period, traj, sim


def test_reference_segments_are_the_paper_schedule():
    assert [(s.start, s.name) for s in RailSchedule.paper().segments] == _paper_case()[1]


def _relative_errors(case):
    pre, segments, x0, t0, ts, traj, sim = case
    ref = _replay(pre, segments, x0, t0, ts, traj)
    got = np.column_stack([traj[k] for k in STATES])
    err = np.max(np.abs(got - ref[:, :7]), axis=0) / np.max(np.abs(ref[:, :7]), axis=0)
    return dict(zip(STATES, err, strict=True)), ref, sim


@pytest.mark.parametrize("case", [_traction_case, _paper_case], ids=["traction", "paper"])
def test_plant_matches_dop853(case):
    c = case()
    errors, ref, sim = _relative_errors(c)
    traj = c[5]
    print(f"\n{c[0].name}: substeps/sample {sim.substeps / traj['t'].size:.2f}; max relative error per state:")
    for k, e in errors.items():
        print(f"  {k:8s} {e:.2e}")
    for k, e in errors.items():
        assert e < BOUND, f"{k}: relative error {e:.2e} >= {BOUND} (PlantParams.substep {c[0].plant.substep})"
    # the work integrals the plant accumulates agree too
    np.testing.assert_allclose(sim.work, ref[-1, 7:], rtol=1e-5)


def test_traction_case_really_slips():
    """The transient above is a real slip: creepage far past the very-low peak and a runaway wheel."""
    pre, _, _, _, _, traj, _ = _traction_case()
    after = traj["t"] > 1.0
    assert traj["creepage"][~after].max() < 0.1  # stable creep on dry rail
    assert traj["creepage"][after].max() > 1.0
    assert traj["omega_m"][-1] > 1.8 * traj["omega_m"][0]
    assert np.max(np.hypot(traj["u_sa"], traj["u_sb"])) == pytest.approx(pre.drive.max_voltage, rel=1e-9)
