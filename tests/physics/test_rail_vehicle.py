"""Rail conditions over time and position, the drivetrain relations (15)-(19) and the vehicle's longitudinal
dynamics M dV/dt = 2 F_a - R(V) - M g sin(grade), against closed forms."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from railgym.physics.contact import CONDITIONS, peak
from railgym.physics.drivetrain import DrivetrainParams
from railgym.physics.rail import RailSchedule
from railgym.physics.simulation import Simulator
from railgym.physics.vehicle import VehicleParams
from railgym.presets import traction

from ._closed_forms import GRAVITY

DRY, WET, LOW, VLOW = (CONDITIONS[n].pack() for n in ("dry", "wet", "low", "very_low"))


# --------------------------------------------------------------------------------------------------
# Schedules.
# --------------------------------------------------------------------------------------------------


def test_abrupt_schedule_lookup():
    s = RailSchedule.from_segments([(0.0, "dry"), (5.0, "wet"), (8.0, "low")])
    for key, expected, name in ((-1.0, DRY, "dry"), (0.0, DRY, "dry"), (4.999999, DRY, "dry"), (5.0, WET, "wet"),
                                (7.9, WET, "wet"), (8.0, LOW, "low"), (1e6, LOW, "low")):
        np.testing.assert_array_equal(s.condition_at(key), expected)
        assert s.segment_name(key) == name


@settings(max_examples=100, deadline=None, derandomize=True)
@given(tau=st.floats(0.0, 2.0))
def test_ramped_transition_is_a_linear_blend_of_all_parameters(tau):
    s = RailSchedule.from_segments([(0.0, "dry"), (5.0, "very_low"), (10.0, "wet")], transition=2.0)
    np.testing.assert_allclose(s.condition_at(5.0 + tau), (1 - tau / 2) * DRY + tau / 2 * VLOW, rtol=1e-12)
    np.testing.assert_allclose(s.condition_at(10.0 + tau), (1 - tau / 2) * VLOW + tau / 2 * WET, rtol=1e-12)
    np.testing.assert_array_equal(s.condition_at(4.99), DRY)
    np.testing.assert_array_equal(s.condition_at(7.0), VLOW)
    np.testing.assert_array_equal(s.condition_at(12.5), WET)


def test_paper_schedule():
    """mu_0 = 0.55 (t < 10), 0.3 (10 <= t < 20), 0.06 (20 <= t < 30), 0.03 (30 <= t < 35), Table 1 parameters."""
    s = RailSchedule.paper()
    table_1 = {0.55: (1, 0.4, 0.6, 0.4), 0.3: (1, 0.4, 0.2, 0.4), 0.06: (1, 0.4, 0.2, 0.4), 0.03: (1, 0.4, 0.1, 0.4)}
    for t in np.linspace(0.0, 34.999, 3501):
        mu_0 = 0.55 if t < 10 else 0.3 if t < 20 else 0.06 if t < 30 else 0.03
        np.testing.assert_array_equal(s.condition_at(t), (mu_0, *table_1[mu_0]))


def test_patch_constructor():
    s = RailSchedule.patch(base="dry", patch="low", start=100.0, length=50.0)
    assert s.axis == "position"
    assert [seg.start for seg in s.segments] == [0.0, 100.0, 150.0]
    assert [seg.name for seg in s.segments] == ["dry", "low", "dry"]


def _constant_speed_traction(speed, schedule, t_cmd, duration):
    pre = traction()
    plant = dataclasses.replace(pre.plant, vehicle=VehicleParams(mode="constant", speed=speed))
    sim = Simulator(plant, schedule, drive=pre.drive)
    return sim, sim.run_torque(t_cmd, duration=duration)


@pytest.mark.parametrize("transition", [0.0, 10.0])
def test_position_patch_seen_by_a_moving_vehicle(transition):
    """A 50 m very-low patch at 100 m, passed at a held 15 m/s: the rail's mu_0 logged at each sample is the
    patch's exactly where the position is in [100, 150) m (linearly blended over the first 10 m when ramped),
    i.e. from t = 100/15 s to 150/15 s."""
    sched = RailSchedule.patch(base="dry", patch="very_low", start=100.0, length=50.0, transition=transition)
    sim, tr = _constant_speed_traction(15.0, sched, 500.0, 12.0)
    s, mu = tr["s"], tr["mu_0"]
    inside = (s >= 100.0) & (s < 150.0)
    if transition == 0.0:
        np.testing.assert_array_equal(mu[inside], 0.03)
    else:
        blend = np.clip((s - 100.0) / transition, 0.0, 1.0)
        np.testing.assert_allclose(mu[inside], 0.55 + (0.03 - 0.55) * blend[inside], rtol=1e-9)
    ramp_out = (s >= 150.0) & (s < 150.0 + transition)
    outside = ~inside & ~ramp_out
    np.testing.assert_array_equal(mu[outside], 0.55)
    ts = sim.drive.sample_period
    first = tr["t"][np.argmax(inside)]
    assert abs(first - 100.0 / 15.0) <= ts
    assert abs(tr["t"][np.flatnonzero(inside)[-1]] - 150.0 / 15.0) <= ts
    # the contact feels it: on dry rail the wheel carries the shaft torque, F_a = n_i (T_e - C_v omega_m) / (2 r)
    # (eq. 18 in the steady state; 1 % because T_e is logged at the sample instants and its sample average
    # is 0.9 % lower here, see test_drive's xfail); on the patch the force cannot exceed the very-low peak
    dry = (s > 50.0) & (s < 100.0)
    dt = sim.plant.drivetrain
    np.testing.assert_allclose(tr["f_a"][dry], dt.n_i * (tr["t_e"][dry] - dt.c_v * tr["omega_m"][dry]) / (2 * dt.r),
                               rtol=1e-2)
    assert tr["f_a"][dry].min() > 5e3
    assert tr["f_a"][inside & (s > 100.0 + transition)].max() <= peak("very_low", 15.0)[1]
    assert tr["creepage"][inside].max() > 10 * tr["creepage"][(s > 50.0) & (s < 100.0)].max()


def test_constant_speed_mode_holds_the_speed():
    sim, tr = _constant_speed_traction(12.0, RailSchedule.constant("wet"), 3000.0, 1.0)
    assert np.all(tr["v"] == 12.0)
    np.testing.assert_allclose(tr["s"], 12.0 * tr["t"], rtol=1e-12)
    assert tr["creepage"].max() > 0.1  # the wheel slips, the vehicle does not move differently


# --------------------------------------------------------------------------------------------------
# Drivetrain, eqs (15)-(19).
# --------------------------------------------------------------------------------------------------


def test_drivetrain_relations():
    d = DrivetrainParams(n_i=7.5, r=0.34, j_m=0.77, j_g=8.0, j_x=1.6, j_w_r=15.0, j_w_l=15.0, c_v=0.04)
    assert d.j_eqv == pytest.approx(0.77 + (8.0 + 1.6 + 15.0 + 15.0) / 56.25, rel=1e-15)  # (19)
    assert d.j_wheel == pytest.approx(d.j_eqv * 56.25, rel=1e-15)
    assert d.wheel_speed(300.0) == pytest.approx(40.0, rel=1e-15)  # (16)
    assert d.load_torque(20e3) == pytest.approx(2 * 0.34 * 20e3 / 7.5, rel=1e-15)  # (18), two wheels
    rng = np.random.default_rng(12)
    f = rng.uniform(-3e4, 3e4, 10)
    np.testing.assert_allclose(d.adhesion_force(d.load_torque(f)), f, rtol=1e-14)


def test_davis_resistance_is_odd_and_grade_force():
    v = VehicleParams(mode="dynamic", mass=50e3, davis_a=600.0, davis_b=20.0, davis_c=1.2, grade=0.01)
    speeds = np.array([0.5, 1.0, 15.0, 30.0])
    np.testing.assert_allclose(v.resistance(speeds), 600 * np.tanh(speeds / 0.05) + 20 * speeds + 1.2 * speeds**2)
    np.testing.assert_allclose(v.resistance(-speeds), -v.resistance(speeds))
    assert v.resistance(0.0) == 0.0
    assert v.grade_force == pytest.approx(50e3 * GRAVITY * math.sin(0.01), rel=1e-15)


# --------------------------------------------------------------------------------------------------
# Dynamic vehicle.
# --------------------------------------------------------------------------------------------------


def _dynamic_traction(speed, davis=(0.0, 0.0, 0.0), grade=0.0, c_v=None, mass=50e3):
    pre = traction()
    veh = VehicleParams(mode="dynamic", speed=speed, mass=mass, davis_a=davis[0], davis_b=davis[1],
                        davis_c=davis[2], grade=grade)
    dt = pre.plant.drivetrain if c_v is None else dataclasses.replace(pre.plant.drivetrain, c_v=c_v)
    plant = dataclasses.replace(pre.plant, vehicle=veh, drivetrain=dt)
    return Simulator(plant, RailSchedule.constant("dry"), drive=pre.drive), plant


def test_vehicle_momentum_balance():
    """M (V(T) - V(0)) = 2 int F_a dt - A T - B (s(T) - s(0)) - M g sin(grade) T, for C = 0 and V >> the
    0.05 m/s Davis smoothing speed; int F_a dt is the plant's own work integral, under traction torque."""
    m, a, b, grade = 50e3, 600.0, 20.0, 0.01
    sim, _ = _dynamic_traction(10.0, davis=(a, b, 0.0), grade=grade, mass=m)
    v0, s0 = sim.x[5], sim.x[6]
    tr = sim.run_torque(1500.0, duration=2.0)
    t_end = tr["t"][-1]
    impulse = 2 * sim.work[0] - a * t_end - b * (tr["s"][-1] - s0) - m * GRAVITY * math.sin(grade) * t_end
    assert m * (tr["v"][-1] - v0) == pytest.approx(impulse, rel=1e-9)
    assert tr["v"][-1] > v0 + 0.05  # it accelerated


def _coast(davis, grade, c_v, v0, duration):
    sim, plant = _dynamic_traction(v0, davis=davis, grade=grade, c_v=c_v)
    tr = sim.run_torque(0.0, duration=duration)
    dt = plant.drivetrain
    # rolling without slip: the wheelset's inertia adds J_wheel / r^2 to the mass, the motor's viscous
    # friction c_v omega_m acts at the rail as c_v n_i^2 / r^2 V
    m_eff = plant.vehicle.mass + dt.j_wheel / dt.r**2
    b_eff = davis[1] + dt.c_v * dt.n_i**2 / dt.r**2
    return tr, m_eff, b_eff, plant


def test_coasting_with_linear_resistance_and_grade():
    """M_eff dV/dt = -(A + B_eff V) - M g sin(grade): V = (V0 + c/b) exp(-b t) - c/b, b = B_eff/M_eff,
    c = (A + M g sin(grade))/M_eff; s = (V0 + c/b)(1 - exp(-b t))/b - c t/b."""
    tr, m_eff, b_eff, plant = _coast((600.0, 20.0, 0.0), 0.005, None, 15.0, 10.0)
    t = tr["t"]
    b = b_eff / m_eff
    c = (600.0 + plant.vehicle.mass * GRAVITY * math.sin(0.005)) / m_eff
    v_closed = (15.0 + c / b) * np.exp(-b * t) - c / b
    s_closed = (15.0 + c / b) * (1 - np.exp(-b * t)) / b - c * t / b
    np.testing.assert_allclose(tr["v"], v_closed, rtol=2e-4)
    np.testing.assert_allclose(tr["s"], s_closed, rtol=2e-4)
    assert 15.0 - tr["v"][-1] > 0.5  # a real deceleration
    assert np.abs(tr["t_e"][t > 0.2]).max() < 1.0  # the drive holds zero torque after its start-up transient


def test_coasting_with_quadratic_resistance():
    """A = B = 0, c_v = 0: M_eff dV/dt = -C V^2, so V = V0 / (1 + C V0 t / M_eff), s = M_eff/C ln(1 + C V0 t/M_eff)."""
    tr, m_eff, b_eff, _ = _coast((0.0, 0.0, 30.0), 0.0, 0.0, 20.0, 10.0)
    assert b_eff == 0.0
    t = tr["t"]
    k = 30.0 * 20.0 / m_eff
    np.testing.assert_allclose(tr["v"], 20.0 / (1 + k * t), rtol=2e-4)
    np.testing.assert_allclose(tr["s"], m_eff / 30.0 * np.log1p(k * t), rtol=2e-4)


def test_coasting_on_a_grade_alone_is_constant_deceleration():
    tr, m_eff, _, plant = _coast((0.0, 0.0, 0.0), -0.02, 0.0, 5.0, 4.0)  # downhill
    t = tr["t"]
    acc = -plant.vehicle.mass * GRAVITY * math.sin(-0.02) / m_eff
    np.testing.assert_allclose(tr["v"], 5.0 + acc * t, rtol=2e-4)
    np.testing.assert_allclose(tr["s"], 5.0 * t + 0.5 * acc * t**2, rtol=2e-4)
