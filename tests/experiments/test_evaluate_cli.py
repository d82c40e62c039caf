"""Every bad evaluate.py argument is a usage error (exit status 2) naming the option, found before any
episode runs."""

from __future__ import annotations

import json

import pytest

from agents import evaluate_cli
from railgym.experiments import benchmark


@pytest.fixture
def no_episodes(monkeypatch):
    """Fail the test if an episode would start."""
    def boom(*a, **k):
        raise AssertionError("an episode started before the arguments were checked")

    monkeypatch.setattr(benchmark, "run", boom)


def _usage_error(capsys, argv, option):
    with pytest.raises(SystemExit) as exc:
        evaluate_cli.main(argv)
    err = capsys.readouterr().err
    assert exc.value.code == 2, err
    assert option in err, err
    return err


@pytest.mark.parametrize(("argv", "option"), [
    (["--seeds", "-1"], "--seeds"),
    (["--seeds", "x"], "--seeds"),
    (["--episodes", "0"], "--episodes"),
    (["--jobs", "0"], "--jobs"),
    (["--controllers", "nope"], "--controllers"),
    (["--scenarios", "nope"], "--scenarios"),
    (["--scenarios", "random:x"], "--scenarios"),
    (["--scenarios", "missing.yaml"], "--scenarios"),
    (["--backend", "mpi"], "--backend"),
    (["--ray-address", "auto"], "--ray-address"),
    (["--policy", "no/such/policy"], "--policy"),
    (["--label", "x"], "--label"),
    (["--algo", "ppo"], "--algo"),
    (["--controller-module", "no_such_mod:C"], "--controller-module"),
    (["--controller-module", "nocolon"], "--controller-module"),
    (["--controller-module", "json:JSONDecoder"], "--controller-module"),  # no predict method
    (["--reference", "nope"], "--reference"),
    (["--figure-scenario", "oil", "--scenarios", "paper"], "--figure-scenario"),
])
def test_bad_arguments_are_usage_errors(capsys, no_episodes, argv, option):
    _usage_error(capsys, argv + ["--no-progress"], option)


def test_out_that_is_a_file_and_an_earlier_run(capsys, no_episodes, tmp_path):
    f = tmp_path / "file"
    f.write_text("x")
    assert str(f) in _usage_error(capsys, ["--out", str(f)], "--out")
    d = tmp_path / "run"
    d.mkdir()
    (d / "results.json").write_text("[]")
    _usage_error(capsys, ["--out", str(d), "--scenarios", "paper"], "--overwrite")


def test_policy_errors_name_the_file(capsys, no_episodes, tmp_path):
    (tmp_path / "p.zip").write_bytes(b"not a zip")
    err = _usage_error(capsys, ["--policy", str(tmp_path / "p.zip")], "--algo")  # no json: the algo is needed
    (tmp_path / "p.json").write_text("{broken")
    err = _usage_error(capsys, ["--policy", str(tmp_path / "p.zip")], "--policy")
    assert "p.json" in err
    (tmp_path / "p.json").write_text(json.dumps({"algo": "ppo"}))
    err = _usage_error(capsys, ["--policy", str(tmp_path / "p.zip"), "--controllers", "no_control"], "--policy")
    assert "cannot run" in err  # a corrupt model is found before the episodes


def test_random_is_a_validation_scenario_drawn_from_the_seed():
    pairs = benchmark.resolve_scenarios(["random"], [0, 1, 0])
    names = [s.name for s, _ in pairs]
    assert names[0] == names[2] != names[1]
    assert all(benchmark.scenario_group(n) == "validation" for n in names)


def test_a_plain_sb3_model_without_json_runs_with_algo_and_label(tmp_path):
    pytest.importorskip("stable_baselines3")
    import torch
    from stable_baselines3 import PPO

    from railgym.envs.readhesion import ReAdhesionEnv

    torch.set_num_threads(1)
    env = ReAdhesionEnv(**benchmark.BASE_ENV)
    PPO("MlpPolicy", env, seed=0, device="cpu").save(tmp_path / "model.zip")  # untrained: the plumbing is tested
    scen = {"name": "short", "duration": 2.0, "initial_speed": 10.0,
            "rail": {"axis": "time", "segments": [{"start": 0, "condition": "wet"}]}}
    (tmp_path / "short.json").write_text(json.dumps(scen))
    out = tmp_path / "bench"
    rc = evaluate_cli.main(["--policy", str(tmp_path / "model.zip"), "--algo", "ppo", "--label", "mine",
                            "--controllers", "no_control", "--scenarios", str(tmp_path / "short.json"),
                            "--backend", "serial", "--no-progress", "--out", str(out)])
    assert rc == 0
    recs = json.loads((out / "results.json").read_text())
    assert sorted(r["controller"] for r in recs) == ["mine", "no_control"]
    assert json.loads((out / "summary.json").read_text())["information"]["mine"] == "sensorless"
