"""Reference cross-check: our compiled EKF and UKF against filterpy 2.0.0 on the same model and inputs.

filterpy is driven with the same f (``railgym.estimation.model.transition``), Jacobian, x0, P0, Q and R,
and the same held voltage: ``ExtendedKalmanFilter`` with F set to the discrete map's Jacobian before each
``predict`` and ``predict_x`` overridden to f (its ``update`` is the Joseph form, as ours);
``UnscentedKalmanFilter`` with ``MerweScaledSigmaPoints(6, 1, 0, 1)``, which redraws the sigma points after
``predict``, so our UKF runs with ``redraw_sigma_points=True`` (the same algorithm).
"""

from __future__ import annotations

import numpy as np
import pytest

filterpy = pytest.importorskip("filterpy")
from filterpy.kalman import ExtendedKalmanFilter, MerweScaledSigmaPoints, UnscentedKalmanFilter  # noqa: E402

from railgym.estimation import DEFAULT_P0, DEFAULT_X0, EKF, PAPER_Q, PAPER_R, UKF  # noqa: E402
from railgym.estimation.model import transition, transition_jacobian  # noqa: E402

N_STEPS = 2500
TS = 1e-3
H = np.eye(2, 6)


def _scale(paper_run):
    return np.abs(paper_run["x"][:N_STEPS]).max(axis=0)


def _filterpy_ekf(m, disc, u, z):
    class _Ekf(ExtendedKalmanFilter):
        def predict_x(self, u=0):
            self.x = transition(self.x, u, m, TS, disc)

    f = _Ekf(dim_x=6, dim_z=2)
    f.x, f.P, f.Q, f.R = DEFAULT_X0.copy(), DEFAULT_P0.copy(), PAPER_Q.copy(), PAPER_R.copy()
    out, diag = np.empty((len(u), 6)), np.empty((len(u), 2))
    for k in range(len(u)):
        f.F = transition_jacobian(f.x, u[k], m, TS, disc)[1]
        f.predict(u=u[k])
        f.update(z[k], HJacobian=lambda _x: H, Hx=lambda x: H @ x)
        out[k] = f.x
        diag[k] = f.mahalanobis**2, f.log_likelihood
    return out, f.P, diag


def _filterpy_ukf(m, disc, u, z):
    points = MerweScaledSigmaPoints(6, alpha=1.0, beta=0.0, kappa=1.0)
    f = UnscentedKalmanFilter(dim_x=6, dim_z=2, dt=TS, hx=lambda x: x[:2].copy(),
                              fx=lambda x, dt, u: transition(x, u, m, dt, disc), points=points)
    f.x, f.P, f.Q, f.R = DEFAULT_X0.copy(), DEFAULT_P0.copy(), PAPER_Q.copy(), PAPER_R.copy()
    out, diag = np.empty((len(u), 6)), np.empty((len(u), 2))
    for k in range(len(u)):
        f.predict(u=u[k])
        f.update(z[k])
        out[k] = f.x
        diag[k] = f.mahalanobis**2, f.log_likelihood
    return out, f.P, diag


@pytest.mark.parametrize("disc", ["rk4", "euler", "rk4x2"])
def test_ekf_matches_filterpy(paper_run, paper_preset, disc):
    u, z = paper_run["u"][:N_STEPS], paper_run["z"][:N_STEPS]
    ours = EKF.from_plant(paper_preset.plant, ts=TS, discretisation=disc)
    x_ours, diag = ours.run(u, z, return_diagnostics=True)
    x_ref, p_ref, diag_ref = _filterpy_ekf(ours.motor_block, disc, u, z)
    err = np.abs(x_ours - x_ref) / _scale(paper_run)
    assert err.max() < 1e-9, err.max(axis=0)  # measured: 4e-13 (rk4), 2e-11 (euler)
    np.testing.assert_allclose(ours.P, p_ref, rtol=1e-7, atol=1e-12 * np.abs(p_ref).max())
    assert ours.recoveries == 0
    # Diagnostics: NIS = filterpy's Mahalanobis distance squared, and its log-likelihood.
    np.testing.assert_allclose(diag[:, [0, 3]], diag_ref, rtol=1e-6, atol=1e-9)


@pytest.mark.parametrize("disc", ["rk4", "euler"])
def test_ukf_matches_filterpy(paper_run, paper_preset, disc):
    u, z = paper_run["u"][:N_STEPS], paper_run["z"][:N_STEPS]
    ours = UKF.from_plant(paper_preset.plant, ts=TS, discretisation=disc, redraw_sigma_points=True)
    x_ours, diag = ours.run(u, z, return_diagnostics=True)
    x_ref, p_ref, diag_ref = _filterpy_ukf(ours.motor_block, disc, u, z)
    err = np.abs(x_ours - x_ref) / _scale(paper_run)
    assert err.max() < 1e-9, err.max(axis=0)  # measured: 1e-12 (rk4), 3e-10 (euler)
    np.testing.assert_allclose(ours.P, p_ref, rtol=1e-6, atol=1e-12 * np.abs(p_ref).max())
    assert ours.recoveries == 0
    np.testing.assert_allclose(diag[:, [0, 3]], diag_ref, rtol=1e-6, atol=1e-9)


def test_ukf_redraw_option_is_a_real_difference(paper_run, paper_preset):
    """Without the redraw (the paper's eqs 43-46) the UKF is a different, nearby algorithm: the estimates
    move by more than rounding but far less than the estimation error."""
    u, z = paper_run["u"][:N_STEPS], paper_run["z"][:N_STEPS]
    a = UKF.from_plant(paper_preset.plant, ts=TS, redraw_sigma_points=True).run(u, z)
    b = UKF.from_plant(paper_preset.plant, ts=TS).run(u, z)
    d = np.abs(a - b) / _scale(paper_run)
    assert 1e-8 < d.max() < 1e-3, d.max(axis=0)
