"""The six-state discrete model: RK4-map Jacobian, Euler vs the printed eq. (13), RK4 accuracy."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from railgym.estimation.model import (
    ADAPTIVE_MAX_ANGLE,
    ADAPTIVE_MAX_SUBSTEPS,
    DISCRETISATIONS,
    continuous_jacobian,
    continuous_rhs,
    motor_block,
    transition,
    transition_jacobian,
)
from railgym.physics.motor import MotorParams

TS = 1e-3
U = np.array([310.0, -95.0])


def _states(n, seed=3):
    rng = np.random.default_rng(seed)
    base = np.array([20.0, -10.0, 0.8, -0.3, 99.0, 40.0])
    spread = np.array([15.0, 15.0, 0.3, 0.3, 30.0, 40.0])
    return base + spread * rng.uniform(-1.0, 1.0, size=(n, 6))


@pytest.mark.parametrize("disc", ["rk4", "euler", "rk4x2", "adaptive"])
def test_discrete_jacobian_matches_central_differences(disc):
    m = motor_block()
    for x in _states(5):
        fx, jac = transition_jacobian(x, U, m, TS, disc)
        np.testing.assert_array_equal(fx, transition(x, U, m, TS, disc))
        fd = np.empty((6, 6))
        for j in range(6):
            h = 1e-5 * max(1.0, abs(x[j]))
            e = np.zeros(6)
            e[j] = h
            fd[:, j] = (transition(x + e, U, m, TS, disc) - transition(x - e, U, m, TS, disc)) / (2.0 * h)
        # Central differences are O(h^2) ~ 1e-10 here (the map is polynomial of low degree in x).
        np.testing.assert_allclose(jac, fd, rtol=0.0, atol=1e-8 * np.abs(jac).max())
        # The load torque is a random walk: the last row of F is e_6 exactly.
        np.testing.assert_array_equal(jac[5], np.eye(6)[5])


def _printed_ae_be(x, p: MotorParams, j_eqv, c_v):
    """A_e(x) and B_e of eq. (13) as printed, except A_e[5, 5] = 0 (dT_L/dt = 0, not 1)."""
    s = p.sigma
    ca = p.r_s / (s * p.l_s) + p.l_m**2 * p.r_r / (s * p.l_s * p.l_r**2)
    cfr = p.l_m * p.r_r / (s * p.l_s * p.l_r**2)
    cfw = p.l_m / (s * p.l_s * p.l_r)
    we = p.n_p * x[4]
    kj = 3.0 * p.n_p * p.l_m / (2.0 * j_eqv * p.l_r)
    a = np.array([
        [-ca, 0.0, cfr, cfw * we, 0.0, 0.0],
        [0.0, -ca, -cfw * we, cfr, 0.0, 0.0],
        [p.r_r * p.l_m / p.l_r, 0.0, -p.r_r / p.l_r, -we, 0.0, 0.0],
        [0.0, p.r_r * p.l_m / p.l_r, we, -p.r_r / p.l_r, 0.0, 0.0],
        [-kj * x[3], kj * x[2], 0.0, 0.0, -c_v / j_eqv, -1.0 / j_eqv],
        [0.0] * 6,
    ])
    b = np.zeros((6, 2))
    b[0, 0] = b[1, 1] = 1.0 / (s * p.l_s)
    return a, b


def test_euler_model_is_the_printed_eq13_with_dtl_zero():
    """f_euler(x, u) = x + T_s (A_e(x) x + B_e u) with the printed A_e (its 3/2 torque constant in the speed
    row) and A_e[5, 5] = 0; its Jacobian is I + T_s dg/dx, which differs from I + T_s A_e(x) exactly by the
    derivative of A_e's state dependence."""
    p = MotorParams.paper()
    j_eqv, c_v = 0.07, 0.015
    m = p.pack(j_eqv, c_v)
    for x in _states(4, seed=5):
        a_e, b_e = _printed_ae_be(x, p, j_eqv, c_v)
        np.testing.assert_allclose(transition(x, U, m, TS, "euler"), x + TS * (a_e @ x + b_e @ U),
                                   rtol=1e-13, atol=1e-12)
        np.testing.assert_allclose(continuous_rhs(x, U, m), a_e @ x + b_e @ U, rtol=1e-12, atol=1e-9)
        _, f_jac = transition_jacobian(x, U, m, TS, "euler")
        jac = continuous_jacobian(x, m)
        np.testing.assert_allclose(f_jac, np.eye(6) + TS * jac, rtol=1e-14, atol=1e-15)
        extra = np.zeros((6, 6))
        cfw = m[10]
        kj = 1.5 * p.n_p * p.l_m / (j_eqv * p.l_r)
        extra[0, 4] = cfw * p.n_p * x[3]
        extra[1, 4] = -cfw * p.n_p * x[2]
        extra[2, 4] = -p.n_p * x[3]
        extra[3, 4] = p.n_p * x[2]
        extra[4, 2] = kj * x[1]
        extra[4, 3] = -kj * x[0]
        np.testing.assert_allclose(jac, a_e + extra, rtol=1e-12, atol=1e-9)


def test_rk4_step_is_fourth_order_against_a_tight_ode_solution():
    """One RK4 step with u held vs DOP853 at rtol 1e-13: the local error falls as h^5, and at 1 ms it is
    below 1e-4 of the step's own change (measured 4e-5: 0.8 mA on a 21 A current step)."""
    m = motor_block()
    x0 = np.array([25.0, 5.0, 0.9, 0.1, 99.0, 42.0])
    errs, rel = [], []
    for h in (2e-3, 1e-3, 5e-4):
        ref = solve_ivp(lambda _t, y: continuous_rhs(y, U, m), (0.0, h), x0, method="DOP853", rtol=1e-13,
                        atol=1e-14).y[:, -1]
        err = np.abs(transition(x0, U, m, h, "rk4") - ref)
        errs.append(err.max())
        rel.append(err.max() / np.abs(ref - x0).max())
    order = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    assert np.all(order > 4.5), (errs, order)
    assert rel[1] < 1e-4, rel


@pytest.mark.parametrize("omega", [0.0, 30.0, 99.0, 101.0, -250.0, 1.0e4, np.inf, np.nan])
def test_adaptive_takes_the_fewest_substeps_within_the_angle_bound(omega):
    """"adaptive" (code -1) equals k RK4 substeps bit for bit, k the fewest that turn n_p |omega| T_s / k <=
    0.3 rad, at least 1 and at most 16 (a non-finite speed takes 16)."""
    m = motor_block()
    n_p = MotorParams.paper().n_p
    x = np.array([20.0, -10.0, 0.8, -0.3, omega, 40.0])
    assert ADAPTIVE_MAX_ANGLE == 0.3 and ADAPTIVE_MAX_SUBSTEPS == 16
    angle = n_p * abs(omega) * TS
    k = 16 if not np.isfinite(angle) else int(min(16, max(1, np.ceil(angle / 0.3))))
    np.testing.assert_array_equal(_kernel_step(x, m, DISCRETISATIONS["adaptive"]), _kernel_step(x, m, k))
    if np.isfinite(omega):
        assert transition(x, U, m, TS, "adaptive").tolist() == _kernel_step(x, m, k).tolist()
        if k > 1:  # one substep fewer would turn more than the bound
            assert angle / (k - 1) > 0.3


def _kernel_step(x, m, code):
    from railgym.estimation.model import MODEL_WORK_ROWS, model_step_kernel

    out, work = np.empty(6), np.zeros((MODEL_WORK_ROWS, 6))
    model_step_kernel(np.asarray(x, float), U[0], U[1], m, TS, code, out, work)
    return out
