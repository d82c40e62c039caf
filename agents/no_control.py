"""No re-adhesion control: the driver's demand is passed straight to the drive (the lower bound)."""

from __future__ import annotations

import numpy as np

from agents._common import DEMAND, OMEGA, Scales, as_batch


class NoControl:
    """``action = demand x min(T_max, P_max / |omega_m|) / T_max``: the driver's notch, which is a fraction of
    the drive's available torque at the present (estimated) speed, as a torque command."""

    name = "no_control"
    batch_invariant = True  # rows computed elementwise: a batch gives each row's numbers bit for bit

    def __init__(self, scales: Scales | None = None):
        self.s = scales

    @classmethod
    def from_env(cls, env) -> NoControl:
        return cls(Scales.from_env(env))

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        o = np.atleast_2d(np.asarray(obs, dtype=float))
        demand = o[:, DEMAND]
        if self.s is not None:
            o = as_batch(o, self.s.obs_dim)
            demand = demand * self.s.available_fraction(o[:, OMEGA] * self.s.w_scale)
        return demand.reshape(-1, 1).astype(np.float32), state
