"""Experiment A's acceptance numbers on the paper preset, and the bias of the paper's forward-Euler
prediction.

Measured on this run (seeded sensor noise, 35 s, after the first 0.5 s):

| filter | speed RMSE [rad/s] | T_L RMSE [N m] | T_L mean error [N m] |
|---|---|---|---|
| EKF rk4 | 0.0088 | 0.189 | -0.187 |
| UKF rk4 | 0.0088 | 0.189 | -0.187 |
| EKF euler | 3.90 | 104.4 | +104.4 |

Limits: speed RMSE <= 0.5 % of max speed (0.50 rad/s), T_L RMSE <= 2 % of max |T_L| (2.1 N m).

The rk4 T_L error is almost all bias, and it is not the filter's: the filter's T_L is constant over a
sample, so it estimates the sample-averaged load torque, while the plant logs the contact torque at
the sample's end, and that ripples within each sample (the voltage is held; current, torque, creep and
contact force are not). The two differ by 0.214 N m. Against the time-averaged true load torque the
errors are +0.024 N m (rk4: its truncation error), +0.002 (rk4x2), +0.0003 (rk4x4)
(``test_t_l_estimate_is_the_sample_averaged_load_torque``).
"""

from __future__ import annotations

import numpy as np
import pytest

from railgym.estimation import EKF, PAPER_R, UKF, CurrentSensor, adhesion_force_estimate
from railgym.physics.simulation import Simulator

T_SKIP = 0.5
SEGMENT_ENDS = (10.0, 20.0, 30.0, 35.0)


def _errors(paper_run, x_hat):
    keep = paper_run["t"] > T_SKIP
    return (x_hat - paper_run["x"])[keep]


def _run(cls, paper_preset, paper_run, **kw):
    f = cls.from_plant(paper_preset.plant, ts=1e-3, **kw)
    x_hat, p_diag = f.run(paper_run["u"], paper_run["z"], return_covariance=True)
    return f, x_hat, p_diag


@pytest.mark.parametrize("cls", [EKF, UKF])
def test_rk4_filter_meets_experiment_a_acceptance(cls, paper_preset, paper_run):
    f, x_hat, p_diag = _run(cls, paper_preset, paper_run)
    e = _errors(paper_run, x_hat)
    x = paper_run["x"]
    speed_rmse = np.sqrt(np.mean(e[:, 4] ** 2))
    tl_rmse = np.sqrt(np.mean(e[:, 5] ** 2))
    assert speed_rmse <= 0.005 * x[:, 4].max()  # acceptance: 0.50 rad/s
    assert tl_rmse <= 0.02 * np.abs(x[:, 5]).max()  # acceptance: 2.1 N m
    # Regression bounds, 3x the measured 0.0088 rad/s and 0.19 N m.
    assert speed_rmse < 0.03 and tl_rmse < 0.6, (speed_rmse, tl_rmse)
    assert f.recoveries == 0
    # Currents are filtered below the sensor noise (sd 26 mA).
    assert np.sqrt(np.mean(e[:, :2] ** 2)) < 0.5 * np.sqrt(PAPER_R[0, 0])


@pytest.mark.parametrize("cls", [EKF, UKF])
def test_adhesion_force_within_5_percent_over_last_second_of_each_condition(cls, paper_preset, paper_run):
    _, x_hat, p_diag = _run(cls, paper_preset, paper_run)
    est = adhesion_force_estimate(x_hat, p_diag, paper_preset.plant.drivetrain)
    t, f_true = paper_run["t"], paper_run["f_a"]
    for end in SEGMENT_ENDS:
        w = (t > end - 1.0) & (t <= end)
        rel = np.abs(est.force_n[w] - f_true[w]) / np.abs(f_true[w])
        assert rel.max() < 0.05, (end, rel.max())  # measured: at most 1.1 %
        assert np.all(est.std_n[w] > 0.0)


def test_euler_discretisation_is_biased(paper_preset, paper_run):
    """docs/design.md, "Discretisation": an EKF predicting with forward Euler at 1 ms against the continuous
    plant is biased by about 100 N m in T_L. Measured here: +104.4 N m in T_L (the true T_L is 42.9 N m) and
    -3.9 rad/s in speed, against -0.19 N m and +0.007 rad/s with rk4."""
    _, x_eu, _ = _run(EKF, paper_preset, paper_run, discretisation="euler")
    _, x_rk, _ = _run(EKF, paper_preset, paper_run, discretisation="rk4")
    e_eu, e_rk = _errors(paper_run, x_eu), _errors(paper_run, x_rk)
    bias_eu, bias_rk = e_eu.mean(axis=0), e_rk.mean(axis=0)
    assert 80.0 < bias_eu[5] < 130.0, bias_eu
    assert -6.0 < bias_eu[4] < -2.0, bias_eu
    assert abs(bias_rk[5]) < 0.5 and abs(bias_rk[4]) < 0.02, bias_rk
    # The bias is systematic, not noise: it persists to the end of the run.
    assert e_eu[-1000:, 5].mean() > 80.0


@pytest.mark.parametrize(("disc", "tol"), [("rk4", 0.05), ("rk4x2", 0.01)])
def test_t_l_estimate_is_the_sample_averaged_load_torque(paper_preset, paper_run, disc, tol):
    """Per second (after the first), the mean T_L estimate equals the time average of the true load torque
    (from the plant's work integral) to ``tol`` (measured: 0.024 N m rk4, 0.002 N m rk4x2), while the
    end-of-sample logged T_L sits 0.21 N m above that average."""
    _, x_hat, _ = _run(EKF, paper_preset, paper_run, discretisation=disc)
    est = x_hat[:, 5].reshape(35, 1000).mean(axis=1)[1:]
    avg = paper_run["t_l_avg_per_s"][1:]
    assert np.abs(est - avg).max() < tol, np.abs(est - avg).max()
    logged = paper_run["x"][:, 5].reshape(35, 1000).mean(axis=1)[1:]
    assert 0.15 < (logged - avg).mean() < 0.3


def test_load_torque_steps_are_tracked(paper_preset):
    """Experiment A's supply run barely moves T_L after the start (42.9 N m throughout), so the tracking of a
    changing load is checked here: the paper preset's torque drive steps its command 20 -> 60 -> -20 N m.
    Measured (EKF, rk4, paper Q): the T_L error falls below 2 % of the step within 73 ms (+40 N m) and
    81 ms (-80 N m); the speed estimate takes the unexplained torque meanwhile (peaks of 4.3 and 8.7 rad/s
    16 ms after the steps) and is back below 0.1 rad/s within 78 and 106 ms."""
    pre = paper_preset
    cmd = np.full(3000, 20.0)
    cmd[1000:] = 60.0
    cmd[2000:] = -20.0
    tr = Simulator(pre.plant, pre.schedule, drive=pre.drive).run_torque(cmd)
    x = np.c_[tr["i_sa"], tr["i_sb"], tr["psi_ra"], tr["psi_rb"], tr["omega_m"], tr["t_l"]]
    z = CurrentSensor().measure(x[:, :2], np.random.default_rng(3))
    f = EKF.from_plant(pre.plant, ts=1e-3)
    e = f.run(np.c_[tr["u_sa"], tr["u_sb"]], z) - x
    for k0, step in ((1000, 40.0), (2000, 80.0)):
        assert np.abs(e[k0 + 150:k0 + 1000, 5]).max() < 0.02 * step
        assert np.abs(e[k0 + 200:k0 + 1000, 4]).max() < 0.1
    assert np.sqrt(np.mean(e[500:1000, 4] ** 2)) < 0.03 and f.recoveries == 0
