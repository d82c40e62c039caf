"""Induction motor, paper eqs (6)-(10), (12), (17): printed equations, steady state against the equivalent
circuit, the analytic Jacobian, and the energy balance that fixes the 3/2 torque constant."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from railgym.physics import motor
from railgym.physics.motor import MotorParams
from railgym.presets import traction

from ._closed_forms import breakdown_torque, motor_params_tuple, paper_motor_rhs, thevenin_torque

PAPER = MotorParams.paper()
TRACTION = traction().plant.motor
# (motor, phase-peak voltage [V], supply frequency [Hz], J [kg m^2], C_v [N m s/rad]) at rated conditions
MACHINES = {
    "paper": (PAPER, 400.0 * math.sqrt(2.0 / 3.0), 50.0, 0.07, 0.015),
    "traction": (TRACTION, 1100.0 * math.sqrt(2.0 / 3.0), 105.0, 1.47, 0.04),
}


def _random_states(rng, n, i_scale, psi_scale, w_scale):
    return np.column_stack([rng.normal(0, i_scale, (n, 2)), rng.normal(0, psi_scale, (n, 2)),
                            rng.uniform(-w_scale, w_scale, n)])


def test_parameters_and_derived_quantities():
    m = PAPER
    assert m.sigma == pytest.approx(1.0 - 0.0915**2 / (0.1004 * 0.0969), rel=1e-15)  # (12)
    assert m.torque_constant == pytest.approx(1.5 * 3 * 0.0915 / 0.0969, rel=1e-15)
    assert m.rotor_time_constant == pytest.approx(0.0969 / 1.294, rel=1e-15)


@pytest.mark.parametrize("name", list(MACHINES))
def test_derivative_matches_printed_equations(name):
    m, _, _, j, cv = MACHINES[name]
    rng = np.random.default_rng(6)
    for x in _random_states(rng, 50, 100.0, 1.0, 400.0):
        u = rng.normal(0, 300.0, 2)
        t_l = rng.normal(0, 100.0)
        got = motor.derivative(x, u, t_l, m, j_eqv=j, c_v=cv)
        ref = paper_motor_rhs(x, u[0], u[1], t_l, *motor_params_tuple(m), j, cv)
        np.testing.assert_allclose(got, ref, rtol=1e-11, atol=1e-9 * np.abs(ref).max())


def test_electromagnetic_torque_closed_form_and_batch():
    rng = np.random.default_rng(7)
    xs = _random_states(rng, 20, 50.0, 1.0, 100.0)
    kt = 1.5 * 3 * 0.0915 / 0.0969
    expected = kt * (xs[:, 2] * xs[:, 1] - xs[:, 3] * xs[:, 0])
    np.testing.assert_allclose(motor.electromagnetic_torque(xs, PAPER), expected, rtol=1e-14)
    assert motor.electromagnetic_torque(xs[0], PAPER) == pytest.approx(expected[0], rel=1e-14)


def test_rotation_equivariance():
    """The stationary (alpha, beta) model has no preferred axis: rotating currents, fluxes and voltage by
    any angle rotates their derivatives by the same angle and leaves the speed derivative unchanged."""
    rng = np.random.default_rng(8)
    for x in _random_states(rng, 20, 50.0, 1.0, 200.0):
        u = rng.normal(0, 300.0, 2)
        th = rng.uniform(0, 2 * math.pi)
        r = np.array([[math.cos(th), -math.sin(th)], [math.sin(th), math.cos(th)]])
        xr = np.r_[r @ x[:2], r @ x[2:4], x[4]]
        d0 = motor.derivative(x, u, 5.0, PAPER)
        d1 = motor.derivative(xr, r @ u, 5.0, PAPER)
        np.testing.assert_allclose(d1[:2], r @ d0[:2], rtol=1e-10, atol=1e-8)
        np.testing.assert_allclose(d1[2:4], r @ d0[2:4], rtol=1e-10, atol=1e-8)
        assert d1[4] == pytest.approx(d0[4], rel=1e-10, abs=1e-10)


# --------------------------------------------------------------------------------------------------
# Steady state.
# --------------------------------------------------------------------------------------------------


def _steady_state_phasor(m, u_peak, f, omega_m):
    """The sinusoidal steady state at fixed speed: with the voltage on the alpha axis at t = 0, the
    electrical states rotate at omega_s, so dx/dt = omega_s * (-x_b, x_a) per (alpha, beta) pair. The
    residual is affine in the electrical states at fixed speed; it is assembled column by column from the
    model's own derivative (a black box) and solved."""
    ws = 2 * math.pi * f

    def residual(e):
        d = motor.derivative(np.r_[e, omega_m], [u_peak, 0.0], 0.0, m)
        return d[:4] - ws * np.array([-e[1], e[0], -e[3], e[2]])

    c = residual(np.zeros(4))
    a = np.column_stack([residual(np.eye(4)[k]) - c for k in range(4)])
    e = np.linalg.solve(a, -c)
    assert np.abs(residual(e)).max() < 1e-9 * np.abs(c).max()
    return np.r_[e, omega_m]


@pytest.mark.parametrize("name", list(MACHINES))
def test_steady_state_torque_against_equivalent_circuit(name):
    m, u, f, _, _ = MACHINES[name]
    w_sync = 2 * math.pi * f / m.n_p
    for slip in (-1.0, -0.3, -0.05, -0.01, 0.005, 0.02, 0.05, 0.1, 0.3, 0.6, 1.0, 1.5):
        omega = w_sync * (1.0 - slip)
        ref = thevenin_torque(*motor_params_tuple(m), u, f, omega)
        x = _steady_state_phasor(m, u, f, omega)
        assert motor.electromagnetic_torque(x, m) == pytest.approx(ref, rel=1e-8)
        assert motor.steady_state_torque(m, u, f, omega) == pytest.approx(ref, rel=1e-10)
        assert np.sign(ref) == np.sign(slip)  # motoring below, generating above synchronous speed


def test_breakdown_torque_is_the_maximum():
    for m, u, f, _, _ in MACHINES.values():
        w_sync = 2 * math.pi * f / m.n_p
        slips = np.linspace(1e-4, 1.0, 20001)
        t = [thevenin_torque(*motor_params_tuple(m), u, f, w_sync * (1 - s)) for s in slips]
        assert breakdown_torque(*motor_params_tuple(m), u, f) == pytest.approx(max(t), rel=1e-6)


def _integrate_at_fixed_speed(m, u_peak, f, omega_m, t_end):
    ws = 2 * math.pi * f

    def rhs(t, e):
        d = motor.derivative(np.r_[e, omega_m], [u_peak * math.cos(ws * t), u_peak * math.sin(ws * t)], 0.0, m)
        return d[:4]  # omega held

    sol = solve_ivp(rhs, (0.0, t_end), np.zeros(4), method="DOP853", rtol=1e-10, atol=1e-10, dense_output=True)
    assert sol.success
    return sol


@pytest.mark.parametrize("slip", [0.0, 0.05, 0.3, -0.05])
def test_time_domain_steady_state_torque(slip):
    """Integrate the electrical states from rest at a held speed (paper motor, 400 V, 50 Hz) until the
    transient has died out (16 rotor time constants): the torque is the equivalent circuit's, and zero at
    synchronous speed."""
    m, u, f, _, _ = MACHINES["paper"]
    omega = 2 * math.pi * f / m.n_p * (1.0 - slip)
    sol = _integrate_at_fixed_speed(m, u, f, omega, 1.2)
    ref = thevenin_torque(*motor_params_tuple(m), u, f, omega)
    t_end = [motor.electromagnetic_torque(np.r_[sol.sol(t), omega], m) for t in np.linspace(1.18, 1.2, 11)]
    if slip == 0.0:
        assert np.max(np.abs(t_end)) < 1e-6
        # and the rotor current is zero: psi_r = L_m i_s
        e = sol.sol(1.2)
        np.testing.assert_allclose(e[2:4], m.l_m * e[:2], atol=1e-8)
    else:
        np.testing.assert_allclose(t_end, ref, rtol=1e-6)


# --------------------------------------------------------------------------------------------------
# Jacobian.
# --------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", list(MACHINES))
def test_jacobian_against_central_differences(name):
    m, _, _, j, cv = MACHINES[name]
    rng = np.random.default_rng(9)
    for x in _random_states(rng, 25, 200.0, 1.0, 400.0):
        u = rng.normal(0, 300.0, 2)
        t_l = rng.normal(0, 100.0)
        jac = motor.jacobian(x, m, j_eqv=j, c_v=cv)
        assert jac.shape == (5, 6)
        z = np.r_[x, t_l]
        fd = np.empty((5, 6))
        for k in range(6):
            h = 1e-6 * max(1.0, abs(z[k]))
            zp, zm = z.copy(), z.copy()
            zp[k] += h
            zm[k] -= h
            fd[:, k] = (motor.derivative(zp[:5], u, zp[5], m, j, cv) - motor.derivative(zm[:5], u, zm[5], m, j, cv)) \
                / (2 * h)
        scale = np.abs(fd).max(axis=1, keepdims=True)
        np.testing.assert_allclose(jac, fd, rtol=1e-6, atol=1e-8 * scale.max())
        np.testing.assert_allclose(jac / scale, fd / scale, atol=1e-7)


# --------------------------------------------------------------------------------------------------
# Energy balance.
# --------------------------------------------------------------------------------------------------


def _powers(x, u, m):
    """(electrical input, air-gap power T_e omega, copper losses, magnetic energy W), amplitude-invariant."""
    i_s, psi_r, w = x[0:2], x[2:4], x[4]
    i_r = (psi_r - m.l_m * i_s) / m.l_r
    te = 1.5 * m.n_p * m.l_m / m.l_r * (psi_r[0] * i_s[1] - psi_r[1] * i_s[0])
    p_in = 1.5 * float(u @ i_s)
    p_cu = 1.5 * (m.r_s * float(i_s @ i_s) + m.r_r * float(i_r @ i_r))
    energy = 0.75 * (m.l_s * float(i_s @ i_s) + 2 * m.l_m * float(i_s @ i_r) + m.l_r * float(i_r @ i_r))
    return p_in, te * w, p_cu, energy


def test_power_balance_pointwise():
    """At any state and voltage: 3/2 u.i = T_e omega + copper losses + dW/dt (dW/dt by the chain rule on the
    model's derivative)."""
    rng = np.random.default_rng(10)
    for name in MACHINES:
        m = MACHINES[name][0]
        for x in _random_states(rng, 30, 100.0, 1.0, 300.0):
            u = rng.normal(0, 300.0, 2)
            dx = motor.derivative(x, u, 0.0, m)
            h = 1e-7
            w_plus = _powers(x + h * dx, u, m)[3]
            w_minus = _powers(x - h * dx, u, m)[3]
            dw = (w_plus - w_minus) / (2 * h)  # exact for a quadratic W up to rounding
            p_in, p_mech, p_cu, _ = _powers(x, u, m)
            scale = abs(p_in) + abs(p_mech) + p_cu + abs(dw)
            assert abs(p_in - p_mech - p_cu - dw) < 1e-7 * scale


def test_energy_balance_over_transient():
    """Direct-on-line start of the paper motor (400 V, 50 Hz, from rest and unmagnetised) against a 10 N m
    load for 0.5 s. Electrical: E_in = E_airgap + E_cu + dW. Mechanical (the model's own speed equation):
    E_airgap = dKE + E_friction + E_load. Together they fix the torque constant at 3/2; the printed eq. (17)
    constant n_p L_m / L_r would leave a third of the air-gap energy unaccounted for."""
    m, u_pk, f, j, cv = MACHINES["paper"]
    t_load = 10.0
    ws = 2 * math.pi * f

    def volts(t):
        return np.array([u_pk * math.cos(ws * t), u_pk * math.sin(ws * t)])

    def rhs(t, y):
        x = y[:5]
        u = volts(t)
        dx = motor.derivative(x, u, t_load, m, j_eqv=j, c_v=cv)
        p_in, p_mech, p_cu, _ = _powers(x, u, m)
        w = x[4]
        return np.r_[dx, p_in, p_mech, p_cu, cv * w * w, t_load * w]

    sol = solve_ivp(rhs, (0.0, 0.5), np.zeros(10), method="DOP853", rtol=1e-11, atol=1e-9)
    assert sol.success
    y0, y1 = sol.y[:, 0], sol.y[:, -1]
    e_in, e_mech, e_cu, e_fric, e_load = y1[5:]
    d_w = _powers(y1[:5], volts(0.5), m)[3] - _powers(y0[:5], volts(0.0), m)[3]
    d_ke = 0.5 * j * (y1[4] ** 2 - y0[4] ** 2)
    assert y1[4] > 80.0  # it did start: a real transient
    assert e_mech > 0.3 * e_in
    assert abs(e_in - e_mech - e_cu - d_w) < 1e-8 * e_in
    assert abs(e_mech - d_ke - e_fric - e_load) < 1e-8 * e_in
    # with the printed eq. (17) torque constant the electrical balance fails by E_airgap / 3
    assert abs(e_in - (2.0 / 3.0) * e_mech - e_cu - d_w) > 0.1 * e_in
