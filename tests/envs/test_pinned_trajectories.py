"""Refactorings of the compiled step change no number: trajectories pinned by tests/data/make_pinned.py.

The reference file was written by that script; every array must come out identical (bit for bit): the
single env (EKF, UKF with history and the optional observation entries, the oracle with the true flux),
the vector env with autoreset, the Simulator's torque drive and the low-speed experiment's closed loop.
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

DATA = Path(__file__).resolve().parents[1] / "data"
_spec = importlib.util.spec_from_file_location("make_pinned", DATA / "make_pinned.py")
make_pinned = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(make_pinned)

REF = np.load(DATA / "pinned_trajectories.npz")
RUNS = {
    "env_ekf_dry_to_very_low": lambda: make_pinned.single_env_run("env_ekf_dry_to_very_low",
                                                                  scenario="dry_to_very_low", discretisation="rk4"),
    "env_ekf_random5": lambda: make_pinned.single_env_run("env_ekf_random5", scenario="random:5",
                                                          discretisation="rk4"),
    "env_ukf_paper_hist": lambda: make_pinned.single_env_run(
        "env_ukf_paper_hist", steps=120, scenario="random:9", preset="paper", estimator="ukf", history=3,
        ground_speed_sensor=True, privileged=True, discretisation="rk4"),
    "env_oracle_true_flux": lambda: make_pinned.single_env_run(
        "env_oracle_true_flux", steps=120, scenario="leaves", estimator="oracle", flux_source="true",
        max_creepage=None, discretisation="rk4"),
    "env_ekf_adaptive_dry_to_very_low": lambda: make_pinned.single_env_run("env_ekf_adaptive_dry_to_very_low",
                                                                           scenario="dry_to_very_low"),
    "vec3": lambda: make_pinned.vector_env_run("vec3"),
    "simulator": lambda: make_pinned.simulator_run("simulator"),
    "low_speed": lambda: make_pinned.low_speed_run("low_speed"),
}


@pytest.mark.parametrize("run", sorted(RUNS))
def test_trajectory_is_unchanged(run):
    got = RUNS[run]()
    expected = {k: REF[k] for k in REF.files if k.startswith(run + "/")}
    assert set(got) == set(expected)
    for key, ref in expected.items():
        value = got[key]
        if key.endswith("/info_keys"):  # info keys added since the reference must not change the old ones
            assert set(ref.tolist()) <= set(value.tolist()), key
            continue
        if key.endswith("/info") and key + "_keys" in expected:
            names = got[key + "_keys"].tolist()
            value = value[:, [names.index(n) for n in expected[key + "_keys"].tolist()]]
        np.testing.assert_array_equal(value, ref, err_msg=key)
