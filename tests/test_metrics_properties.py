"""Property tests of the benchmark metrics (``railgym.evaluation.episode_metrics``): a constant trajectory
has closed-form values.

For n steps of length dt with constant F_mean, F_demand, F_peak (mean and end), F_target, creepage xi,
peak creepage xi*, slip speed s, torque reference T, estimated force F_hat against the true F, time past
the peak p per step and wear increment q per step:

    utilisation = F_mean / max(min(F_demand, F_peak), 0) (NaN if that is 0)
    time_past_peak_frac = p / dt,  max_creepage = |xi|,  max_slip_speed = |s|
    traction_lost = 2 n dt max(F_target - F_mean, 0),  wear = n q
    torque_rms = |T|,  torque_rate_rms = 0,  adhesion_force_rmse = |F_hat - F|
    no adhesion drops (the peak does not fall): recovery_time = 0,  duration = n dt
"""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from railgym.evaluation import MIN_ACHIEVABLE_NS, TRACE_KEYS, episode_metrics

val = st.floats(min_value=-1e5, max_value=1e5, allow_nan=False)
posv = st.floats(min_value=1e-3, max_value=1e5, allow_nan=False)


@settings(max_examples=200, deadline=None)
@given(n=st.integers(1, 300), dt=st.sampled_from([1e-3, 5e-3, 0.01, 0.1]), f_mean=val, f_demand=val, f_peak=posv,
       f_target=posv, xi=st.floats(-2.0, 2.0), xi_star=st.floats(1e-4, 0.5), slip=val, torque=val, f=val, f_hat=val,
       past_frac=st.floats(0.0, 1.0), wear=st.floats(0.0, 1e4), terminated=st.booleans())
def test_constant_trajectory_has_the_closed_form_metrics(n, dt, f_mean, f_demand, f_peak, f_target, xi, xi_star,
                                                          slip, torque, f, f_hat, past_frac, wear, terminated):
    const = {"creepage": xi, "peak_creepage": xi_star, "max_creepage_step": abs(xi), "slip_speed_mps": slip,
             "adhesion_force_n": f, "adhesion_force_mean_n": f_mean, "adhesion_force_est_n": f_hat,
             "peak_force_n": f_peak, "peak_force_mean_n": f_peak, "demand_force_n": f_demand,
             "target_force_n": f_target, "torque_cmd_nm": torque, "torque_ref_nm": torque,
             "vehicle_speed_mps": 10.0, "time_past_peak_s": past_frac * dt, "wear_increment_j": wear,
             "mu_0": 0.3, "motor_speed_radps": 100.0, "motor_speed_est_radps": 100.0, "load_torque_nm": 1.0,
             "load_torque_est_nm": 1.0}
    assert set(const) == set(TRACE_KEYS) - {"time_s"}
    tr = {k: np.full(n, v, dtype=float) for k, v in const.items()}
    tr["time_s"] = (np.arange(n) + 1) * dt
    m = episode_metrics(tr, dt, terminated)
    ach = max(min(f_demand, f_peak), 0.0)
    if np.sum(np.full(n, ach)) * dt >= MIN_ACHIEVABLE_NS:
        assert math.isclose(m["utilisation"], f_mean / ach, rel_tol=1e-9, abs_tol=1e-12)
    else:
        assert math.isnan(m["utilisation"])
    assert math.isclose(m["time_past_peak_frac"], past_frac, rel_tol=1e-9, abs_tol=1e-12)
    assert m["max_creepage"] == abs(xi) and m["max_slip_speed_mps"] == abs(slip)
    assert math.isclose(m["traction_lost_ns"], 2 * n * dt * max(f_target - f_mean, 0.0), rel_tol=1e-9, abs_tol=1e-9)
    assert math.isclose(m["wear_energy_j"], n * wear, rel_tol=1e-9, abs_tol=1e-9)
    assert math.isclose(m["torque_rms_nm"], abs(torque), rel_tol=1e-9, abs_tol=1e-12)
    assert m["torque_rate_rms_nmps"] == 0.0
    assert math.isclose(m["adhesion_force_rmse_n"], abs(f_hat - f), rel_tol=1e-9, abs_tol=1e-9)
    assert m["n_adhesion_drops"] == 0 and m["recovery_time_s"] == 0.0
    assert m["terminated"] is terminated
    assert math.isclose(m["duration_s"], n * dt, rel_tol=1e-12)
