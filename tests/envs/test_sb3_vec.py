"""The SB3 VecEnv adapter: same numbers as single envs, same-step autoreset with terminal observations."""

import numpy as np

from railgym.envs.readhesion import ReAdhesionEnv
from railgym.envs.sb3_vec import RailVecEnv


def test_sb3_vec_matches_single_envs_and_autoresets():
    n, steps = 2, 120
    venv = RailVecEnv(n, scenario="random", max_creepage=0.05)
    venv.seed(21)
    vobs = venv.reset()
    singles = [ReAdhesionEnv(scenario="random", max_creepage=0.05) for _ in range(n)]
    sobs = np.array([e.reset(seed=21 + i)[0] for i, e in enumerate(singles)])
    np.testing.assert_array_equal(vobs, sobs)
    rng = np.random.default_rng(3)
    n_done = 0
    for _ in range(steps):
        a = rng.uniform(0.0, 1.0, (n, 1)).astype(np.float32)
        vobs, vr, vdone, vinfo = venv.step(a)
        for i, e in enumerate(singles):
            o, r, te, tr, _ = e.step(a[i])
            assert vr[i] == np.float32(r) and vdone[i] == (te or tr)
            if te or tr:
                n_done += 1
                np.testing.assert_array_equal(vinfo[i]["terminal_observation"], o)
                assert vinfo[i]["TimeLimit.truncated"] == tr
                o, _ = e.reset()
            np.testing.assert_array_equal(vobs[i], o)
    assert n_done > 0
