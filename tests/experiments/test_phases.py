"""The phase split of the traction lost on a synthetic trajectory with a known answer."""

from __future__ import annotations

import numpy as np
import pytest

from railgym.evaluation import episode_metrics
from railgym.experiments.phases import PHASES, phase_labels, traction_lost_by_phase

DT = 0.01


def _trace():
    """20 s at 10 ms. Target 1000 N (peak 1000 N, 1250 N from 12 s on, 500 N from 5 s to 8 s).

    * 0-1 s: the force ramps from 0 to 1000 N and first reaches 900 N at 0.9 s (start-up);
    * 1-5 s: 980 N on a 1000 N target (steady: 20 N lost);
    * 5 s: the peak falls to 500 N; the force overshoots (creepage past the peak) and sits at 300 N until 6 s,
      then 500 N with the creepage left of the peak: recovered after 6.2 s (0.2 s hold);
    * 8 s: the peak rises back to 1000 N (a rise of 100 %); the force holds 500 N until 9 s, then 1000 N:
      the rise window closes at 9.2 s;
    * 12 s: the peak rises to 1250 N; the force follows at once (window closes after 0.2 s, nothing lost).
    """
    t = np.arange(2000) * DT
    peak = np.where(t < 5, 1000.0, np.where(t < 8, 500.0, np.where(t < 12, 1000.0, 1250.0)))
    target = peak.copy()
    f = np.where(t < 1.0, 1000.0 * t, 980.0)
    f = np.where((t >= 5) & (t < 6), 300.0, np.where((t >= 6) & (t < 8), 500.0, f))
    f = np.where((t >= 8) & (t < 9), 500.0, np.where(t >= 9, np.minimum(target, 1000.0), f))
    f = np.where(t >= 12, 1250.0, f)
    xi = np.where((t >= 5) & (t < 6), 0.05, 0.01)
    z = np.zeros_like(t)
    return {"time_s": t, "creepage": xi, "peak_creepage": np.full_like(t, 0.02), "adhesion_force_mean_n": f,
            "adhesion_force_n": f, "adhesion_force_est_n": f, "target_force_n": target, "demand_force_n": target + 1e4,
            "peak_force_n": peak, "peak_force_mean_n": peak, "time_past_peak_s": np.where(xi > 0.02, DT, 0.0),
            "max_creepage_step": xi, "slip_speed_mps": z, "torque_ref_nm": z, "wear_increment_j": z}


def test_phase_labels_of_a_known_trajectory():
    tr = _trace()
    labels = phase_labels(tr, DT)
    names = np.array(PHASES)[labels]
    t = tr["time_s"]
    assert set(names[t < 0.9 - 1e-9]) == {"startup"} and names[90] == "steady"
    assert set(names[(t > 0.95) & (t < 4.99)]) == {"steady"}
    assert set(names[(t >= 5.0 - 1e-9) & (t < 6.2 - 1e-9)]) == {"after_drop"} and names[620] == "steady"
    assert set(names[(t >= 8.0 - 1e-9) & (t < 9.2 - 1e-9)]) == {"after_rise"} and names[920] == "steady"
    assert set(names[(t >= 12.0 - 1e-9) & (t < 12.2 - 1e-9)]) == {"after_rise"} and names[1220] == "steady"


def test_traction_lost_by_phase_known_answer_and_sum():
    tr = _trace()
    out = traction_lost_by_phase(tr, DT)
    t = tr["time_s"]
    startup = 2 * np.sum(1000.0 - 1000.0 * t[t < 0.9 - 1e-9]) * DT  # ramp below 900 N
    # steady: the end of the ramp (0.90-0.99 s, 100 ... 10 N short) and 1-5 s at 20 N short
    steady = 2 * (np.sum(1000.0 - 1000.0 * t[90:100]) + 20.0 * 400) * DT
    after_drop = 2 * 200.0 * 1.0  # 300 N on a 500 N target for 1 s, then nothing
    after_rise = 2 * 500.0 * 1.0  # 500 N on a 1000 N target for 1 s
    assert out["traction_lost_startup_ns"] == pytest.approx(startup)
    assert out["traction_lost_steady_ns"] == pytest.approx(steady)
    assert out["traction_lost_after_drop_ns"] == pytest.approx(after_drop)
    assert out["traction_lost_after_rise_ns"] == pytest.approx(after_rise)
    total = episode_metrics(tr, DT)["traction_lost_ns"]
    assert sum(out[f"traction_lost_{p}_ns"] for p in PHASES) == pytest.approx(total, rel=1e-12)
    assert sum(out[f"time_{p}_s"] for p in PHASES) == pytest.approx(20.0)
    assert out["time_after_drop_s"] == pytest.approx(1.2) and out["time_after_rise_s"] == pytest.approx(1.4)
    # The creepage is past the peak from 5 s to 6 s only: all of it after the drop.
    assert out["past_peak_after_drop_s"] == pytest.approx(1.0)
    assert out["past_peak_startup_s"] == out["past_peak_steady_s"] == out["past_peak_after_rise_s"] == 0.0
    assert sum(out[f"past_peak_{p}_s"] for p in PHASES) == pytest.approx(np.sum(tr["time_past_peak_s"]))


def test_past_peak_split_follows_the_phase_labels():
    tr = _trace()
    t = tr["time_s"]
    xi = np.where((t >= 2.0) & (t < 2.5), 0.03, tr["creepage"])  # half a second past the peak in steady running
    tr["creepage"], tr["time_past_peak_s"] = xi, np.where(xi > 0.02, DT, 0.0)
    out = traction_lost_by_phase(tr, DT)
    assert out["past_peak_steady_s"] == pytest.approx(0.5) and out["past_peak_after_drop_s"] == pytest.approx(1.0)


def test_unclosed_window_lasts_to_the_end():
    tr = _trace()
    tr["adhesion_force_mean_n"] = np.where(tr["time_s"] >= 8, 500.0, tr["adhesion_force_mean_n"])
    out = traction_lost_by_phase(tr, DT)
    assert out["time_after_rise_s"] == pytest.approx(12.0)  # 8 s to the end (the 12 s rise is inside it)
