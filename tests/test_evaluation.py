"""The benchmark metrics on a synthetic trajectory with a known answer, the held-out / validation grouping,
and evaluate.py end to end (one controller, the paper scenario, one seed) through a subprocess."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from railgym.evaluation import TRACE_KEYS, episode_metrics
from railgym.experiments.benchmark import _random_group, markdown_table, summarise

ROOT = Path(__file__).resolve().parents[1]


def _synthetic(dt=0.01, n=1000):
    """10 s: the demand is 10 kN, the peak 8 kN until t = 4 s, then 4 kN (a 50 % drop). The axle delivers
    7 kN before the drop; after it runs past the peak (creepage 0.05 > 0.02) at 2 kN for 1 s, then delivers
    3.8 kN left of the peak."""
    t = (np.arange(n) + 1) * dt
    tr = {k: np.zeros(n) for k in TRACE_KEYS}
    tr["time_s"] = t
    drop = t > 4.0
    past = drop & (t <= 5.0)
    peak = np.where(drop, 4000.0, 8000.0)
    f = np.where(drop, np.where(past, 2000.0, 3800.0), 7000.0)
    tr.update(peak_force_n=peak, peak_force_mean_n=peak, demand_force_n=np.full(n, 10_000.0),
              target_force_n=np.minimum(10_000.0, peak), adhesion_force_n=f, adhesion_force_mean_n=f,
              adhesion_force_est_n=f + 50.0, creepage=np.where(past, 0.05, 0.01), peak_creepage=np.full(n, 0.02),
              slip_speed_mps=np.where(past, 0.5, 0.1), time_past_peak_s=np.where(past, dt, 0.0),
              wear_increment_j=2 * f * np.where(past, 0.5, 0.1) * dt,
              torque_ref_nm=np.where(drop, 500.0, 1000.0))
    return tr, dt


def test_metrics_of_a_synthetic_trajectory():
    tr, dt = _synthetic()
    m = episode_metrics(tr, dt)
    delivered = 4.0 * 7000 + 1.0 * 2000 + 5.0 * 3800
    achievable = 4.0 * 8000 + 6.0 * 4000
    assert m["utilisation"] == pytest.approx(delivered / achievable, rel=1e-9)
    assert m["time_past_peak_frac"] == pytest.approx(0.1)
    assert m["max_creepage"] == pytest.approx(0.05)
    assert m["max_slip_speed_mps"] == pytest.approx(0.5)
    assert m["n_adhesion_drops"] == 1
    # recovered at t = 5.01 s: left of the peak and 3.8 kN >= 0.9 x 4 kN for the 0.2 s hold; the drop is
    # detected on its first step (t = 4.01 s)
    assert m["recovery_time_s"] == pytest.approx(1.0, abs=1.5 * dt)
    lost = 2 * (4.0 * 1000 + 1.0 * 2000 + 5.0 * 200)
    assert m["traction_lost_ns"] == pytest.approx(lost, rel=1e-6)
    wear = 2 * (4.0 * 7000 * 0.1 + 1.0 * 2000 * 0.5 + 5.0 * 3800 * 0.1)
    assert m["wear_energy_j"] == pytest.approx(wear, rel=1e-9)
    assert m["torque_rms_nm"] == pytest.approx(np.sqrt(0.4 * 1000**2 + 0.6 * 500**2), rel=1e-3)
    assert m["torque_rate_rms_nmps"] == pytest.approx(np.sqrt((500 / dt) ** 2 / 999), rel=1e-9)
    assert m["adhesion_force_rmse_n"] == pytest.approx(50.0)
    assert m["duration_s"] == pytest.approx(10.0) and not m["terminated"]


def test_an_unrecovered_drop_counts_the_rest_of_the_episode():
    tr, dt = _synthetic()
    tr["creepage"] = np.where(tr["time_s"] > 4.0, 0.05, 0.01)  # past the peak to the end
    m = episode_metrics(tr, dt)
    assert m["recovery_time_s"] == pytest.approx(6.0, abs=1.5 * dt)


def test_held_out_and_validation_scenarios_are_reported_apart():
    assert _random_group("random:3") == "held_out"
    assert _random_group("random:100003") == "validation"
    assert _random_group("paper") is None and _random_group("random") is None
    recs = [{"controller": "c", "scenario": s, "utilisation": u, "time_past_peak_frac": 0.0, "max_creepage": 0.0,
             "recovery_time_s": 0.0, "wear_energy_j": 0.0, "adhesion_force_rmse_n": 0.0}
            for s, u in (("random:1", 0.8), ("random:2", 0.6), ("random:100001", 0.1), ("random:100002", 0.3))]
    summ = summarise(recs, ["c"])["c"]
    assert summ["held_out"]["utilisation"] == pytest.approx(0.7)
    assert summ["validation"]["utilisation"] == pytest.approx(0.2)
    table = markdown_table(recs, ["c"], [r["scenario"] for r in recs])
    assert "| c | **held-out mean** | 2 | 0.700 |" in table and "| c | **validation mean** | 2 | 0.200 |" in table


def test_evaluate_py_smoke(tmp_path):
    out = tmp_path / "bench"
    proc = subprocess.run([sys.executable, "evaluate.py", "--controllers", "sensorless_pi", "--scenarios", "paper",
                           "--seeds", "3", "--no-progress", "--out", str(out)],
                          cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-2000:]
    recs = json.loads((out / "results.json").read_text())
    assert len(recs) == 1
    rec = recs[0]
    for key in ("controller", "scenario", "seed", "utilisation", "time_past_peak_frac", "max_creepage",
                "recovery_time_s", "wear_energy_j", "adhesion_force_rmse_n"):
        assert key in rec
    assert rec["controller"] == "sensorless_pi" and rec["scenario"] == "paper" and rec["seed"] == 3
    assert 0.85 < rec["utilisation"] <= 1.0 and rec["time_past_peak_frac"] < 0.02  # the PI's paper target
    assert (out / "results.csv").read_text().count("\n") == 2
    assert "sensorless_pi" in (out / "results.md").read_text()
    for fig in ("utilisation.png", "creepage_paper.png", "operating_points_paper.png", "intervals.png", "phases.png"):
        assert (out / fig).stat().st_size > 1000


def test_paired_differences_against_the_reference():
    from railgym.experiments.benchmark import paired_differences, paired_table

    recs = []
    for k, (u_ref, u_c) in enumerate(((0.80, 0.82), (0.70, 0.71), (0.90, 0.93))):
        for c, u in (("sensorless_pi", u_ref), ("rl", u_c)):
            recs.append({"controller": c, "scenario": f"random:{k}", "seed": 0, "utilisation": u,
                         "time_past_peak_frac": 0.01 if c == "rl" else 0.0})
    recs.append({"controller": "rl", "scenario": "random:100001", "seed": 0, "utilisation": 0.0,
                 "time_past_peak_frac": 1.0})  # validation: not paired
    d = paired_differences(recs, ["sensorless_pi", "rl"])["rl"]
    assert d["n_episodes"] == 3
    assert d["utilisation"]["mean"] == pytest.approx(0.02)
    assert d["utilisation"]["se"] == pytest.approx(np.std([0.02, 0.01, 0.03], ddof=1) / np.sqrt(3))
    assert d["time_past_peak_frac"]["mean"] == pytest.approx(0.01) and d["time_past_peak_frac"]["se"] == 0.0
    assert d["utilisation"]["probability_of_improvement"] == 1.0
    assert d["time_past_peak_frac"]["probability_of_improvement"] == 0.0  # more time past the peak in every pair
    assert "| rl | 3 | +0.0200 [" in paired_table({"rl": d})
