"""The paper's experiments A-D (``python evaluate.py estimators``): their acceptance numbers on a shortened
run, the output files, and the helpers they rest on.

The shortened run (``run(out, quick=True)``): A over the four rail conditions with 2 s segments (7 s), the
torque steps every 1 s, B over one reversal (6 -> -6 rad/s at 2 s, 4 s), D on those, filterpy timed on 500
steps. The full run's acceptance is checked by the slow test (about 25 s with compiled kernels cached).

Measured on the full run (see the module doc of railgym.experiments.estimators and out/estimators):
A EKF speed RMSE after 0.5 s 0.0088 rad/s (limit 0.50), T_L 0.037 N m (limit 2.1), worst F_a error over
the last second of a segment 0.31 % (limit 5 %); B: the speed estimate settles below 0.2 rad/s 0.32 s
after each reversal (limit 1 s).
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from railgym.experiments import estimators
from railgym.experiments.estimator_figures import FIGURES
from railgym.experiments.estimator_metrics import STATES, convergence_time, running_rmse, settling_time
from railgym.physics.simulation import Simulator

REQUIRED = ("rmse", "rmse_converged", "convergence_time_s")


@pytest.fixture(scope="module")
def quick(tmp_path_factory):
    out = tmp_path_factory.mktemp("estimators")
    summary = estimators.run(out, quick=True)
    return out, summary


# ----------------------------------------------------------------------------------------------------
# Output files and keys.
# ----------------------------------------------------------------------------------------------------


def test_run_writes_summary_with_required_keys(quick):
    out, summary = quick
    data = json.loads((out / "summary.json").read_text())
    for exp, kinds in (("A", ("ekf",)), ("B", ("ekf",)), ("C", ("ekf", "ukf"))):
        for kind in kinds:
            block = data[exp][kind]
            assert block["runtime_s"] > 0.0, (exp, kind)
            for s in STATES:
                for key in REQUIRED:
                    assert key in block[s], (exp, kind, s, key)
                assert np.isfinite(block[s]["rmse"]) and np.isfinite(block[s]["rmse_converged"])
    for kind in ("ekf", "ukf"):
        assert set(data["D"][kind]) == {c[0] for c in estimators.D_CASES}
        for case in data["D"][kind].values():
            for s in STATES:
                for key in REQUIRED:
                    assert key in case[s]
    for key in ("filterpy_ekf", "filterpy_ukf"):
        assert data["C"][key]["runtime_s"] > 0.0
    for chk in data["acceptance"].values():
        assert set(chk) >= {"value", "limit", "pass"}
    assert data["A"]["euler_bias"]["T_L_nm"] > 50.0


def test_run_writes_figures_and_csv(quick):
    out, summary = quick
    for name in FIGURES:
        assert (out / name).stat().st_size > 10_000, name
    for name in summary["csv"]:
        head = (out / name).read_text().splitlines()[:2]
        assert len(head) == 2 and "," in head[0], name
    header = (out / "A_C_supply_run.csv").read_text().splitlines()[0].split(",")
    assert {"t", "omega_m", "T_L", "F_a", "T_L_ekf", "T_L_ukf", "T_L_ekf_euler"} <= set(header)


def test_report_lists_tables_and_acceptance(quick):
    _, summary = quick
    text = estimators.report(summary)
    for word in ("RMSE", "Run time", "filterpy", "Acceptance", "A_speed_rmse", "B_speed_error_settling", "R_s-20%"):
        assert word in text, word


# ----------------------------------------------------------------------------------------------------
# Acceptance on the shortened run.
# ----------------------------------------------------------------------------------------------------


def test_experiment_a_acceptance_shortened(quick):
    _, summary = quick
    a = summary["A"]["ekf"]
    assert a["omega_m"]["rmse_converged"] <= 0.005 * a["omega_m"]["scale"]
    assert a["T_L"]["rmse_converged"] <= 0.02 * a["T_L"]["scale"]
    # Regression bounds, about 3x the measured 0.0088 rad/s and 0.04 N m.
    assert a["omega_m"]["rmse_converged"] < 0.03 and a["T_L"]["rmse_converged"] < 0.15
    assert len(summary["A"]["segments"]) == 4
    for seg in summary["A"]["segments"]:
        assert seg["max_rel_error_last_second"] < 0.05, seg
    for name in ("A_speed_rmse", "A_T_L_rmse", "A_F_a_last_second"):
        assert summary["acceptance"][name]["pass"], summary["acceptance"][name]
    assert a["recoveries"] == 0 and summary["C"]["ukf"]["recoveries"] == 0


def test_experiment_b_one_reversal_settles_within_1s(quick):
    _, summary = quick
    (rev,) = summary["B"]["reversals"]
    assert rev["estimate_settle_s"] is not None and rev["estimate_settle_s"] <= 1.0, rev
    assert rev["tracking_settle_s"] is not None and rev["tracking_settle_s"] <= 1.0, rev
    assert summary["acceptance"]["B_speed_error_settling"]["pass"]
    assert summary["B"]["ekf"]["recoveries"] == 0
    # The loop ran railgym's EKF: replaying its record offline gives the same estimates.
    assert summary["B"]["replay_max_abs_diff"] < 1e-9


def test_euler_bias_and_ukf_agree_with_tests_of_the_filters(quick):
    """The shortened run reproduces tests/estimation/test_convergence.py's figures: Euler biased by about
    +100 N m and -4 rad/s, rk4 unbiased; the UKF matches the EKF's steady errors."""
    _, summary = quick
    eb = summary["A"]["euler_bias"]
    assert 80.0 < eb["T_L_nm"] < 130.0 and -6.0 < eb["omega_m_rad_s"] < -2.0
    assert abs(eb["rk4_T_L_nm"]) < 0.1 and abs(eb["rk4_omega_m_rad_s"]) < 0.02
    c = summary["C"]
    assert abs(c["ukf"]["T_L"]["rmse_converged"] - c["ekf"]["T_L"]["rmse_converged"]) < 0.01
    assert max(c["filterpy_ekf"]["max_abs_diff_vs_railgym"].values()) < 1e-6


def test_robustness_cases_have_the_expected_signature(quick):
    """Warm start: R_r errors show in the speed (the slip), R_s errors in T_L; J_eqv hardly matters at
    constant speed. Every warm-started case converges."""
    _, summary = quick
    d = summary["D"]["ekf"]
    nom = d["nominal"]
    for case in ("R_r+20%", "R_r-20%"):
        assert d[case]["omega_m"]["rmse_converged"] > 50 * nom["omega_m"]["rmse_converged"]
    for case in ("R_s+20%", "R_s-20%"):
        assert d[case]["T_L"]["rmse_converged"] > 10 * nom["T_L"]["rmse_converged"]
    for case in ("J_eqv+20%", "J_eqv-20%"):
        assert d[case]["T_L"]["rmse_converged"] < 2 * nom["T_L"]["rmse_converged"]
    assert not any(m["diverged"] for kind in ("ekf", "ukf") for m in summary["D"][kind].values())


@pytest.mark.slow
def test_full_run_meets_acceptance(tmp_path):
    summary = estimators.run(tmp_path, figures=False, csv=False)
    for name, chk in summary["acceptance"].items():
        assert chk["pass"], (name, chk)
    assert len(summary["B"]["reversals"]) == 2
    assert (tmp_path / "summary.json").exists()


# ----------------------------------------------------------------------------------------------------
# Helpers.
# ----------------------------------------------------------------------------------------------------


def test_log_sample_mean_columns_match_the_work_integral(paper_preset):
    """``f_a_mean`` integrates to the plant's work integral; ``t_l_mean`` is its eq. (18) image; the
    end-of-sample value sits about 0.2 N m above the sample average (the within-sample ripple)."""
    pre = paper_preset
    sim = Simulator(pre.plant, pre.schedule, supply=pre.supply)
    tr = sim.run_supply(2.0)
    assert np.sum(tr["f_a_mean"]) * 1e-3 == pytest.approx(sim.work[0], rel=1e-12)
    np.testing.assert_allclose(tr["t_l_mean"], pre.plant.drivetrain.load_torque(tr["f_a_mean"]), rtol=1e-12)
    late = tr["t"] > 1.0
    assert 0.15 < np.mean(tr["t_l"][late] - tr["t_l_mean"][late]) < 0.3
    # The drive's log has the columns too.
    tq = Simulator(pre.plant, pre.schedule, drive=pre.drive).run_torque(30.0, duration=0.2)
    assert np.all(np.isfinite(tq["t_l_mean"])) and abs(tq["t_l_mean"][-1] - tq["t_l"][-1]) < 2.0


def test_convergence_and_settling_definitions():
    t = np.arange(1, 1001) * 1e-3
    err = np.where(t < 0.3, 1.0, 0.001)
    assert convergence_time(t, err, 0.01, t_window=1.0) == pytest.approx(0.299)
    assert convergence_time(t, np.zeros_like(t), 0.01, t_window=1.0) == 0.0
    assert convergence_time(t, np.ones_like(t), 0.01, t_window=1.0) is None
    # Only the window counts: a later excursion does not move the convergence time.
    err2 = err.copy()
    err2[800] = 5.0
    assert convergence_time(t, err2, 0.01, t_window=0.5) == pytest.approx(0.299)
    assert settling_time(t, err2, 0.5, 1.0, 0.01) == pytest.approx(0.301)
    assert settling_time(t, err, 0.5, 1.0, 0.01) == 0.0
    rr = running_rmse(np.array([3.0, 4.0]))
    np.testing.assert_allclose(rr, [3.0, np.sqrt(12.5)])


def test_rmse_against_the_pcrlb_on_the_shortened_run(quick):
    """On the filters' own model (4 runs) the EKF and UKF attain the bound (speed and T_L ratios within
    15 % of 1; measured 1.012, 1.015); on A's real plant the EKF meets the 1.5x target (measured speed
    1.14, T_L 0.62: the real load torque does not random-walk, so the filter beats the model's bound)."""
    out, summary = quick
    b = summary["bounds"]
    for kind in ("ekf", "ukf"):
        for s in ("omega_m", "T_L"):
            assert 0.85 < b["A_model"][kind]["ratio"][s] < 1.15, (kind, s, b["A_model"][kind]["ratio"][s])
            assert b["A_plant"][kind]["ratio"][s] < 1.5
    assert summary["acceptance"]["A_pcrlb_ratio"]["pass"]
    assert (out / "fig_pcrlb.png").stat().st_size > 10_000
