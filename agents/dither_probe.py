"""The drive's torque dither and adhesion-slope measurement, with no control law: a base for a
from-scratch policy.

A sensorless drive cannot see where the adhesion peak is unless it excites the contact: the sensorless PI
(:mod:`agents.sensorless_pi`) dithers the torque at 2 Hz and reads the adhesion slope ``d mu / d xi`` from
the speed and force responses. ``DitherProbe`` is that measurement alone. It holds a torque *level*
``u`` (a fraction of T_max, starting each episode at 0.025, the ``log_rate`` action design's start) that
it never changes by itself, adds the dither to it, and reports what the measurement sees. Everything a
controller would decide -- how fast to raise the torque, when to back off, how to recover from a slip --
is left to whoever drives its level, through :meth:`scale_integrator`:

    u <- clip(u * factor, u_min, cap - d)          (cap: the demand x the drive's torque/power limit)

With :mod:`agents.residual`'s ``climb_range`` the policy's action is the change of the log torque per step
(``factor = exp(climb_range a dt)``, a log-rate action design up to ``climb_range`` per second) and its
torque residual a multiplicative correction of the step's torque: the network's output is the torque
command, and no controller is inside.

:meth:`features` (the policy's extra observation, ``(n, 7)``, :data:`FEATURES`): the slope estimate over
the PI's nominal set-point 0.6 (clipped to [-5, 20]); whether the estimate's window is clean (a whole
dither period since the episode start or since the command last hit the demand cap); the change of
``ln u`` over that window (clipped to [-3, 3]: the slope estimate is that of a moving operating point when
it is large); the slip detector's flag; the mean excess torque ``J_eqv dw/dt`` over the last dither period
relative to the torque (clipped to [-2, 2]; a slow runaway past the peak); ``ln(u / cap)`` (clipped to
[-8, 0]: how far the level is below the demand); and the dither's amplitude relative to the level.

``DitherProbeMemory`` (registry base ``dither_probe_memory``) adds two features that remember what the
last 40 ms of observation forget (:data:`MEMORY_FEATURES`): ``exp(-t / tau)`` with ``t`` the time since
the slip flag last rose (0 before any slip; tau = 1 s), and ``ln(u / u_slip)``, the level against the
level at the last slip (0 before any, clipped to [-5, 2]): how far the torque has been cut since. The
slip flag fires at the onset of a slide only; after it a slow runaway on the falling side of the curve
reads, to the slope estimate and the drift, much like the flat top near the peak.
``DitherProbeExcess`` (``dither_probe_excess``) adds to those the excess torque ``J_eqv dw/dt`` of the last
two steps, less the slip detector's allowance, over the applied torque (:data:`EXCESS_FEATURES`, clipped
to [-2, 2]): the signal on which the sensorless PI's start ramp stops (the contact softening, at 8 % of the
torque), which rises before the slip flag's thresholds are reached. ``DitherProbeRecovery``
(``dither_probe_recovery``) adds to the memory features the signal the PI's slip recovery leaves its
braking mode on (:data:`RECOVERY_FEATURES`): since the slip flag last rose, how far the adhesion-force
estimate has risen from its least and how far it has fallen since the largest after that least (a wheel
brought back over the peak reads a rise, then a fall).

:meth:`DitherProbe.clear_of_peak` reports, per env, whether the measurement reads the operating point
clearly left of the peak, for a shield on the policy's climb (:mod:`agents.residual`'s ``climb_guard``).

The slip detector's allowance for torque steps is built from the torque the env *applied* (the
observation's previous action), not from the probe's own output, so the steps of the policy's torque
correction do not read as slips; its noise estimate is updated only on steps whose torque change is the
dither's.
"""

from __future__ import annotations

import numpy as np

from agents._common import PREV_ACTION, Scales, as_batch, batch_state, clip
from agents.sensorless_pi import NORMAL, DitherParams, SensorlessPI, _check
from railgym._validation import check_bool

FEATURES = ("slope_over_target", "window_clean", "level_change", "slipping", "drift_rel", "log_level_over_cap",
            "dither_rel")
MEMORY_FEATURES = FEATURES + ("slip_memory", "level_vs_slip")
EXCESS_FEATURES = MEMORY_FEATURES + ("excess_rel",)
RECOVERY_FEATURES = MEMORY_FEATURES + ("force_rise", "force_fall")


class DitherProbe:
    """Torque dither + adhesion-slope estimate around a torque level that only :meth:`scale_integrator`
    moves (see the module docstring). Predictor protocol over a batch of envs, ``state`` a dict of per-env
    arrays.

    :param scales: the env's nameplate data and observation scales (:meth:`from_env` reads them).
    :param dither: the slope measurement's :class:`agents.sensorless_pi.DitherParams` (or a dict).
    :param u_start: the level at each episode start (fraction of T_max), in (0, 1].
    :param u_min: the lowest level (fraction of T_max), in (0, u_start].
    """

    name = "dither_probe"
    batch_invariant = True  # rows computed elementwise: a batch gives each row's numbers bit for bit

    def __init__(self, scales: Scales, *, dither: DitherParams | dict | None = None, u_start: float = 0.025,
                 u_min: float = 0.005, memory_s: float = 0.0, excess: bool = False, recovery: bool = False):
        _check("DitherProbe", "u_start", u_start, 0.0, 1.0)
        _check("DitherProbe", "u_min", u_min, 0.0, float(u_start))
        _check("DitherProbe", "memory_s", memory_s, 0.0, 60.0, lo_open=False)  # [s]; 0: no memory features
        self.memory_s = float(memory_s)
        self.excess = check_bool("DitherProbe", "excess", excess)
        if self.excess and self.memory_s <= 0.0:
            raise ValueError("DitherProbe.excess needs the memory features (memory_s > 0)")
        self.recovery = check_bool("DitherProbe", "recovery", recovery)
        if self.recovery and (self.memory_s <= 0.0 or self.excess):
            raise ValueError("DitherProbe.recovery needs the memory features (memory_s > 0), without excess")
        self.s = scales
        # The PI's measurement and output stages, with the level in place of its integrator.
        self._m = SensorlessPI(scales, dither=dither, windup={"u_min": float(u_min)},
                               ramp={"u_start": float(u_start)})
        self.u_start, self.u_min = float(u_start), float(u_min)
        self.drift_floor_nm = self._m.recovery.drift_nm
        self._keys = tuple(self._init(1))  # the state's names (batch_state: no fresh state on most steps)

    @classmethod
    def from_env(cls, env, **kw) -> DitherProbe:
        return cls(Scales.from_env(env), **kw)

    def _init(self, n: int) -> dict[str, np.ndarray]:
        st = self._m._init(n)
        st["mode"][:] = NORMAL
        st["cap"] = np.ones(n)
        st["drift"] = np.zeros(n)
        st["slipping"] = np.zeros(n, dtype=bool)
        st["d"] = np.zeros(n)
        st["applied_prev"] = np.zeros(n)
        st["buf_lu"] = np.full((n, self._m.n_win), np.log(self.u_start))
        st["level_change"] = np.zeros(n)
        st["since_slip"] = np.full(n, np.inf)  # [s] since the slip flag last rose
        st["u_slip"] = np.zeros(n)  # the level at the last slip (0: none yet)
        st["excess"] = np.zeros(n)  # the two-step excess torque over the torque
        st["f_min"] = np.zeros(n)  # the force estimate's least since the slip flag last rose [N]
        st["f_best"] = np.zeros(n)  # its largest since that least [N]
        return st

    def features(self, state) -> np.ndarray:
        """The measurement's signals, ``(n, 7)`` (:data:`FEATURES`; with ``memory_s`` > 0 ``(n, 9)``,
        :data:`MEMORY_FEATURES`; with ``excess`` too ``(n, 10)``, :data:`EXCESS_FEATURES`; with ``recovery``
        instead ``(n, 11)``, :data:`RECOVERY_FEATURES`; see the module docstring)."""
        s0 = self._m.slope.target
        u = np.maximum(state["u_i"], 1e-9)
        level = np.log(u / np.maximum(state["cap"], 1e-9))
        cols = [clip(state["slope"] / s0, -5.0, 20.0), state["clean"] >= self._m.n_win,
                clip(state["level_change"], -3.0, 3.0), state["slipping"], clip(state["drift"], -2.0, 2.0),
                clip(level, -8.0, 0.0), state["d"] / u]
        if self.memory_s > 0.0:
            seen = state["u_slip"] > 0.0
            cols += [np.exp(-state["since_slip"] / self.memory_s),
                     np.where(seen, clip(np.log(u / np.where(seen, state["u_slip"], 1.0)), -5.0, 2.0), 0.0)]
        if self.excess:
            cols.append(state["excess"])
        if self.recovery:
            seen = (state["u_slip"] > 0.0) & (state["f_best"] > 0.0)
            best = np.where(seen, state["f_best"], 1.0)
            cols += [np.where(seen, clip(1.0 - state["f_min"] / best, 0.0, 1.0), 0.0),
                     np.where(seen, clip(1.0 - np.maximum(state["f_prev"], 0.0) / best, 0.0, 1.0), 0.0)]
        return np.stack(cols, axis=1).astype(np.float32)

    def clear_of_peak(self, state, guard: float) -> np.ndarray:
        """Per env: the operating point reads clearly left of the adhesion peak -- the slope estimate
        exceeds ``guard`` x the nominal set-point ``s*_0`` and the slip flag is down -- or the estimate has
        no whole dither period yet (at the episode start, where the level sits below the very-low-rail
        peak). A policy's climb of the level is shielded elsewhere (:mod:`agents.residual`'s
        ``climb_guard``); backing off never is."""
        early = state["clean"] < self._m.n_win
        return early | ((state["slope"] > float(guard) * self._m.slope.target) & ~state["slipping"])

    def scale_integrator(self, state, factor) -> None:
        """Multiply the torque level ``state["u_i"]`` by ``factor`` (per env), in place; the limits apply at
        the next step."""
        state["u_i"] = state["u_i"] * np.asarray(factor, dtype=np.float64)

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        """Actions ``(n, 1)`` (float32): the level plus the dither, below the demand; and the new state."""
        m, s = self._m, self.s
        o = as_batch(obs, s.obs_dim)
        st, reset = batch_state(state, o.shape[0], episode_start, self._init, self._keys)
        k, mode = st["k"], st["mode"]
        # The allowance for the torque step the env applied over the last step (whoever made it), as the
        # PI's for its own output steps; the dither's allowance from the last step's amplitude.
        applied = o[:, PREV_ACTION].astype(np.float64)
        applied_prev = np.where(reset, applied, st["applied_prev"])
        st["allow"] = m.detector.next_allow(st["allow"], applied, applied_prev,
                                            m.recovery.allow_dither * st["d"] * s.t_max)
        x, clean = m._measure(o, st, reset, mode)
        excess = st["excess"]
        if self.excess:  # the PI's start-ramp signal: the two-step excess torque J dw/dt over the applied
            # torque (floored at the ramp's stop_nm), before the slip detector's thresholds
            _, ex2 = m.detector.excess(x.a, st["a_prev"], st["allow"])
            excess = np.where(reset, 0.0, clip(ex2 / np.maximum(np.abs(x.applied), m.ramp.stop_nm), -2.0, 2.0))
        level = clip(st["u_i"], self.u_min, np.maximum(x.cap, self.u_min))  # the dither follows the level
        u, u_i, clean, d = m._output(x, st, level, mode, clean, k)
        drift_nm = m._drift_nm(st)
        drift = np.where(x.full, drift_nm / np.maximum(np.abs(x.applied), self.drift_floor_nm), 0.0)
        slot = k % m.n_win
        rows = np.arange(u_i.size)
        lu = np.log(u_i)
        level_change = lu - st["buf_lu"][rows, slot]  # over the last dither period
        st["buf_lu"][rows, slot] = lu
        step_nm = np.abs(applied - applied_prev) * s.t_max
        dither_step = 0.2 * st["d"] * s.t_max + 2.0  # the largest step of the dither (2 pi / n_win of it) + slack
        steady = ~x.slipping & ~reset & (step_nm <= dither_step)
        noise = m.detector.next_noise(st["noise"], x.a, st["a_prev"], steady)
        rose = x.slipping & ~st["slipping"]
        if self.recovery:  # the force's least since the slip and its largest since that least
            f = np.maximum(x.f, 0.0)
            lower = rose | (f < st["f_min"])
            st.update(f_min=np.where(lower, f, st["f_min"]),
                      f_best=np.where(lower, f, np.maximum(st["f_best"], f)))
        st.update(k=k + 1, u_i=u_i, u_prev=u, w_prev=x.w, f_prev=x.f, a_prev=x.a, t_load_prev=x.t_load,
                  clean=clean, dither=x.dither, slope=x.slope, noise=noise, cap=np.maximum(x.cap, 1e-9),
                  drift=drift, slipping=x.slipping, d=d, applied_prev=applied, level_change=level_change,
                  since_slip=np.where(rose, 0.0, st["since_slip"] + s.dt), u_slip=np.where(rose, u_i, st["u_slip"]),
                  excess=excess)
        return u.astype(np.float32)[:, None], st


class DitherProbeMemory(DitherProbe):
    """:class:`DitherProbe` with the memory features (:data:`MEMORY_FEATURES`, ``memory_s`` = 1 s): the
    registry base ``dither_probe_memory``."""

    name = "dither_probe_memory"

    def __init__(self, scales: Scales, *, memory_s: float = 1.0, **kw):
        super().__init__(scales, memory_s=memory_s, **kw)


class DitherProbeRecovery(DitherProbeMemory):
    """:class:`DitherProbeMemory` with the recovery features (:data:`RECOVERY_FEATURES`), measurements of the
    signal on which the sensorless PI's slip recovery leaves its braking mode: since the slip flag last
    rose, the adhesion-force estimate's least ``F_min`` and its largest since that least ``F_best``;
    ``force_rise = 1 - F_min / F_best``, how far the force has come back up from its least, and
    ``force_fall = 1 - F / F_best``, how far it has fallen since (both in [0, 1]; 0 before any slip). A wheel
    that slid past the peak and is brought back over it reads a rise (back up the falling side of the
    curve) and then a fall (down its stable side). The registry base ``dither_probe_recovery``."""

    name = "dither_probe_recovery"

    def __init__(self, scales: Scales, **kw):
        super().__init__(scales, recovery=True, **kw)


class DitherProbeExcess(DitherProbeMemory):
    """:class:`DitherProbeMemory` with the excess-torque feature (:data:`EXCESS_FEATURES`): ``J dw/dt`` over
    the last two steps, less the slip detector's allowance, relative to the applied torque (clipped to
    [-2, 2]): the signal the sensorless PI's start ramp stops on (the contact softening, at 8 % of the
    torque), below the slip flag's thresholds. The registry base ``dither_probe_excess``."""

    name = "dither_probe_excess"

    def __init__(self, scales: Scales, **kw):
        super().__init__(scales, excess=True, **kw)
