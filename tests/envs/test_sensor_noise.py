"""The env's observation pipeline: its current sensors have the preset's noise, and its estimator's NIS is
consistent with it (50 seeded axles of the ``traction`` preset, a rail change inside).

Noise: with the control period equal to the drive's sample period (0.5 ms), the difference between the
measured and the true currents after each step is one sample of the sensor noise. Over 50 axles x 200
samples its sample covariance must lie inside the 99 % interval of the preset's covariance
``diag(r_diag)`` (each variance by its chi-square interval, the alpha-beta correlation and the lag-1
autocorrelation of each component within 2.576 / sqrt(n) of zero). Measured: variances 6.65 and
6.83 A^2 (preset 6.76, interval [6.52, 7.01]), correlation -0.007, lag-1 autocorrelation 0.006 and 0.008
(limit 0.026). With the noise term of the pipeline multiplied by zero (injected in a scratch copy, not
committed) both variances are 0 and the test fails; the NIS test below then fails too (EKF NIS 0.65,
UKF 1.02).

NIS and NEES (control period 10 ms, 2 s, dry rail changing to wet at 1 s, torque command 0.5; on wet rail
the wheels run away, the motor to about 740 rad/s): the filters' innovations are never larger than the
sensors explain, NIS averaged over the axles and steps below the 95 % bound of chi2(100) / 50 (2.59):
measured EKF 1.12, UKF 1.18, the same as with 16 RK4 substeps. They are somewhat *smaller* than chi2(2)'s
mean of 2 (the 95 % interval's lower bound is 1.48): the preset's Q, tuned to cover the load torque's
departure from a random walk, also widens the predicted currents, so the filters are conservative in the
measured outputs. With the one-step ``"rk4"`` prediction the runaway half's NIS rises to 2.09 (EKF) and
2.89 (UKF) against 1.15 and 1.22: the innovation test sees the discretisation error (an earlier version
of this test took the one-step figure, 1.59 over both halves, for consistency). The NEES is not, and cannot
be, consistent, since the plant is not the filter's model (7 states, the load torque follows the contact
instead of a random walk, and the preset's Q is tuned to cover that); the T_L term is the load-torque
model mismatch (docs/design.md, "Load-torque model").
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from railgym.envs.vector import ReAdhesionVectorEnv
from railgym.estimation.consistency import chi2_interval
from railgym.physics.rail import RailSchedule
from railgym.presets import get_preset
from railgym.scenarios import Scenario

N_AXLES = 50


def _scenario(duration: float) -> Scenario:
    return Scenario(name="dry_then_wet", schedule=RailSchedule.from_segments([(0.0, "dry"), (duration / 2, "wet")]),
                    duration=duration, initial_speed=10.0)


def estimator_view(env, info) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(true 6-state vector (N, 6), estimate (N, 6), covariance (N, 6, 6), measured currents (N, 2)) after a
    step. The only place that reads the env's internals: adapt it if they move."""
    core = env.core
    truth = np.c_[core.x[:, :5], np.asarray(info["load_torque_nm"], dtype=float)]
    return truth, core.xh.copy(), core.ph.copy(), core.z.copy()


def _run(estimator: str, control_period: float, duration: float, seed: int, discretisation: str = "adaptive"):
    env = ReAdhesionVectorEnv(num_envs=N_AXLES, preset="traction", scenario=_scenario(duration),
                              estimator=estimator, max_creepage=None, control_period=control_period,
                              discretisation=discretisation)
    env.reset(seed=seed)
    rows = []
    for _ in range(int(round(duration / control_period)) - 1):
        _, _, _, _, info = env.step(np.full((N_AXLES, 1), 0.5, dtype=np.float32))
        truth, xh, ph, z = estimator_view(env, info)
        rows.append((truth, xh, ph, z, np.asarray(info["estimator_nis"], dtype=float)))
    env.close()
    return rows


def test_measured_current_noise_has_the_preset_covariance_and_is_white():
    pre = get_preset("traction")
    ts = pre.drive.sample_period
    rows = _run("ekf", ts, 0.1, seed=3)
    noise = np.stack([z - truth[:, :2] for truth, _, _, z, _ in rows])  # (steps, axles, 2)
    flat = noise.reshape(-1, 2)
    n = flat.shape[0]
    r_diag = np.asarray(pre.estimator.r_diag, dtype=float)
    cov = np.cov(flat.T)
    lo, hi = stats.chi2.ppf([0.005, 0.995], n - 1) / (n - 1)
    for j in range(2):
        assert lo * r_diag[j] <= cov[j, j] <= hi * r_diag[j], (j, cov[j, j], r_diag[j])
    lim = stats.norm.ppf(0.995) / np.sqrt(n)
    corr = cov[0, 1] / np.sqrt(cov[0, 0] * cov[1, 1])
    assert abs(corr) < lim, corr
    a, b = noise[:-1], noise[1:]
    lag1 = np.sum(a * b, axis=(0, 1)) / np.sqrt(np.sum(a * a, axis=(0, 1)) * np.sum(b * b, axis=(0, 1)))
    assert np.all(np.abs(lag1) < stats.norm.ppf(0.995) / np.sqrt(a.shape[0] * a.shape[1])), lag1


@pytest.mark.parametrize("estimator", ["ekf", "ukf"])
def test_estimator_nis_is_not_overconfident_and_nees_shows_the_model_mismatch(estimator):
    rows = _run(estimator, 0.01, 2.0, seed=0)
    nis_steps = np.array([np.mean(r[4]) for r in rows])
    nis = float(nis_steps.mean())
    lo, hi = chi2_interval(2, N_AXLES)
    assert 1.0 <= nis <= hi, (estimator, nis)
    half = len(rows) // 2
    # Through the runaway the innovations stay what they were on dry rail (the prediction is accurate) ...
    assert abs(nis_steps[half:].mean() - nis_steps[:half].mean()) < 0.15, (estimator, nis_steps[half:].mean())
    # ... while one RK4 step per sample shows its error in them.
    coarse = _run(estimator, 0.01, 2.0, seed=0, discretisation="rk4")
    coarse_runaway = float(np.mean([np.mean(r[4]) for r in coarse[half:]]))
    assert coarse_runaway > nis_steps[half:].mean() + 0.5, (estimator, coarse_runaway)
    nees = []
    for truth, xh, ph, _, _ in rows:
        e = truth - xh
        nees.append(np.einsum("ni,ni->n", e, np.linalg.solve(ph, e[..., None])[..., 0]))
    nees = float(np.mean(nees))
    assert np.isfinite(nees) and nees > chi2_interval(6, N_AXLES)[1], (estimator, nees)
