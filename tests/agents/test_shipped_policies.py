"""The policies in the registry load, run an episode and describe how they were made."""

from __future__ import annotations

import json

import numpy as np
import pytest

from agents.registry import SHIPPED_POLICIES, env_kwargs_for, factory, make_controller, policy_files
from railgym.envs.readhesion import ReAdhesionEnv
from railgym.evaluation import run_episode

pytest.importorskip("stable_baselines3")


@pytest.mark.parametrize("name", sorted(SHIPPED_POLICIES))
def test_shipped_policy_loads_and_runs_an_episode(name):
    model, vn, meta_path = policy_files(SHIPPED_POLICIES[name])
    assert model.is_file() and vn.is_file() and meta_path.is_file()
    meta = json.loads(meta_path.read_text())
    assert meta["algo"] == "ppo" and meta["selection"]["scenarios"].startswith("random:100000")  # validation only
    assert meta["trained_with"]["reproduce"]
    env = ReAdhesionEnv(scenario="paper", max_creepage=None, **env_kwargs_for(name))
    assert "max_creepage" not in env_kwargs_for(name) and "scenario" not in env_kwargs_for(name)
    ep = run_episode(make_controller(name, env), env, seed=0, max_steps=300)
    torque = ep.trace["torque_cmd_nm"]
    assert torque.shape == (300,) and np.all(np.isfinite(torque))
    assert np.all(np.abs(torque) <= env.nameplate.torque_limit + 1e-9)
    # The benchmark's factory builds the same controller: the same actions on the same episode.
    env2 = ReAdhesionEnv(scenario="paper", max_creepage=None, **factory(name).env_kwargs)
    ep2 = run_episode(factory(name)(env2), env2, seed=0, max_steps=300)
    np.testing.assert_array_equal(ep2.trace["torque_cmd_nm"], torque)


def test_the_residual_policy_is_a_residual_on_the_pi_and_scratch_has_no_control_law():
    res = json.loads(policy_files(SHIPPED_POLICIES["rl_residual"])[2].read_text())
    scr = json.loads(policy_files(SHIPPED_POLICIES["rl_scratch"])[2].read_text())
    assert res["residual"]["base"] == "sensorless_pi" and len(res["trained_with"]["seeds_on_validation"]) == 5
    # the shielded one: a policy of the same recipe deployed with the climb shield it was not trained with
    shd = json.loads(policy_files(SHIPPED_POLICIES["rl_residual_shielded"])[2].read_text())
    assert shd["residual"]["climb_guard"] > 0 and "climb_guard" not in shd["trained_with"]["residual"]
    assert {k: v for k, v in shd["residual"].items() if k != "climb_guard"} == shd["trained_with"]["residual"]
    assert shd["env_kwargs"] == res["env_kwargs"] and len(shd["trained_with"]["seeds_on_validation"]) == 5
    shielded = make_controller("rl_residual_shielded", ReAdhesionEnv())
    assert shielded.comp.spec.climb_guard == shd["residual"]["climb_guard"]
    # from scratch: the policy drives the dither probe's torque level (no controller inside)
    import importlib

    from agents.dither_probe import DitherProbe
    from agents.registry import BASES, _spec

    spec = _spec(scr["residual"]["base"], bases=True)
    assert scr["residual"]["base"] in BASES and spec.module == "agents.dither_probe"
    assert issubclass(getattr(importlib.import_module(spec.module), spec.cls), DitherProbe)
    assert scr["residual"]["climb_range"] > 0 and "action" not in scr["env_kwargs"]


@pytest.mark.parametrize("name", sorted(SHIPPED_POLICIES))
def test_shipped_model_names_only_paths_inside_the_project(name):
    """The model's saved attributes name the run's log folder relative to the project, as its json does."""
    import zipfile

    model = policy_files(SHIPPED_POLICIES[name])[0]
    with zipfile.ZipFile(model) as z:
        tb = json.loads(z.read("data"))["tensorboard_log"]
    meta = json.loads(policy_files(SHIPPED_POLICIES[name])[2].read_text())
    assert not tb.startswith("/") and tb.startswith(meta["trained_with"]["run"])
