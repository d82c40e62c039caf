"""Long runs, forced non-positive-definite covariances, the recovery rule, and the batched kernels."""

from __future__ import annotations

import numba as nb
import numpy as np
import pytest

from railgym.estimation import (
    EKF,
    PAPER_Q,
    PAPER_R,
    UKF,
    CurrentSensor,
    ekf_step_batch_kernel,
    ekf_step_batch_parallel_kernel,
    ekf_step_kernel,
    ukf_step_batch_kernel,
    ukf_step_batch_parallel_kernel,
    ukf_step_kernel,
)
from railgym.estimation._linalg import chol_kernel, jacobi_eig_kernel, repair_covariance_kernel
from railgym.estimation.model import transition

RK4 = 1


def _is_spd(p):
    """Exactly symmetric and positive definite; the eigenvalues are taken of the correlation matrix, since
    P's own span 1e-17 to 1e2 (numpy's eigvalsh has an absolute error of about 1e-16 |P|)."""
    if not (np.all(np.isfinite(p)) and np.array_equal(p, p.T) and np.all(np.diag(p) > 0.0)):
        return False
    d = 1.0 / np.sqrt(np.diag(p))
    return bool(np.linalg.eigvalsh(p * d[:, None] * d[None, :]).min() > 0.0)


def _long_inputs(paper_run, repeats, seed):
    """The 35 s run repeated (a state jump back to the start at each seam, a hard transient for the
    filter), with fresh sensor noise."""
    u = np.tile(paper_run["u"], (repeats, 1))
    z = CurrentSensor().measure(np.tile(paper_run["x"][:, :2], (repeats, 1)), np.random.default_rng(seed))
    return u, z


@pytest.mark.slow
@pytest.mark.parametrize("cls", [EKF, UKF])
def test_long_run_1e5_steps_finite_and_positive_definite(cls, paper_preset, paper_run):
    u, z = _long_inputs(paper_run, 3, seed=11)
    f = cls.from_plant(paper_preset.plant, ts=1e-3)
    x_hat, p_diag, diag = f.run(u[:100_000], z[:100_000], return_covariance=True, return_diagnostics=True)
    assert np.all(np.isfinite(x_hat)) and np.all(np.isfinite(diag))
    assert np.all(p_diag > 0.0)
    # Every step's posterior passed the kernel's Cholesky check without the recovery rule.
    assert f.recoveries == 0 and np.all(diag[:, 2] == 0.0)
    assert _is_spd(f.P)
    # And the filter is still tracking at the end (last 5 s of the third repeat).
    err = x_hat[-5000:] - np.tile(paper_run["x"], (3, 1))[95_000:100_000]
    assert np.sqrt(np.mean(err[:, 5] ** 2)) < 1.0


def test_step_by_step_covariance_is_spd_every_step(paper_preset, paper_run):
    """The same property checked independently of the kernel's own test, with numpy, for 3,000 steps
    through the transient start."""
    f = EKF.from_plant(paper_preset.plant, ts=1e-3)
    g = UKF.from_plant(paper_preset.plant, ts=1e-3)
    for k in range(3000):
        f.step(paper_run["u"][k], paper_run["z"][k])
        g.step(paper_run["u"][k], paper_run["z"][k])
        assert _is_spd(f.P) and _is_spd(g.P), k
    assert f.recoveries == 0 and g.recoveries == 0


def _start():
    x = np.array([20.0, 0.0, 0.9, 0.0, 99.0, 40.0])
    return x, np.diag([1.0, 1.0, 1e-2, 1e-2, 1e2, 1e2])


def _m(paper_preset):
    d = paper_preset.plant.drivetrain
    return paper_preset.plant.motor.pack(d.j_eqv, d.c_v)


BAD_COVARIANCES = {
    "negative_variance": lambda p: p.__setitem__((2, 2), -1e-2),
    "indefinite": lambda p: (p.__setitem__((0, 4), 50.0), p.__setitem__((4, 0), 50.0)),
    "asymmetric_indefinite": lambda p: p.__setitem__((1, 5), 1e3),
    "nan": lambda p: p.__setitem__((3, 3), np.nan),
    "inf": lambda p: p.__setitem__((0, 1), np.inf),
}


K0 = 5000  # start the kernels from the true state at 5 s of the paper run


def _kernel_step(which, x, p, m, u, z, diag):
    if which == "ekf":
        return ekf_step_kernel(x, p, u[0], u[1], z[0], z[1], m, PAPER_Q, PAPER_R, 1e-3, RK4, diag)
    return ukf_step_kernel(x, p, u[0], u[1], z[0], z[1], m, PAPER_Q, PAPER_R, 1e-3, RK4, 1.0, 0.0, 1.0, diag)


@pytest.mark.parametrize("which", ["ekf", "ukf"])
@pytest.mark.parametrize("bad", sorted(BAD_COVARIANCES))
def test_forced_non_pd_covariance_recovers_without_crash(paper_preset, paper_run, which, bad):
    m = _m(paper_preset)
    x, p = paper_run["x"][K0 - 1].copy(), _start()[1]
    BAD_COVARIANCES[bad](p)
    diag = np.zeros(4)
    rc = _kernel_step(which, x, p, m, paper_run["u"][K0], paper_run["z"][K0], diag)
    assert rc == 1 and diag[2] == 1.0
    assert np.all(np.isfinite(x)) and np.all(np.isfinite(diag))
    assert _is_spd(p)
    # The filter keeps going normally afterwards, and keeps tracking.
    for k in range(K0 + 1, K0 + 200):
        rc = _kernel_step(which, x, p, m, paper_run["u"][k], paper_run["z"][k], diag)
        assert rc == 0 and _is_spd(p), k
    assert abs(x[5] - paper_run["x"][K0 + 199, 5]) < 2.0


def test_nan_measurement_drops_the_update(paper_preset):
    m = _m(paper_preset)
    x, p = _start()
    x_pred = transition(x, np.array([300.0, 10.0]), m, 1e-3, "rk4")
    diag = np.zeros(4)
    rc = ekf_step_kernel(x, p, 300.0, 10.0, np.nan, 1.0, m, PAPER_Q, PAPER_R, 1e-3, RK4, diag)
    assert rc == 1
    np.testing.assert_array_equal(x, x_pred)
    assert _is_spd(p) and diag[0] == 0.0 and diag[3] == 0.0


def test_python_api_counts_recoveries(paper_preset, paper_run):
    f = EKF.from_plant(paper_preset.plant, ts=1e-3)
    f.step(paper_run["u"][0], paper_run["z"][0])
    f._P[2, 2] = -1.0  # corrupt the covariance behind the API's back
    f.step(paper_run["u"][1], paper_run["z"][1])
    assert f.recoveries == 1 and f.diagnostics["recovered"]
    f.step(paper_run["u"][2], paper_run["z"][2])
    assert f.recoveries == 1 and not f.diagnostics["recovered"]


def test_repair_leaves_a_good_covariance_alone_and_fixes_a_bad_one():
    rng = np.random.default_rng(7)
    a = rng.normal(size=(6, 6))
    scales = np.diag([3.0, 3.0, 1e-8, 1e-8, 0.1, 10.0])  # the paper's spread of scales
    good = scales @ (a @ a.T + 0.1 * np.eye(6)) @ scales
    work = [np.zeros((6, 6)) for _ in range(3)] + [np.zeros(6)]
    p = good.copy()
    repair_covariance_kernel(p, PAPER_Q, 6, *work)
    np.testing.assert_allclose(p, good, rtol=1e-10, atol=1e-12 * np.abs(good).max())
    bad = good.copy()
    bad[0, 4] = bad[4, 0] = 2.0 * np.sqrt(bad[0, 0] * bad[4, 4])  # correlation 2: indefinite
    assert not chol_kernel(bad, np.zeros((6, 6)), 6)
    repair_covariance_kernel(bad, PAPER_Q, 6, *work)
    assert _is_spd(bad)
    np.testing.assert_allclose(np.diag(bad), np.diag(good), rtol=0.5)


def test_jacobi_eigendecomposition_matches_numpy():
    rng = np.random.default_rng(8)
    a = rng.normal(size=(6, 6))
    s = a + a.T
    d, v = s.copy(), np.zeros((6, 6))
    jacobi_eig_kernel(d, v, 6)
    np.testing.assert_allclose(np.sort(np.diag(d)), np.linalg.eigvalsh(s), rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(v @ np.diag(np.diag(d)) @ v.T, s, atol=1e-12)
    np.testing.assert_allclose(v.T @ v, np.eye(6), atol=1e-13)


def _batch_inputs(n, paper_run, seed):
    rng = np.random.default_rng(seed)
    x0, p0 = _start()
    X = x0 + rng.normal(size=(n, 6)) * np.array([2.0, 2.0, 0.05, 0.05, 5.0, 10.0])
    P = np.repeat(p0[None], n, axis=0) * rng.uniform(0.5, 2.0, size=(n, 1, 1))
    k = rng.integers(0, 30_000, size=n)
    U = paper_run["u"][k].copy()
    Z = paper_run["z"][k].copy()
    return X, P, U, Z


BATCH = {"ekf": ekf_step_batch_kernel, "ukf": ukf_step_batch_kernel,
         "ekf_parallel": ekf_step_batch_parallel_kernel, "ukf_parallel": ukf_step_batch_parallel_kernel}


# The threaded variants share the step kernel; one of them is checked here (each costs ~5 s of compile).
@pytest.mark.parametrize(("which", "n"), [("ekf", 1), ("ekf", 37), ("ukf", 37), ("ekf_parallel", 37)])
def test_batched_kernel_equals_n_single_filters(paper_preset, paper_run, which, n):
    m = _m(paper_preset)
    X, P, U, Z = _batch_inputs(n, paper_run, seed=n)
    Xs, Ps = X.copy(), P.copy()
    D, Ds = np.zeros((n, 4)), np.zeros((n, 4))
    batch = BATCH[which]
    for _ in range(3):  # a few steps, so the covariance coupling matters
        if which.startswith("ekf"):
            rec = batch(X, P, U, Z, m, PAPER_Q, PAPER_R, 1e-3, RK4, D)
            for i in range(n):
                ekf_step_kernel(Xs[i], Ps[i], U[i, 0], U[i, 1], Z[i, 0], Z[i, 1], m, PAPER_Q, PAPER_R, 1e-3, RK4,
                                Ds[i])
        else:
            rec = batch(X, P, U, Z, m, PAPER_Q, PAPER_R, 1e-3, RK4, 1.0, 0.0, 1.0, D)
            for i in range(n):
                ukf_step_kernel(Xs[i], Ps[i], U[i, 0], U[i, 1], Z[i, 0], Z[i, 1], m, PAPER_Q, PAPER_R, 1e-3, RK4,
                                1.0, 0.0, 1.0, Ds[i])
        assert rec == int(D[:, 2].sum())
    np.testing.assert_array_equal(X, Xs)
    np.testing.assert_array_equal(P, Ps)
    np.testing.assert_array_equal(D, Ds)


@nb.njit(cache=False)
def _njit_caller(x, P, xu, Pu, u_seq, z_seq, p_vec, Q, R, diag):
    """A compiled caller, as the env and the closed-loop drive kernel use the filters."""
    rec = 0
    for k in range(u_seq.shape[0]):
        rec += ekf_step_kernel(x, P, u_seq[k, 0], u_seq[k, 1], z_seq[k, 0], z_seq[k, 1], p_vec, Q, R, 1e-3, 1, diag)
        rec += ukf_step_kernel(xu, Pu, u_seq[k, 0], u_seq[k, 1], z_seq[k, 0], z_seq[k, 1], p_vec, Q, R, 1e-3, 1,
                               1.0, 0.0, 1.0, diag)
    return rec


def test_kernels_are_callable_from_njit_code_with_the_plant_vector(paper_preset, paper_run):
    """The step kernels called from another njit function, with the plant's packed vector as ``m`` (it
    starts with the motor block), give the Python API's results."""
    u, z = paper_run["u"][:500], paper_run["z"][:500]
    x, p = EKF().x, EKF().P
    xu, pu = x.copy(), p.copy()
    rec = _njit_caller(x, p, xu, pu, u, z, paper_preset.plant.pack(), PAPER_Q, PAPER_R, np.zeros(4))
    assert rec == 0
    np.testing.assert_array_equal(x, EKF.from_plant(paper_preset.plant, ts=1e-3).run(u, z)[-1])
    np.testing.assert_array_equal(xu, UKF.from_plant(paper_preset.plant, ts=1e-3).run(u, z)[-1])
