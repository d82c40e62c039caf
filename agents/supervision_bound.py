"""How far a supervisor of the sensorless PI can go: the PI's set-point and integrator driven from the
privileged truth, through the actions a residual policy has.

A diagnostic, not a deployable controller (it needs ``privileged=True``). The residual recipe's policy acts
on the sensorless PI through its slope set-point ``s*`` (within ``s*_0 2^(+-target_range)``) and, with
``climb_range`` > 0, through a factor ``exp(climb a dt)`` on its integrated torque (:mod:`agents.residual`).
This controller drives the same two levers with perfect knowledge of where the wheel is on its curve,
``r = xi / xi_peak`` from the privileged observation, each control period before the PI's step:

* **Set-point:** ``s* <- s* exp(k_s (r - r_target) dt)``, kept within ``s*_0 2^(+-target_range)``: a
  smaller slope set-point (closer to the peak) while the wheel is left of ``r_target``, a larger one
  beyond it.
* **Integrator:** ``u_I <- u_I exp(climb_range clip((r_target - r) / r_target, -1, 1) dt)`` where the PI's
  slope loop runs: a climb towards newly available adhesion at up to ``climb_range`` per second, and a
  retreat at up to the same rate once the wheel is past ``r_target`` (the full rate at twice it).

A sensorless policy acting through those levers knows less than this controller. Its figures show what the
levers allow with perfect information about the curve, for this supervision law: the set-point lever
alone (the shipped ``residual`` recipe's; ``climb_range=0``) gains nothing over the PI even with the truth,
and the integrator lever gains 0.03-0.04 of utilisation. The figures are in the documentation's training
guide ("How far supervising the PI can go"). Defaults: ``r_target`` 0.5 and ``climb_range`` 5 /s, the most
utilisation measured at about the PI's time past the peak on validation scenarios. With ``k_s = 0`` and
``climb_range = 0`` it is the sensorless PI, step for step.
"""

from __future__ import annotations

import numpy as np

from agents._common import Scales, as_batch
from agents.sensorless_pi import SensorlessPI


class PISupervisionBound:
    """The sensorless PI supervised from the privileged truth (see the module docstring)."""

    name = "pi_supervision_bound"
    batch_invariant = True  # rows computed elementwise: a batch gives each row's numbers bit for bit
    env_kwargs = {"privileged": True}
    information = "privileged"

    def __init__(self, base: SensorlessPI, scales: Scales, obs_names, *, r_target: float = 0.5,
                 k_s: float = 3.0, target_range: float = 0.5, climb_range: float = 5.0):
        names = tuple(obs_names)[:scales.obs_dim]
        if "privileged_creepage" not in names or "privileged_peak_creepage" not in names:
            raise ValueError("PISupervisionBound needs the privileged observation: make the env with privileged=True")
        for name, value, lo, hi in (("r_target", r_target, 0.05, 1.5), ("k_s", k_s, 0.0, 100.0),
                                    ("target_range", target_range, 0.0, 3.0), ("climb_range", climb_range, 0.0, 20.0)):
            if not lo <= value <= hi:
                raise ValueError(f"PISupervisionBound: {name} must be in [{lo}, {hi}], got {value!r}")
        self.base, self.s = base, scales
        self.i_xi = names.index("privileged_creepage")
        self.i_peak = names.index("privileged_peak_creepage")
        s0 = base.slope_target
        self.lo, self.hi = s0 * 2.0 ** -float(target_range), s0 * 2.0 ** float(target_range)
        self.r_target, self.k_s, self.climb_range = float(r_target), float(k_s), float(climb_range)

    @classmethod
    def from_env(cls, env, **kw) -> PISupervisionBound:
        return cls(SensorlessPI.from_env(env), Scales.from_env(env), env.unwrapped.obs_names, **kw)

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        o = as_batch(obs, self.s.obs_dim)
        if state is not None and np.shape(state.get("target", ()))[:1] == (o.shape[0],):
            r = o[:, self.i_xi] / np.maximum(o[:, self.i_peak], 1e-6)
            dt = self.s.dt
            state = dict(state)  # the caller's arrays stay as they are
            if self.k_s > 0.0:
                state["target"] = np.clip(state["target"] * np.exp(self.k_s * (r - self.r_target) * dt),
                                          self.lo, self.hi)
            if self.climb_range > 0.0:
                rate = self.climb_range * np.clip((self.r_target - r) / self.r_target, -1.0, 1.0)
                self.base.scale_integrator(state, np.exp(rate * dt))
        return self.base.predict(o, state, episode_start, deterministic)
