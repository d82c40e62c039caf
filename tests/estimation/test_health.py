"""The health monitor: divergence detection and re-initialisation (``railgym.estimation.health``).

The reduced sweep here (EKF and UKF, R_r 0.7 / 1.0 / 1.3 x R_s 0.7 / 1.3 of the truth, cold and warm
starts, 3 s of experiment A's inputs: 24 runs) must meet the full sweep's targets: every run converged
within 1 s of its start and of each reset, none diverged for more than 0.5 s. Without the monitor the
cold EKF with R_s 30 % low runs away and never comes back.
The full 390-run sweep is part of ``python evaluate.py estimators``.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np
import pytest

from railgym.estimation import EKF, UKF
from railgym.estimation.ekf import EKF_WORK_ROWS, ekf_step_work_kernel
from railgym.estimation.health import (
    CAUSE_BOUNDS,
    CAUSE_NIS,
    CAUSE_TRACE,
    L_I_MAX,
    L_PSI_RATED,
    L_TRUST_AFTER,
    LIMITS_SIZE,
    MS_HAS_TRUST,
    MS_HEALTHY,
    MS_LAST_CAUSE,
    MS_NIS_WINDOW,
    MS_RESETS,
    MS_TRUST_W,
    default_limits,
    health_step_kernel,
    new_monitor,
    nis_window_bounds,
    preset_limits,
)
from railgym.experiments.estimator_metrics import truth_matrix
from railgym.experiments.estimator_sweep import run_sweep
from railgym.physics.simulation import Simulator

P0 = np.diag([1.0, 1.0, 1e-2, 1e-2, 1e2, 1e2])


def _limits(**kw):
    return default_limits(current_max=30.0, flux_rated=0.95, speed_max=200.0, torque_max=100.0, p0=P0, ts=1e-3, **kw)


def test_state_bounds_and_trace_reset_with_the_documented_start():
    lim = _limits()
    mon = new_monitor()
    x = np.array([1.0, 2.0, 0.3, -0.4, 50.0, 10.0])
    P = np.eye(6) * 1e-3
    # Trusted speed after L_TRUST_AFTER healthy steps.
    for _ in range(int(lim[L_TRUST_AFTER])):
        assert not health_step_kernel(x, P, 1.0, 2.0, 2.0, mon, lim, P0, math.nan)
    assert mon[MS_HAS_TRUST] == 1.0 and mon[MS_TRUST_W] == 50.0
    x[0] = 1.01 * lim[L_I_MAX]  # current beyond 3x the limit
    assert health_step_kernel(x, P, 3.0, 4.0, 2.0, mon, lim, P0, 77.0)
    assert mon[MS_RESETS] == 1 and mon[MS_LAST_CAUSE] == CAUSE_BOUNDS and mon[MS_HEALTHY] == 0.0
    np.testing.assert_allclose(x[:2], [3.0, 4.0])
    assert math.isclose(math.hypot(x[2], x[3]), lim[L_PSI_RATED])
    np.testing.assert_allclose(x[2:4] / lim[L_PSI_RATED], np.array([0.3, -0.4]) / 0.5)  # the old flux direction
    assert x[4] == 50.0 and x[5] == 0.0  # the trusted speed, not the reference
    np.testing.assert_array_equal(P, P0)
    # No trusted speed: the reference; a non-finite state: the current vector's direction for the flux.
    mon = new_monitor()
    x = np.array([np.nan, 0.0, np.nan, 0.0, 0.0, 0.0])
    assert health_step_kernel(x, P.copy(), 0.0, -5.0, 2.0, mon, lim, P0, 77.0)
    np.testing.assert_allclose(x, [0.0, -5.0, 0.0, -0.95, 77.0, 0.0])
    mon = new_monitor()
    x = np.array([1.0, 0.0, 0.9, 0.0, 10.0, 0.0])
    assert health_step_kernel(x, np.eye(6) * 1e4, 1.0, 0.0, 2.0, mon, lim, P0, math.nan)
    assert mon[MS_LAST_CAUSE] == CAUSE_TRACE and x[4] == 0.0  # no reference either: 0


def test_windowed_nis_resets_only_when_persistent_and_outside_the_grace_period():
    lim = _limits(nis_lost=100.0, confirm_s=0.05, grace_s=0.2)
    mon = new_monitor()
    x = np.array([1.0, 0.0, 0.9, 0.0, 10.0, 0.0])
    P = np.eye(6) * 1e-3
    resets = [health_step_kernel(x, P, 1.0, 0.0, 1e5, mon, lim, P0, 5.0) for _ in range(450)]
    k = resets.index(True)
    assert k == 200  # the grace period after the start (200 steps), the NIS lost for >= 50 steps by then
    assert mon[MS_LAST_CAUSE] == CAUSE_NIS and mon[MS_NIS_WINDOW] > 100.0
    assert sum(resets) == 2  # and again one grace period later


def test_nis_window_bounds_hold_95_percent_of_consistent_averages():
    rng = np.random.default_rng(0)
    w = 100.0
    lo, hi = nis_window_bounds(w)
    nis = rng.chisquare(2, size=(400, 2000))
    avg = np.full(400, 2.0)
    for k in range(nis.shape[1]):
        avg += (nis[:, k] - avg) / w
    inside = np.mean((avg >= lo) & (avg <= hi))
    assert 0.93 < inside < 0.97, (inside, lo, hi)
    with pytest.raises(ValueError, match="window"):
        nis_window_bounds(0.5)


@pytest.fixture(scope="module")
def a_inputs(paper_preset):
    pre = paper_preset
    traj = Simulator(pre.plant, pre.schedule, supply=pre.supply).run_supply(3.0)
    from railgym.estimation import CurrentSensor

    u = np.c_[traj["u_sa"], traj["u_sb"]]
    z = CurrentSensor().measure(np.c_[traj["i_sa"], traj["i_sb"]], np.random.default_rng(4))
    return u, z, truth_matrix(traj)


@pytest.mark.parametrize("cls", [EKF, UKF])
def test_a_matched_filter_is_never_reset_and_reports_its_health(paper_preset, a_inputs, cls):
    u, z, truth = a_inputs
    f = cls.from_plant(paper_preset.plant, ts=1e-3, health=preset_limits(paper_preset), speed_ref=104.7)
    x_hat, hs = f.run(u, z, return_health=True)
    # Healthy after the cold start's first 0.5 s (while it converges from x0 = 0 the NIS says it is lost).
    assert f.resets == 0 and hs[:, 0].sum() == 0 and np.all(hs[500:, 1] == 1.0)
    # The windowed NIS inside its 95 % bounds most of the time once converged: measured 0.77 (EKF) and 0.81
    # (UKF) of the samples after 1 s; not 0.95, since against the real plant the mean NIS is 2.13, not 2
    # (tests/estimation/test_consistency.py), near the upper bound 2.29 of a 100-step window.
    assert np.mean(hs[1000:, 3]) > 0.6, np.mean(hs[1000:, 3])
    d = f.diagnostics
    assert d["resets"] == 0 and d["healthy"] and 1.0 < d["nis_window"] < 4.0
    # step() and run() agree.
    g = cls.from_plant(paper_preset.plant, ts=1e-3, health=preset_limits(paper_preset), speed_ref=104.7)
    for k in range(50):
        g.step(u[k], z[k])
    np.testing.assert_allclose(g.x, x_hat[49], rtol=1e-12, atol=1e-12)


def test_reduced_sweep_meets_the_targets_and_the_monitor_is_what_makes_it(paper_preset, a_inputs):
    u, z, truth = a_inputs
    sub = {"r_r_factors": (0.7, 1.0, 1.3), "r_s_factors": (0.7, 1.3), "level_s": 1.0}
    sw = run_sweep(paper_preset, u, z, truth, 3.0, filters=("ekf", "ukf"), **sub)
    assert sw["n_runs"] == 24
    assert sw["not_converged_within_1s"] == 0 and sw["diverged_over_0.5s"] == 0, sw
    assert sw["worst_time_to_converge_s"] <= 1.0 and sw["worst_longest_diverged_s"] <= 0.5
    assert sw["runs_with_resets"] >= 1
    bare = run_sweep(paper_preset, u, z, truth, 3.0, filters=("ekf",), with_health=False, **sub)
    assert bare["diverged_over_0.5s"] >= 1 and bare["never_converged"] >= 1, bare


def test_bad_limits_are_rejected():
    with pytest.raises(ValueError, match="health"):
        EKF(health=np.zeros(3))
    with pytest.raises(ValueError, match="current_max"):
        default_limits(current_max=-1.0, flux_rated=1.0, speed_max=1.0, torque_max=1.0, p0=P0, ts=1e-3)
    with pytest.raises(ValueError, match="health monitor"):
        EKF().run(np.zeros((3, 2)), np.zeros((3, 2)), return_health=True)
    assert _limits().shape == (LIMITS_SIZE,)


@nb.njit(cache=True)
def _pipeline_like(x, P, u, z, m, Q, R, mon, lim, p0, speed_ref):
    """What the env pipeline does per sample: the estimator step, then the monitor."""
    diag = np.zeros(4)
    work = np.zeros((EKF_WORK_ROWS, 6))
    resets = 0
    for k in range(u.shape[0]):
        ekf_step_work_kernel(x, P, u[k, 0], u[k, 1], z[k, 0], z[k, 1], m, Q, R, 1e-3, 1, diag, work)
        if health_step_kernel(x, P, z[k, 0], z[k, 1], diag[0], mon, lim, p0, speed_ref):
            resets += 1
    return resets


def test_the_documented_call_from_compiled_code(paper_preset, a_inputs):
    u, z, _ = a_inputs
    f = EKF.from_plant(paper_preset.plant, ts=1e-3)
    x, P = np.array([500.0, 0.0, 0.0, 0.0, 0.0, 0.0]), f.P  # a lost state: reset on the first step
    mon = new_monitor()
    n = _pipeline_like(x, P, u[:300], z[:300], f.motor_block, f.Q, f.R, mon, preset_limits(paper_preset), f.P,
                       104.7)
    assert n == 1 and mon[MS_RESETS] == 1 and np.all(np.isfinite(x))
