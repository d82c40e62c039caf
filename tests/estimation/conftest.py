"""Shared fixtures: the paper preset's 35 s supply run with seeded current-sensor noise."""

from __future__ import annotations

import numpy as np
import pytest

from railgym.estimation import CurrentSensor
from railgym.physics.simulation import Simulator
from railgym.presets import get_preset

NOISE_SEED = 20240611


@pytest.fixture(scope="session")
def paper_preset():
    return get_preset("paper")


@pytest.fixture(scope="session")
def paper_run(paper_preset):
    """Experiment A's inputs: the voltage held over each 1 ms sample, the true states at each sample's
    end, and the currents measured there with noise of the paper's R (seeded)."""
    pre = paper_preset
    tr = Simulator(pre.plant, pre.schedule, supply=pre.supply).run_supply(35.0)
    u = np.c_[tr["u_sa"], tr["u_sb"]]
    x_true = np.c_[tr["i_sa"], tr["i_sb"], tr["psi_ra"], tr["psi_rb"], tr["omega_m"], tr["t_l"]]
    z = CurrentSensor().measure(x_true[:, :2], np.random.default_rng(NOISE_SEED))
    return {"t": tr["t"], "u": u, "x": x_true, "z": z, "f_a": tr["f_a"], "mu_0": tr["mu_0"]}
