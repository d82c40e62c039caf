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
    end, and the currents measured there with noise of the paper's R (seeded).

    The plant is run in 1 s pieces so that its work integral gives the time-averaged true load torque of
    each second (``t_l_avg_per_s``): the logged ``t_l`` is the value at the sample's end, and the contact
    torque ripples within each sample (the voltage is held, the current and torque are not)."""
    pre = paper_preset
    sim = Simulator(pre.plant, pre.schedule, supply=pre.supply)
    parts, f_avg = [], []
    for _ in range(35):
        w0 = sim.work[0]
        parts.append(sim.run_supply(1.0))
        f_avg.append(sim.work[0] - w0)  # integral of F_a over the second [N s] = its mean [N]
    tr = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
    u = np.c_[tr["u_sa"], tr["u_sb"]]
    x_true = np.c_[tr["i_sa"], tr["i_sb"], tr["psi_ra"], tr["psi_rb"], tr["omega_m"], tr["t_l"]]
    z = CurrentSensor().measure(x_true[:, :2], np.random.default_rng(NOISE_SEED))
    t_l_avg = pre.plant.drivetrain.load_torque(np.array(f_avg))
    return {"t": tr["t"], "u": u, "x": x_true, "z": z, "f_a": tr["f_a"], "mu_0": tr["mu_0"],
            "t_l_avg_per_s": t_l_avg}
