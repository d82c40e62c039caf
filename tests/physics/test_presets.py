"""Presets: the paper's Table 1-2 values verbatim, and the claims of railgym/presets.py's docstring checked
against closed forms (equivalent circuit, Polach peak, per-unit scaling) and against the simulated plant."""

from __future__ import annotations

import math

import numpy as np
import pytest

from railgym.physics.contact import CONDITIONS, ContactParams, peak
from railgym.physics.rail import RailSchedule
from railgym.physics.simulation import Simulator
from railgym.presets import PRESETS, get_preset, paper, traction

from ._closed_forms import breakdown_torque, motor_params_tuple, thevenin_torque

SQRT_2_3 = math.sqrt(2.0 / 3.0)


def _shaft_limit(pre, condition, v, max_creepage=10.0):
    """The adhesion limit at the motor shaft, 2 r F_max(V) / n_i [N m] (eq. 18 at the Polach peak)."""
    dt = pre.plant.drivetrain
    return 2.0 * dt.r * peak(condition, v, pre.plant.contact, max_creepage=max_creepage)[1] / dt.n_i


def test_registry():
    assert set(PRESETS) == {"paper", "traction"}
    for name in PRESETS:
        assert get_preset(name).name == name


# --------------------------------------------------------------------------------------------------
# paper
# --------------------------------------------------------------------------------------------------


def test_paper_preset_is_table_2():
    pre = paper()
    m, dt = pre.plant.motor, pre.plant.drivetrain
    assert (m.r_s, m.r_r, m.l_s, m.l_r, m.l_m, m.n_p) == (1.54, 1.294, 0.1004, 0.0969, 0.0915, 3)
    assert dt.j_eqv == pytest.approx(0.07, rel=1e-15)
    assert (dt.c_v, dt.r, dt.n_i) == (0.015, 0.34, 7.5)
    assert pre.supply.frequency == 50.0  # f = 50 Hz
    assert pre.supply.sample_period == 1e-3 and pre.drive.sample_period == 1e-3  # the paper's sampling
    assert pre.drive.motor == m


def test_paper_preset_contact_is_the_papers():
    c = paper().plant.contact
    assert (c.f_n, c.g, c.a, c.b, c.c11, c.formulation) == (60e3, 8.4e10, 1.5e-3, 7.5e-3, 4.12, "paper")
    table_1 = {"dry": (0.55, 1, 0.4, 0.6, 0.4), "wet": (0.3, 1, 0.4, 0.2, 0.4), "low": (0.06, 1, 0.4, 0.2, 0.4),
               "very_low": (0.03, 1, 0.4, 0.1, 0.4)}  # (mu_0 from the schedule, k_A, k_S, D, B)
    for name, values in table_1.items():
        cond = CONDITIONS[name]
        assert (cond.mu_0, cond.k_a, cond.k_s, cond.d, cond.b) == values
    sched = paper().schedule
    assert sched.axis == "time" and sched.transition == 0.0
    assert [(s.start, s.condition) for s in sched.segments] == \
        [(0.0, CONDITIONS["dry"]), (10.0, CONDITIONS["wet"]), (20.0, CONDITIONS["low"]), (30.0, CONDITIONS["very_low"])]


def test_paper_preset_speed_reconciliation():
    """50 Hz with n_p = 3: synchronous speed 104.7 rad/s = a wheel surface speed of 4.75 m/s (not 15 m/s);
    the preset runs at a held 4.5 m/s, about 5.2 % slip and 45 N m on the 400 V supply."""
    pre = paper()
    m, dt = pre.plant.motor, pre.plant.drivetrain
    assert pre.supply.amplitude == pytest.approx(400.0 * SQRT_2_3, rel=1e-12)
    w_sync = 2 * math.pi * 50.0 / m.n_p
    assert w_sync == pytest.approx(104.72, abs=0.01)
    assert w_sync / dt.n_i * dt.r == pytest.approx(4.75, abs=0.005)
    assert pre.plant.vehicle.mode == "constant" and pre.plant.vehicle.speed == 4.5
    w = 4.5 * dt.n_i / dt.r
    assert 1.0 - w / w_sync == pytest.approx(0.052, abs=5e-4)
    assert thevenin_torque(*motor_params_tuple(m), pre.supply.amplitude, 50.0, w) == pytest.approx(45.0, abs=0.5)


def test_paper_motor_cannot_slip_the_wheel():
    """The documented reason the paper preset never slips: its breakdown torque (equivalent circuit, 400 V,
    50 Hz; about 108 N m) and its drive's torque limit are below even the very-low adhesion limit at the
    shaft (147 N m at 4.5 m/s, 135 N m at 15 m/s)."""
    pre = paper()
    t_bd = breakdown_torque(*motor_params_tuple(pre.plant.motor), pre.supply.amplitude, 50.0)
    assert t_bd == pytest.approx(108.0, rel=0.03)
    for v, expected in ((4.5, 146.9), (15.0, 135.3)):
        limit = _shaft_limit(pre, "very_low", v)
        assert limit == pytest.approx(expected, abs=0.1)
        assert t_bd < limit
        assert pre.drive.torque_limit < limit


def test_paper_run_stays_below_the_peak_and_the_torque_is_the_motors():
    """The 35 s paper schedule on the supply: the creepage stays far below each condition's peak creepage
    (in the linear creep region, where the slope does not depend on mu, so the rail hardly changes even
    the creepage), and in each segment's steady state the load torque is the motor's equivalent-circuit
    torque at the running speed less viscous friction, whatever the rail."""
    pre = paper()
    sim = Simulator(pre.plant, pre.schedule, supply=pre.supply)
    tr = sim.run_supply(35.0)
    m, dt = pre.plant.motor, pre.plant.drivetrain
    torques, creepages = [], []
    for start, name in ((0.0, "dry"), (10.0, "wet"), (20.0, "low"), (30.0, "very_low")):
        seg = (tr["t"] > start) & (tr["t"] < start + (10.0 if start < 30 else 5.0))
        xi_star = peak(name, 4.5)[0]
        assert tr["creepage"][seg].max() < 0.05 * xi_star
        late = seg & (tr["t"] > start + 3.0)
        w = tr["omega_m"][late][-1]
        t_ss = thevenin_torque(*motor_params_tuple(m), pre.supply.amplitude, 50.0, w) - dt.c_v * w
        # 0.35 % below the continuous-supply value: the supply is held over each 1 ms sample (the inverter's
        # average model); the gap closes as T_s -> 0 (0.01 % at 0.1 ms)
        assert tr["t_l"][late][-1] == pytest.approx(t_ss, rel=5e-3)
        torques.append(tr["t_l"][late][-1])
        creepages.append(tr["creepage"][late][-1])
    assert max(torques) / min(torques) < 1.002
    assert all(a < b for a, b in zip(creepages, creepages[1:], strict=False))


# --------------------------------------------------------------------------------------------------
# traction
# --------------------------------------------------------------------------------------------------


def test_traction_available_torque_exceeds_dry_adhesion_by_20_percent():
    """min(T_max, P_max / omega_m) > 1.2 x 2 r F_max(V) / n_i for V in (0, 15] m/s, omega_m = V n_i / r.
    Near standstill the dry limit tends to about mu_0 F_N (31.6 kN per wheel at xi* = 1.46, with v_reg)."""
    pre = traction()
    dt, d = pre.plant.drivetrain, pre.drive
    speeds = np.r_[np.geomspace(1e-3, 1.0, 15), np.linspace(1.5, 15.0, 28)]
    ratios = []
    for v in speeds:
        limit = _shaft_limit(pre, "dry", v)
        ratios.append(float(d.torque_available(v * dt.n_i / dt.r)) / limit)
    assert min(ratios) > 1.2
    low = _shaft_limit(pre, "dry", 1e-3)
    assert low < 2 * dt.r * 0.55 * 60e3 / dt.n_i  # below mu_0 F_N at the shaft
    assert low > 0.95 * 2 * dt.r * 0.55 * 60e3 / dt.n_i


def test_traction_slip_is_reachable_at_the_peak_speed():
    """Weaker than the 20 % claim but what slip needs: the available torque at the motor speed of the
    adhesion peak, V (1 + xi*) n_i / r, still exceeds the dry limit (at 15 m/s by 16 %)."""
    pre = traction()
    dt, d = pre.plant.drivetrain, pre.drive
    for v in np.linspace(0.5, 15.0, 30):
        xi_star, f_star = peak("dry", v, pre.plant.contact, max_creepage=10.0)
        t_avail = float(d.torque_available(v * (1 + xi_star) * dt.n_i / dt.r))
        assert t_avail > 1.1 * 2 * dt.r * f_star / dt.n_i


def test_traction_drive_current_limit_supports_the_torque_limit():
    """At rated flux the current limit allows more than T_max: 3/2 n_p L_m/L_r psi_n sqrt(I^2 - (psi_n/L_m)^2)."""
    d = traction().drive
    m = d.motor
    i_d = d.flux_ref / m.l_m
    assert m.torque_constant * d.flux_ref * math.sqrt(d.current_limit**2 - i_d**2) > d.torque_limit


def test_traction_preset_documented_figures():
    pre = traction()
    m, dt, c = pre.plant.motor, pre.plant.drivetrain, pre.plant.contact
    u = 1100.0 * SQRT_2_3
    assert pre.supply.amplitude == pytest.approx(u, rel=1e-12) and pre.supply.frequency == 105.0
    assert breakdown_torque(*motor_params_tuple(m), u, 105.0) == pytest.approx(2880.0, rel=5e-3)
    w_sync = 2 * math.pi * 105.0 / m.n_p
    assert w_sync == pytest.approx(329.9, abs=0.05)
    assert w_sync / dt.n_i * dt.r == pytest.approx(14.95, abs=0.005)
    # wheelset inertia, explicit: eq. (19)
    assert dt.j_eqv == pytest.approx(0.77 + (8.0 + 1.6 + 15.0 + 15.0) / 7.5**2, rel=1e-12)
    assert dt.j_eqv == pytest.approx(1.47, abs=0.005) and dt.j_wheel == pytest.approx(82.9, abs=0.05)
    # creep time constant J_wheel V / (2 r^2 k0) (with the vehicle's 2/M): about 6 ms at 15 m/s, 0.4 at 1 m/s
    k0 = c.creep_stiffness(CONDITIONS["dry"])
    inv_m = 2 * dt.r**2 / dt.j_wheel + 2 / pre.plant.vehicle.mass
    assert 15.0 / (k0 * inv_m) == pytest.approx(6e-3, rel=0.05)
    assert 1.0 / (k0 * inv_m) == pytest.approx(0.4e-3, rel=0.05)
    # the Davis resistance is about 1.2 kN at 15 m/s (600 + 20 x 15 + 1.2 x 15^2 = 1170 N)
    assert pre.plant.vehicle.resistance(15.0) == pytest.approx(1170.0, rel=1e-9)


def test_traction_motor_is_a_per_unit_scaling_of_the_modelica_machine():
    """Modelica Buildings IM_200HP_400V_50Hz (R_s 0.01379, R_r 0.007728 Ohm, L_s = L_r 7.842 mH, L_m 7.69 mH,
    J 2.9 kg m^2) to 1100 V, 105 Hz: resistances by k_Z, inductances by k_Z f/f' with one k_Z, power ratio
    k_S = (V'/V)^2 / k_Z about 1.2, inertia by k_S (omega/omega')^2."""
    m = traction().plant.motor
    factors = [m.r_s / 0.01379, m.r_r / 0.007728, m.l_s / 7.842e-3 * 105 / 50, m.l_r / 7.842e-3 * 105 / 50,
               m.l_m / 7.69e-3 * 105 / 50]
    k_z = float(np.mean(factors))
    assert max(factors) / min(factors) < 1.01
    k_s = (1100.0 / 400.0) ** 2 / k_z
    assert k_s == pytest.approx(1.2, abs=0.03)
    assert traction().plant.drivetrain.j_m == pytest.approx(2.9 * k_s * (50.0 / 105.0) ** 2, rel=0.02)


def test_traction_really_slips_on_dry_rail():
    """A full torque command at 10 m/s on dry rail drives the wheel past the dry peak creepage."""
    pre = traction()
    sim = Simulator(pre.plant, RailSchedule.constant("dry"), drive=pre.drive)
    tr = sim.run_torque(pre.drive.torque_limit, duration=1.0)
    xi_star = peak("dry", 10.0, ContactParams())[0]
    assert tr["creepage"].max() > 2 * xi_star
    assert tr["f_a"].max() == pytest.approx(peak("dry", tr["v"][np.argmax(tr["f_a"])])[1], rel=2e-3)
