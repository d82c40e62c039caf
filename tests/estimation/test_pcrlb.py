"""The posterior Cramér-Rao bound: closed forms and the estimators' own model.

* Linear-Gaussian model: the bound is exactly the Kalman filter's covariance (the filter is efficient);
  checked against filterpy's ``KalmanFilter`` (an independent implementation) on a random stable system
  with the estimators' measurement (H = [I_2 0]).
* With an invertible Q, the covariance-form recursion equals Tichavský-Muravchik-Nehorai's information
  form ``J_{k+1} = D22 - D21 (J_k + D11)^-1 D12`` on a time-varying deterministic F.
* On the motor model, the mean Jacobians are the exact RK4-map Jacobians of ``transition_jacobian`` at the
  true states, and the EKF on the matched model attains the bound (RMSE / sqrt(PCRLB) of speed and T_L
  after 0.5 s within 10 % of 1; measured 1.003 and 1.006 on 20 runs of 5 s).
"""

from __future__ import annotations

import numpy as np
import pytest

from railgym.estimation import PAPER_Q, PAPER_R, transition_jacobian
from railgym.estimation.consistency import mc_filter_run, simulate_model
from railgym.estimation.pcrlb import mean_jacobians, pcrlb, pcrlb_from_jacobians, rmse_to_bound_ratio
from railgym.physics.simulation import Simulator

H = np.hstack([np.eye(2), np.zeros((2, 4))])


def _random_system(rng):
    a = rng.standard_normal((6, 6))
    f = np.eye(6) + 0.05 * a
    f /= max(1.0, np.max(np.abs(np.linalg.eigvals(f))) * 1.01)
    b = rng.standard_normal((6, 6))
    q = 0.01 * b @ b.T + 1e-4 * np.eye(6)
    c = rng.standard_normal((2, 2))
    r = c @ c.T + 0.1 * np.eye(2)
    d = rng.standard_normal((6, 6))
    p0 = d @ d.T + np.eye(6)
    return f, q, r, p0


def test_linear_gaussian_bound_is_the_kalman_filters_covariance():
    filterpy = pytest.importorskip("filterpy.kalman")
    rng = np.random.default_rng(0)
    f, q, r, p0 = _random_system(rng)
    n = 200
    bound = pcrlb_from_jacobians(np.broadcast_to(f, (n, 6, 6)), q, r, p0)
    kf = filterpy.KalmanFilter(dim_x=6, dim_z=2)
    kf.F, kf.H, kf.Q, kf.R, kf.P = f, H, q, r, p0.copy()
    for k in range(n):
        kf.predict()
        kf.update(np.zeros(2))
        np.testing.assert_allclose(bound[k], kf.P, rtol=1e-9, atol=1e-12)


def test_covariance_form_equals_the_information_form_with_invertible_q():
    rng = np.random.default_rng(1)
    _, q, r, p0 = _random_system(rng)
    n = 50
    fs = np.stack([np.eye(6) + 0.05 * rng.standard_normal((6, 6)) for _ in range(n)])
    bound = pcrlb_from_jacobians(fs, q, r, p0)
    qi, ri = np.linalg.inv(q), np.linalg.inv(r)
    j = np.linalg.inv(p0)
    for k in range(n):
        d11 = fs[k].T @ qi @ fs[k]
        d12 = -fs[k].T @ qi
        d22 = qi + H.T @ ri @ H
        j = d22 - d12.T @ np.linalg.solve(j + d11, d12)
        np.testing.assert_allclose(np.linalg.inv(j), bound[k], rtol=1e-7, atol=1e-12)


@pytest.fixture(scope="module")
def matched_a(paper_preset):
    pre = paper_preset
    tr = Simulator(pre.plant, pre.schedule, supply=pre.supply).run_supply(5.0)
    u = np.c_[tr["u_sa"], tr["u_sb"]]
    x_init = np.r_[pre.plant.initial_state()[:5], 0.0]
    m = pre.plant.motor.pack(pre.plant.drivetrain.j_eqv, pre.plant.drivetrain.c_v)
    p0 = np.diag([1e-2, 1e-2, 1e-4, 1e-4, 1.0, 10.0])
    x0s, xt, z = simulate_model(x_init, u, m, PAPER_Q, PAPER_R, 1e-3, np.random.default_rng(5), n_runs=20, P0=p0)
    return {"u": u, "x_init": x_init, "m": m, "p0": p0, "x0s": x0s, "x": xt, "z": z}


def test_mean_jacobians_are_the_rk4_map_jacobians_at_the_truth(matched_a):
    d = matched_a
    f = mean_jacobians(d["x0s"][0], d["x"][:1, :40], d["u"][:40], d["m"], 1e-3)
    for k in (0, 1, 39):
        xs = d["x0s"][0] if k == 0 else d["x"][0, k - 1]
        np.testing.assert_allclose(f[k], transition_jacobian(xs, d["u"][k], d["m"], 1e-3)[1], rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize("kind", ["ekf", "ukf"])
def test_filters_attain_the_bound_on_the_matched_model(matched_a, kind):
    d = matched_a
    b = pcrlb(d["x0s"], d["x"], d["u"], d["m"], PAPER_Q, PAPER_R, d["p0"], 1e-3)["bound"]
    r = mc_filter_run(kind, d["x"], d["z"], d["u"], d["x_init"], d["p0"], d["m"], PAPER_Q, PAPER_R, 1e-3)
    ratio = rmse_to_bound_ratio(r["err"], b, 500)
    # No estimator beats the bound beyond the Monte Carlo error of 20 runs; the EKF and UKF are within 10 %.
    assert np.all(ratio[4:] > 0.9) and np.all(ratio[4:] < 1.1), ratio
