"""The across-seeds report on synthetic evaluation records with known answers."""

from __future__ import annotations

import json

import numpy as np
import pytest

from agents import seed_report


def _records():
    rng = np.random.default_rng(0)
    recs = []
    base = rng.uniform(0.7, 0.95, 30)
    for i, b in enumerate(base):
        scen = f"random:{i}"
        recs.append({"controller": "sensorless_pi", "scenario": scen, "seed": 0, "utilisation": b,
                     "time_past_peak_frac": 0.01})
        for s, gain in enumerate((0.01, 0.02, 0.03)):
            recs.append({"controller": f"rl_residual_s{s}", "scenario": scen, "seed": 0, "utilisation": b + gain,
                         "time_past_peak_frac": 0.005})
    # A validation episode and an episode only one controller ran are left out of the held-out report.
    recs.append({"controller": "sensorless_pi", "scenario": "random:100000", "seed": 0, "utilisation": 0.1,
                 "time_past_peak_frac": 0.5})
    recs.append({"controller": "sensorless_pi", "scenario": "random:99", "seed": 0, "utilisation": 0.1,
                 "time_past_peak_frac": 0.5})
    return recs


def test_runs_are_grouped_by_their_seed_suffix():
    groups = seed_report.group_runs(["rl_s2", "rl_s0", "sensorless_pi", "x_s1", "rl_s10"])
    assert groups == {"rl_s*": ["rl_s0", "rl_s2", "rl_s10"], "sensorless_pi": ["sensorless_pi"], "x_s*": ["x_s1"]}
    # A shipped policy labelled like the configuration stays apart from its seeds.
    assert seed_report.group_runs(["rl", "rl_s0", "rl_s1"]) == {"rl": ["rl"], "rl_s*": ["rl_s0", "rl_s1"]}


def test_report_pairs_the_runs_with_the_reference(tmp_path):
    (tmp_path / "results.json").write_text(json.dumps(_records()))
    assert seed_report.main([str(tmp_path), "--n-resamples", "200"]) == 0
    rep = json.loads((tmp_path / "seeds.json").read_text())
    assert rep["n_episodes"] == 30
    rl = rep["configurations"]["rl_residual_s*"]
    assert rl["runs"] == ["rl_residual_s0", "rl_residual_s1", "rl_residual_s2"]
    assert rl["utilisation"]["run_diff_means"] == pytest.approx([0.01, 0.02, 0.03])
    assert rl["utilisation"]["diff_mean"] == pytest.approx(0.02)
    assert 0.01 <= rl["utilisation"]["diff_ci_low"] < 0.02 < rl["utilisation"]["diff_ci_high"] <= 0.03
    assert rl["utilisation"]["probability_of_improvement"] == 1.0
    assert rl["time_past_peak_frac"]["diff_mean"] == pytest.approx(-0.005)
    assert "diff_mean" not in rep["configurations"]["sensorless_pi"]["utilisation"]
    md = (tmp_path / "seeds.md").read_text()
    assert "| rl_residual_s* | 3 |" in md and "+0.0200" in md


def test_bad_folder_and_reference_are_usage_errors(tmp_path):
    with pytest.raises(SystemExit) as e:
        seed_report.main([str(tmp_path)])
    assert e.value.code == 2
    (tmp_path / "results.json").write_text(json.dumps(_records()))
    with pytest.raises(SystemExit) as e:
        seed_report.main([str(tmp_path), "--reference", "nobody"])
    assert e.value.code == 2
