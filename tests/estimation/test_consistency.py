"""Are the filters consistent? NEES and NIS over 50 seeded Monte Carlo runs against chi-square bounds.

Bar-Shalom's tests (``railgym.estimation.consistency``): the average over the runs and the steps after
0.5 s of the NEES (6 states) and of the NIS (2 currents) must lie inside the two-sided 95 % interval of
``chi2(N d) / N`` with N = 50 runs: [5.08, 7.00] for the NEES, [1.48, 2.59] for the NIS.

Where the filter's model is the plant (the matched-model Monte Carlo: the filter's own RK4 model driven
by experiment A's supply voltages, process noise of the paper's printed Q, the library's current sensor),
both must hold, and the innovations must be white (Bar-Shalom's third test: lag-1 and lag-2
autocorrelation within 4 standard deviations, 0.0113 for 50 x 2,500 pairs). Measured (3 s, after 0.5 s):
EKF NEES 5.93, NIS 1.996, lag-1 autocorrelation (0.0051, -0.0039); the UKF the same to three digits.

The faults these tests catch, each injected into a scratch copy of the library and measured with this
file (not committed):

* the filters' Q x 2: NEES 3.82 (below 5.08); Q x 0.5: NEES 10.48 (above 7.00);
* the filters' R x 2: NIS 1.015 (below 1.48), NEES 5.24; R x 0.5: NIS 3.95, NEES 7.64;
* a wrong gain, ``K`` x 0.5 in ``gain_update_kernel``: EKF NEES 5.95 and NIS 2.00, inside (the Joseph
  update keeps P true to whatever gain is used), but the innovations are no longer white: lag-1
  autocorrelation 0.036 and 0.027 (above 0.0113); UKF NEES 4.82 (below 5.08: its ``P- - K S K^T``
  update assumes the optimal gain);
* silent current sensors (``current_sensor_kernel`` adding no noise): NIS 0.040, NEES 4.38, lag-1
  autocorrelation 0.95.

Against the real plant the model does not match, and the report says by how much (asserted as measured
facts, not as consistency): on experiment A's plant run (7 states, T_L following the contact and
rippling within the held-voltage sample, scored against the sample average) and inside the env's
observation pipeline (``tests/envs/test_sensor_noise.py``).
"""

from __future__ import annotations

import numpy as np
import pytest

from railgym.estimation import EKF, CurrentSensor
from railgym.estimation.consistency import (
    average_statistic,
    chi2_interval,
    innovation_autocorrelation,
    mc_filter_run,
    simulate_model,
)
from railgym.physics.simulation import Simulator

N_RUNS = 50
DURATION_S = 3.0
K_FROM = 500  # steps of 1 ms: the statistics are averaged after 0.5 s
# The paper's Results section, typed in again here (the truth's noise): a mis-scaled PAPER_Q / PAPER_R in
# the library then makes the filter's model differ from this plant.
PRINTED_Q = np.diag([3.88e-7, 1.00e-12, 1.39e-16, 1.42e-16, 1.85e-10, 1.85e-3]) * 0.099
# The env-preset-like start: close to the truth, so the time average is not dominated by the first steps.
P0 = np.diag([1e-2, 1e-2, 1e-4, 1e-4, 1.0, 10.0])

NEES_BOUNDS = chi2_interval(6, N_RUNS)
NIS_BOUNDS = chi2_interval(2, N_RUNS)


@pytest.fixture(scope="module")
def supply_voltages(paper_preset):
    pre = paper_preset
    tr = Simulator(pre.plant, pre.schedule, supply=pre.supply).run_supply(DURATION_S)
    return tr


@pytest.fixture(scope="module")
def matched(paper_preset, supply_voltages):
    """50 truth trajectories of the filter's model (the paper's printed Q) on A's voltages, measured by the
    library's current sensor (default R) with seeded noise."""
    pre, tr = paper_preset, supply_voltages
    u = np.c_[tr["u_sa"], tr["u_sb"]]
    x_init = np.r_[pre.plant.initial_state()[:5], 0.0]
    m = pre.plant.motor.pack(pre.plant.drivetrain.j_eqv, pre.plant.drivetrain.c_v)
    rng = np.random.default_rng(1)
    _, xt, _ = simulate_model(x_init, u, m, PRINTED_Q, np.eye(2), 1e-3, rng, n_runs=N_RUNS, P0=P0)
    z = CurrentSensor().measure(xt[:, :, :2].reshape(-1, 2), rng).reshape(N_RUNS, -1, 2)
    return {"u": u, "x": xt, "z": z, "x_init": x_init, "m": m}


def _run(kind, d, Q=None, R=None):
    f = EKF()  # the library's default tuning (PAPER_Q, PAPER_R): what the filters use unless told
    q = f.Q if Q is None else Q
    r = f.R if R is None else R
    return mc_filter_run(kind, d["x"], d["z"], d["u"], d["x_init"], P0, d["m"], q, r, 1e-3)


def _inside(value, bounds):
    return bounds[0] <= value <= bounds[1]


@pytest.mark.parametrize("kind", ["ekf", "ukf"])
def test_matched_model_nees_and_nis_inside_the_95_percent_bounds(matched, kind):
    r = _run(kind, matched)
    nees, nis = average_statistic(r["nees"], K_FROM), average_statistic(r["nis"], K_FROM)
    assert r["recoveries"] == 0
    assert _inside(nees, NEES_BOUNDS), (kind, nees, NEES_BOUNDS)
    assert _inside(nis, NIS_BOUNDS), (kind, nis, NIS_BOUNDS)
    # Whiteness: the innovations' lag-1 and lag-2 autocorrelations within 4 standard deviations of zero.
    pairs = N_RUNS * (r["innov"].shape[1] - K_FROM)
    for lag in (1, 2):
        rho = innovation_autocorrelation(r["innov"], lag, K_FROM)
        assert np.all(np.abs(rho) < 4.0 / np.sqrt(pairs)), (kind, lag, rho)
    # The errors are unbiased too: the run-averaged speed and T_L errors after 0.5 s are within 3 standard
    # errors of the run average (each run's time average counted as one sample).
    for j in (4, 5):
        per_run = r["err"][:, K_FROM:, j].mean(axis=1)
        assert abs(per_run.mean()) < 3.0 * per_run.std(ddof=1) / np.sqrt(N_RUNS), (kind, j)


def test_the_tests_reject_a_mis_scaled_q_or_r(matched):
    """The same statistics with the filter's Q or R off by 2x leave the bounds (the power of the test)."""
    f = EKF()
    q2 = average_statistic(_run("ekf", matched, Q=2.0 * f.Q)["nees"], K_FROM)
    qh = average_statistic(_run("ekf", matched, Q=0.5 * f.Q)["nees"], K_FROM)
    r2 = _run("ekf", matched, R=2.0 * f.R)
    rh = _run("ekf", matched, R=0.5 * f.R)
    assert q2 < NEES_BOUNDS[0] and qh > NEES_BOUNDS[1], (q2, qh)
    assert average_statistic(r2["nis"], K_FROM) < NIS_BOUNDS[0]
    assert average_statistic(rh["nis"], K_FROM) > NIS_BOUNDS[1]


@pytest.fixture(scope="module")
def plant_runs(paper_preset, supply_voltages):
    """Experiment A's plant run (3 s, dry rail) measured 50 times with independent seeded sensor noise."""
    tr = supply_voltages
    pre = paper_preset
    u = np.c_[tr["u_sa"], tr["u_sb"]]
    x = np.c_[tr["i_sa"], tr["i_sb"], tr["psi_ra"], tr["psi_rb"], tr["omega_m"], tr["t_l_mean"]]
    xt = np.broadcast_to(x, (N_RUNS,) + x.shape)
    z = CurrentSensor().measure(np.tile(x[:, :2], (N_RUNS, 1)), np.random.default_rng(2)).reshape(N_RUNS, -1, 2)
    m = pre.plant.motor.pack(pre.plant.drivetrain.j_eqv, pre.plant.drivetrain.c_v)
    return {"u": u, "x": xt, "z": z, "x_init": np.r_[pre.plant.initial_state()[:5], 0.0], "m": m}


@pytest.mark.parametrize("kind", ["ekf", "ukf"])
def test_against_the_real_plant_nis_is_consistent_and_nees_measures_the_model_mismatch(plant_runs, kind):
    """On A's real plant the NIS stays inside its bounds (measured EKF 2.13, UKF 2.13: the innovation is
    dominated by R, which the sensor matches), while the 6-state NEES is far above them (EKF 565, UKF 565).
    Per state, e_i^2 / P_ii after 0.5 s: currents 8.7 and 9.2, fluxes 5.7 and 5.8, speed 1.3, T_L 0.39.
    The filter's Q gives the currents and fluxes a 1-ms prediction uncertainty of 2e-4 A and 4e-9 Wb, but
    the plant's load torque ripples within each held-voltage sample (the contact follows the creepage)
    and the constant-speed vehicle fixes the speed that the filter lets random-walk, so the current error
    (0.0087 A rms) is three times the filter's P says, and the strong current-flux-speed correlations of P
    make the full NEES much larger than its diagonal terms. Speed and T_L alone are roughly consistent."""
    r = _run(kind, plant_runs)
    nis = average_statistic(r["nis"], K_FROM)
    nees = average_statistic(r["nees"], K_FROM)
    assert _inside(nis, NIS_BOUNDS), (kind, nis)
    assert nees > NEES_BOUNDS[1], (kind, nees)
