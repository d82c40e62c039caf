"""The checkpoint selection rules of agents/select_checkpoint.py: the mean rule, the paired rule (the
benchmark's "no more time past the peak" test applied to the validation episodes) and the fallback."""

import numpy as np
import pytest

from agents.select_checkpoint import choose, main, past_peak_vs


def _records(values, first=100_000):
    return [{"scenario": f"random:{first + k}", "time_past_peak_frac": float(v)} for k, v in enumerate(values)]


def test_mean_rule_takes_the_best_utilisation_within_the_limit():
    scores = {1: (0.86, 0.009), 2: (0.90, 0.012), 3: (0.88, 0.010)}
    assert choose(scores, 0.010, 2.0) == (3, True)
    assert choose(scores, 0.012, 2.0) == (2, True)
    # none within: utilisation - 2 x past-peak (0.842, 0.876, 0.860)
    assert choose(scores, 0.005, 2.0) == (2, False)
    assert choose(scores, 0.005, 30.0) == (1, False)  # (0.59, 0.54, 0.58)


def test_paired_rule_qualifies_by_the_ci_not_the_mean():
    scores = {1: (0.86, 0.009), 2: (0.90, 0.012), 3: (0.88, 0.010)}
    paired = {1: {"ci_low": -0.002}, 2: {"ci_low": 0.0001}, 3: {"ci_low": -0.0005}}
    assert choose(scores, 0.0, 2.0, paired) == (3, True)  # 2's CI lies above zero; the limit plays no part
    paired[2]["ci_low"] = 0.0
    assert choose(scores, 0.0, 2.0, paired) == (2, True)
    assert choose(scores, 0.0, 2.0, {s: {"ci_low": 0.001} for s in scores}) == (2, False)


def test_past_peak_difference_is_paired_by_scenario():
    rng = np.random.default_rng(0)
    ref = rng.uniform(0.0, 0.03, 40)
    shift = 0.002
    recs = _records(ref + shift)[::-1]  # the order of the records does not matter, the scenario does
    d = past_peak_vs(recs, _records(ref))
    assert d["n_episodes"] == 40
    assert d["mean"] == pytest.approx(shift, abs=1e-15)
    assert d["ci_low"] == pytest.approx(shift, abs=1e-15) and d["ci_high"] == pytest.approx(shift, abs=1e-15)
    # a spread of differences around zero: a CI that contains zero
    noise = rng.normal(0.0, 0.004, 40)
    noise -= noise.mean()
    d = past_peak_vs(_records(ref + noise), _records(ref))
    assert d["mean"] == pytest.approx(0.0, abs=1e-15) and d["ci_low"] < 0.0 < d["ci_high"]
    with pytest.raises(ValueError, match="at least 2 scenarios"):
        past_peak_vs(_records([0.01]), _records([0.01]))


@pytest.mark.parametrize(("argv", "message"), [
    (["--rule", "paired", "--past-peak-limit", "0.01"], "--past-peak-limit applies to --rule mean"),
    (["--rule", "paired", "--n-scenarios", "1"], "--rule paired needs --n-scenarios >= 2"),
    (["--rule", "median"], "invalid choice: 'median'"),
])
def test_rule_options_are_checked(tmp_path, capsys, argv, message):
    with pytest.raises(SystemExit) as e:
        main([str(tmp_path), "--out", str(tmp_path / "x"), *argv])
    assert e.value.code == 2 and message in capsys.readouterr().err
