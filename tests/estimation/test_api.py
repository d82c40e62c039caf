"""The Python API: validation, step == run, reset, diagnostics, sigma-point weights, sensors, adhesion."""

from __future__ import annotations

import numpy as np
import pytest

from railgym.estimation import (
    DEFAULT_P0,
    EKF,
    PAPER_Q,
    PAPER_R,
    UKF,
    CurrentSensor,
    adhesion_force,
    adhesion_force_estimate,
    adhesion_kernel,
    current_sensor_kernel,
    draw_current_noise,
    merwe_weights,
)
from railgym.physics.drivetrain import DrivetrainParams
from railgym.physics.motor import MotorParams

N = 1500


@pytest.mark.parametrize("cls", [EKF, UKF])
def test_step_by_step_equals_one_compiled_run(cls, paper_run):
    u, z = paper_run["u"][:N], paper_run["z"][:N]
    a, b = cls(), cls()
    x_steps = np.array([a.step(u[k], z[k]) for k in range(N)])
    x_run, p_diag, diag = b.run(u, z, return_covariance=True, return_diagnostics=True)
    np.testing.assert_array_equal(x_steps, x_run)
    np.testing.assert_array_equal(a.P, b.P)
    np.testing.assert_array_equal(p_diag[-1], np.diag(b.P))
    assert a.diagnostics == b.diagnostics
    assert diag[-1, 1] == pytest.approx(np.trace(b.P), rel=1e-15)
    assert a.steps == b.steps == N


@pytest.mark.parametrize("cls", [EKF, UKF])
def test_run_continues_and_reset_restarts(cls, paper_run):
    u, z = paper_run["u"][:N], paper_run["z"][:N]
    f = cls()
    whole = f.run(u, z)
    f.reset()
    first, second = f.run(u[:700], z[:700]), f.run(u[700:], z[700:])
    np.testing.assert_array_equal(np.vstack([first, second]), whole)
    f.reset(x0=np.ones(6), P0=2.0 * DEFAULT_P0)
    np.testing.assert_array_equal(f.x, np.ones(6))
    np.testing.assert_array_equal(f.P, 2.0 * DEFAULT_P0)
    assert f.recoveries == 0 and f.steps == 0
    f.reset()  # keeps the last x0 / P0 given
    np.testing.assert_array_equal(f.x, np.ones(6))


def test_innovations_are_consistent(paper_run):
    """Mean normalised innovation squared ~ dim(z) = 2 once converged (measured 2.15 on seconds 1-10)."""
    for cls in (EKF, UKF):
        _, diag = cls().run(paper_run["u"][:10_000], paper_run["z"][:10_000], return_diagnostics=True)
        assert 1.8 < diag[1000:, 0].mean() < 2.5
        assert np.all(diag[:, 2] == 0.0)


def test_ukf_reduces_to_ekf_for_a_tight_prior(paper_run):
    """With P -> 0 the unscented transform is the linearisation: one UKF and one EKF step agree. (With the
    redrawn sigma set, whose Pxz and Pzz include Q as the EKF's do; the paper's propagated set leaves Q
    out of them, a difference of Q/R ~ 6e-5 in the current gain.)"""
    x0 = paper_run["x"][4999]
    p0 = 1e-8 * np.diag([1.0, 1.0, 1e-2, 1e-2, 1e2, 1e2])
    e, uk = EKF(x0=x0, P0=p0), UKF(x0=x0, P0=p0, redraw_sigma_points=True)
    xe, xu = e.step(paper_run["u"][5000], paper_run["z"][5000]), uk.step(paper_run["u"][5000], paper_run["z"][5000])
    np.testing.assert_allclose(xu, xe, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(uk.P, e.P, rtol=1e-5, atol=1e-6 * np.abs(e.P).max())


@pytest.mark.parametrize(("alpha", "beta", "kappa"), [(1.0, 0.0, 1.0), (0.5, 2.0, 0.0), (1e-3, 2.0, 0.0)])
def test_merwe_weights(alpha, beta, kappa):
    wm, wc = merwe_weights(6, alpha, beta, kappa)
    assert wm.shape == wc.shape == (13,)
    assert wm.sum() == pytest.approx(1.0, abs=1e-9)
    assert wc.sum() == pytest.approx(1.0 + 1.0 - alpha**2 + beta, abs=1e-9)
    np.testing.assert_array_equal(wm[1:], wc[1:])
    if (alpha, beta, kappa) == (1.0, 0.0, 1.0):  # the paper's: lambda = 1, W_0 = 1/7, W_i = 1/14
        np.testing.assert_allclose(wm, [1 / 7] + [1 / 14] * 12)
        np.testing.assert_allclose(UKF().weights[1], wc)


# ----------------------------------------------------------------------------------------------------
# Validation.
# ----------------------------------------------------------------------------------------------------

BAD_KWARGS = [
    ({"Q": np.eye(5)}, "Q must have shape"),
    ({"Q": np.diag([1.0, 1, 1, 1, 1, np.nan])}, "Q must be finite"),
    ({"Q": np.diag([1.0, 1, 1, 1, 1, -1])}, "Q must be positive definite"),
    ({"Q": np.eye(6) + np.triu(np.ones((6, 6)), 1)}, "Q must be symmetric"),
    ({"R": np.eye(3)}, "R must have shape"),
    ({"R": np.zeros((2, 2))}, "R must be positive definite"),
    ({"ts": 0.0}, "ts must be in"),
    ({"ts": -1e-3}, "ts must be in"),
    ({"ts": 1.0}, "ts must be in"),
    ({"ts": float("nan")}, "ts must be a finite number"),
    ({"discretisation": "rk45"}, "discretisation must be one of ('euler', 'rk4', 'rk4x2', 'rk4x4', 'rk4x16', "),
    ({"x0": np.zeros(5)}, "x0 must have shape"),
    ({"x0": np.full(6, np.inf)}, "x0 must be finite"),
    ({"P0": -np.eye(6)}, "P0 must be positive definite"),
    ({"j_eqv": 0.0}, "j_eqv must be in"),
    ({"c_v": -0.1}, "c_v must be in"),
]


@pytest.mark.parametrize("cls", [EKF, UKF])
@pytest.mark.parametrize(("kwargs", "message"), BAD_KWARGS)
def test_bad_constructor_arguments_raise_clear_errors(cls, kwargs, message):
    with pytest.raises(ValueError, match=message.replace("(", r"\(").replace(")", r"\)")):
        cls(**kwargs)


@pytest.mark.parametrize(("kwargs", "message"), [
    ({"alpha": 0.0}, "UKF.alpha must be in"), ({"beta": -1.0}, "UKF.beta must be in"),
    ({"kappa": -6.0}, "UKF.kappa must be > -6"), ({"redraw_sigma_points": 1}, "must be a bool"),
])
def test_bad_sigma_point_parameters(kwargs, message):
    with pytest.raises(ValueError, match=message):
        UKF(**kwargs)


def test_motor_as_dict_and_unknown_fields():
    p = MotorParams.paper()
    f = EKF({"r_s": p.r_s, "r_r": p.r_r, "l_s": p.l_s, "l_r": p.l_r, "l_m": p.l_m, "n_p": p.n_p})
    np.testing.assert_array_equal(f.motor_block, EKF(p).motor_block)
    with pytest.raises(ValueError, match="unknown field"):
        EKF({"r_s": 1.0, "bogus": 2.0})


@pytest.mark.parametrize("cls", [EKF, UKF])
def test_bad_step_and_run_inputs(cls):
    f = cls()
    with pytest.raises(ValueError, match="u_ab must have shape"):
        f.step([1.0, 2.0, 3.0], [0.0, 0.0])
    with pytest.raises(ValueError, match="z must be finite"):
        f.step([1.0, 2.0], [np.nan, 0.0])
    with pytest.raises(ValueError, match="must both have shape"):
        f.run(np.zeros((10, 2)), np.zeros((9, 2)))
    with pytest.raises(ValueError, match="must both have shape"):
        f.run(np.zeros((0, 2)), np.zeros((0, 2)))
    with pytest.raises(ValueError, match="must be finite"):
        f.run(np.full((3, 2), np.inf), np.zeros((3, 2)))
    assert f.steps == 0  # nothing ran


def test_defaults_are_the_paper_values():
    np.testing.assert_allclose(np.diag(PAPER_Q), np.array([3.88e-7, 1e-12, 1.39e-16, 1.42e-16, 1.85e-10, 1.85e-3])
                               * 0.099)
    np.testing.assert_allclose(PAPER_R, np.diag([6.78e-4, 6.78e-4]))
    f = EKF()
    assert f.ts == 1e-3 and f.discretisation == "rk4" and (f.j_eqv, f.c_v) == (0.07, 0.015)
    np.testing.assert_array_equal(f.Q, PAPER_Q)
    assert f.Q.dtype == np.float64 and f.Q[2, 2] > 0.0  # the 1.4e-17 survives (float64)


# ----------------------------------------------------------------------------------------------------
# Sensors and adhesion.
# ----------------------------------------------------------------------------------------------------


def test_sensor_noise_has_covariance_r_and_is_seeded():
    r = np.array([[4e-4, 1e-4], [1e-4, 2e-4]])
    i = np.zeros((200_000, 2))
    s = CurrentSensor(R=r)
    z = s.measure(i, np.random.default_rng(42))
    np.testing.assert_allclose(np.cov(z.T), r, rtol=0.02, atol=2e-6)
    np.testing.assert_array_equal(z, s.measure(i, np.random.default_rng(42)))
    assert not np.array_equal(z, s.measure(i, np.random.default_rng(43)))
    noise = draw_current_noise(np.random.default_rng(42), 200_000, r)
    np.testing.assert_array_equal(z, noise)  # same draws: measure() is draw + kernel


def test_sensor_offset_and_quantisation():
    q = 0.05
    s = CurrentSensor(offset=(0.5, -0.25), quantisation=q)
    i = np.random.default_rng(1).uniform(-30.0, 30.0, size=(1000, 2))
    noise = draw_current_noise(np.random.default_rng(2), 1000, s.R)
    z = s.measure_with_noise(i, noise)
    exact = i + noise + np.array([0.5, -0.25])
    assert np.all(np.abs(z - exact) <= q / 2 + 1e-12)
    np.testing.assert_allclose(z / q, np.round(z / q), atol=1e-9)
    za, zb = current_sensor_kernel(i[0, 0], i[0, 1], noise[0, 0], noise[0, 1], 0.5, -0.25, q)
    np.testing.assert_array_equal(z[0], [za, zb])
    # Unquantised, offset-free: the kernel just adds.
    assert current_sensor_kernel(1.0, 2.0, 0.1, -0.2, 0.0, 0.0, 0.0) == (1.1, 1.8)
    single = s.measure_with_noise(i[0], noise[0])
    assert single.shape == (2,)


def test_bad_sensor_arguments():
    with pytest.raises(ValueError, match="R must be positive definite"):
        CurrentSensor(R=np.diag([1.0, -1.0]))
    with pytest.raises(ValueError, match="quantisation must be >= 0"):
        CurrentSensor(quantisation=-0.1)
    with pytest.raises(ValueError, match="offset must have two entries"):
        CurrentSensor(offset=(1.0, 2.0, 3.0))
    with pytest.raises(ValueError, match="numpy Generator"):
        draw_current_noise(np.random.RandomState(0), 3, PAPER_R)


def test_adhesion_force_is_eq18_with_its_standard_deviation():
    d = DrivetrainParams.paper()
    x = np.array([0.0, 0.0, 0.0, 0.0, 99.0, 42.86])
    p = np.diag([1.0, 1.0, 1e-4, 1e-4, 1.0, 0.25])
    est = adhesion_force_estimate(x, p, d)
    assert est.force_n == pytest.approx(d.adhesion_force(42.86), rel=1e-15)
    assert est.force_n == pytest.approx(7.5 * 42.86 / (2 * 0.34), rel=1e-15)
    assert est.std_n == pytest.approx(7.5 / 0.68 * 0.5, rel=1e-15)
    assert adhesion_kernel(42.86, 0.25, 7.5, 0.34) == pytest.approx((est.force_n, est.std_n), rel=1e-15)
    assert adhesion_force(42.86) == pytest.approx(est.force_n)
    xs, ps = np.tile(x, (4, 1)), np.tile(p, (4, 1, 1))
    a, b = adhesion_force_estimate(xs, ps), adhesion_force_estimate(xs, np.tile(np.diag(p), (4, 1)))
    np.testing.assert_array_equal(a.force_n, b.force_n)
    np.testing.assert_array_equal(a.std_n, b.std_n)
    with pytest.raises(ValueError, match="P must have shape"):
        adhesion_force_estimate(xs, np.eye(6))


def test_filter_adhesion_force_method(paper_run):
    f = EKF()
    f.run(paper_run["u"][:3000], paper_run["z"][:3000])
    est = f.adhesion_force()
    assert est.force_n == pytest.approx(paper_run["f_a"][2999], rel=0.02)
    assert 0.0 < est.std_n < 5.0
