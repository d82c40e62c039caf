"""render() draws without warnings, from the first frame after reset on (also under Gymnasium's checker)."""

from __future__ import annotations

import subprocess
import sys
import warnings

import gymnasium as gym
import numpy as np
import pytest

import railgym


@pytest.mark.parametrize("steps", [0, 3])
def test_render_right_after_reset_and_after_steps_does_not_warn(steps):
    env = gym.make(railgym.ENV_ID, scenario="dry", render_mode="rgb_array")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        env.reset(seed=0)
        for _ in range(steps):
            env.step(np.array([0.3], dtype=np.float32))
        frame = env.render()
    assert frame.ndim == 3 and frame.shape[2] == 3 and frame.dtype == np.uint8
    # The adhesion-curve panel is drawn even before the first step: the frame is not blank.
    assert len(np.unique(frame.reshape(-1, 3), axis=0)) > 10
    env.close()


def test_gymnasium_render_check_does_not_warn():
    from gymnasium.utils.env_checker import check_env

    env = gym.make(railgym.ENV_ID, scenario="dry", render_mode="rgb_array").unwrapped  # a spec: all modes tried
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env)
    env.close()


def test_render_in_a_fresh_interpreter_with_warnings_as_errors():
    code = ("import gymnasium as gym, railgym; e = gym.make('railgym/ReAdhesion-v0', render_mode='rgb_array'); "
            "e.reset(seed=0); e.render()")
    proc = subprocess.run([sys.executable, "-W", "error", "-c", code], capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-2000:]
