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


def test_info_after_an_autoreset_is_the_final_steps():
    """core.info_batch() right after a step in which axles ended (and were reset) still gives those axles'
    final-step info, with its rail condition named from the episode it belongs to (new episodes may have
    fewer rail segments)."""
    n = 3
    venv = RailVecEnv(n, scenario="random", max_creepage=0.02)
    venv.seed(5)
    venv.reset()
    singles = [ReAdhesionEnv(scenario="random", max_creepage=0.02) for _ in range(n)]
    for i, e in enumerate(singles):
        e.reset(seed=5 + i)
    rng = np.random.default_rng(0)
    ended = 0
    for _ in range(400):
        a = rng.uniform(0.3, 1.0, (n, 1)).astype(np.float32)
        venv.step(a)
        batch = venv.core.info_batch()
        for i, e in enumerate(singles):
            _, _, te, tr, info = e.step(a[i])
            assert batch["condition"][i] == info["condition"]
            assert batch["adhesion_force_mean_n"][i] == info["adhesion_force_mean_n"]
            if te or tr:
                ended += 1
                e.reset()
    assert ended >= 1
