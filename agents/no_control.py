"""No re-adhesion control: the driver's demand is passed straight to the drive (the lower bound)."""

from __future__ import annotations

import numpy as np

from railgym.envs.core import BASE_OBS

DEMAND = BASE_OBS.index("demand")


class NoControl:
    """``action = demand`` (the torque command is the driver's notch as a fraction of the torque limit)."""

    name = "no_control"

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        obs = np.atleast_2d(np.asarray(obs, dtype=float))
        return obs[:, DEMAND:DEMAND + 1].astype(np.float32), state
