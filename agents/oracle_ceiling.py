"""Privileged ceiling: a creep PI on the *true* creepage with its target at a fraction of the *true* peak
creepage. No real drive knows either; the controller exists to show how much traction the rail allows,
so that the benchmark reports every other controller's headroom to it.

Needs ``privileged=True`` (the observation then ends with the true creepage, the true creepage at the
adhesion peak and the true vehicle speed / 30 m/s, named ``privileged_*`` in ``env.obs_names``).

Law (per env, every control period ``dt``): the log-domain PI of :mod:`agents.creep_pi` on the relative
creep error ``e = clip((xi* - xi) / xi*, -err_clip, 1)`` with ``xi* = fraction x xi_peak``::

    ln u_I <- clip(ln u_I + K_i e dt, ln u_min, ln cap),      u = min(cap, u_I exp(K_p e))

``cap`` is the demand as a fraction of the drive's available torque ``min(T_max, P_max / |omega|)``.
The gains are those of the creep PI (``K_i`` 6 /s, ``K_p`` 0.6, clip 5): with the true creepage there is
no sensor noise to filter, and the log-domain integrator absorbs the 70-fold spread of the plant gain
between dry and very-low rail. ``fraction`` sets the trade between utilisation and time past the peak;
0.9 gives the most utilisation with at most 2 % of the time past the peak on the validation and named
scenarios (paper, dry_to_very_low, leaves, oil, random:100000-100011: 0.8 -> 0.962 / 0.9 %,
0.9 -> 0.965 / 1.2 %; the worst episode, dry_to_very_low, 4.9 %).
"""

from __future__ import annotations

import numpy as np

from agents._common import DEMAND, OMEGA, Scales, as_batch, batch_state


class OracleCeiling:
    """Creep PI on the privileged true creepage, target ``fraction`` x the true peak creepage."""

    name = "oracle_ceiling"
    batch_invariant = True  # rows computed elementwise: a batch gives each row's numbers bit for bit
    env_kwargs = {"privileged": True}
    information = "privileged"

    def __init__(self, scales: Scales, obs_names, *, fraction: float = 0.9, kp: float = 0.6, ki: float = 6.0,
                 err_clip: float = 5.0, u_min: float = 0.01, u_start: float = 0.02):
        names = tuple(obs_names)[:scales.obs_dim]
        if "privileged_creepage" not in names or "privileged_peak_creepage" not in names:
            raise ValueError("OracleCeiling needs the privileged observation: make the env with privileged=True")
        if not 0.0 < fraction <= 1.5:
            raise ValueError(f"OracleCeiling: fraction must be in (0, 1.5], got {fraction!r}")
        self.s = scales
        self.i_xi = names.index("privileged_creepage")
        self.i_peak = names.index("privileged_peak_creepage")
        self.fraction, self.kp, self.ki = float(fraction), float(kp), float(ki)
        self.err_clip, self.u_min, self.u_start = float(err_clip), float(u_min), float(u_start)

    @classmethod
    def from_env(cls, env, **kw) -> OracleCeiling:
        return cls(Scales.from_env(env), env.unwrapped.obs_names, **kw)

    def _init(self, n: int) -> dict[str, np.ndarray]:
        return {"ln_u": np.full(n, np.log(self.u_start))}

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        s = self.s
        o = as_batch(obs, s.obs_dim)
        st, _ = batch_state(state, o.shape[0], episode_start, self._init)
        target = np.maximum(self.fraction * o[:, self.i_peak], 1e-4)
        err = np.clip((target - o[:, self.i_xi]) / target, -self.err_clip, 1.0)
        w = o[:, OMEGA] * s.w_scale
        cap = np.clip(o[:, DEMAND], 0.0, 1.0) * s.available_fraction(w)
        ln_cap = np.log(np.maximum(cap, 1e-6))
        ln_u = np.clip(st["ln_u"] + self.ki * err * s.dt, np.log(self.u_min), np.maximum(ln_cap, np.log(self.u_min)))
        u = np.clip(np.minimum(np.exp(ln_u + self.kp * err), cap), 0.0, 1.0)
        st["ln_u"] = ln_u
        return u.astype(np.float32)[:, None], st
