"""Residual RL on top of a classic re-adhesion controller.

The action of ``railgym/ReAdhesion-v0`` spans the drive's whole torque range (+-3.6 kN m on
``traction``), while on very-low rail the usable torque is about 150 N m (4 % of it): a Gaussian policy
explores by slipping the wheel. A residual policy instead corrects a base controller multiplicatively,

    a = clip(a_base (1 + scale * a_res), -1, 1),      a_res in [-1, 1],

so its correction scales with the operating point on every rail, and an untrained policy (a_res = 0) is
the base controller. The policy observes the env's observation and the base controller's action. A
``scale`` above 1 (up to 2) lets the correction reverse the torque, down to ``-(scale - 1) a_base``: a
braking torque, as the sensorless PI's slip recovery applies. ``brake_scale`` gives the negative
correction a scale of its own (the positive one keeps ``scale``): at 1.3, ``a_res = -1`` applies
``-0.3 a_base``, the PI's braking cut, while a positive correction stays within ``scale``.

A base controller with integral action on its own set-point (the sensorless PI regulates the adhesion
slope to ``s*``) integrates any constant torque correction away: in steady state the residual can only
act on transients. ``target_range`` > 0 gives the policy a second action that *supervises the set-point*:

    s* = s*_0 2^(target_range * a_target),            a_target in [-1, 1],

applied from the base's next step on (the base keeps it in its per-env state, ``state["target"]``, reset
to ``s*_0`` at each episode start), so the policy can choose how close to the adhesion peak the PI
operates. ``climb_range`` > 0 adds an action that *drives the base's integrator*: each step the PI's
integrated torque (in its slope loop only) is multiplied by

    exp(climb_range * a_climb * dt),                  a_climb in [-1, 1],

so the policy can climb to newly available adhesion faster than the PI's own integral action (0.1-1.25
/s in the log domain), or back off sooner; unlike the torque residual, the change persists.
``climb_guard`` > 0 *shields* that climb: a positive ``a_climb`` acts only where the base reports the
operating point clearly left of the peak (the sensorless PI: in its slope loop with a slope estimate above
``climb_guard`` x its nominal set-point ``s*_0``, :meth:`~agents.sensorless_pi.SensorlessPI.clear_of_peak`;
the dither probe: its slope estimate above the same and no slip flag, or no whole dither period yet,
:meth:`~agents.dither_probe.DitherProbe.clear_of_peak`); elsewhere it is set to zero (backing off is never
blocked). The climb towards newly available adhesion, where the slope reads several times ``s*_0``, stays
the policy's; pushing the integrator up near the peak, where the slope estimate (a 0.5 s window) lags the
wheel, does not. ``guard_torque`` (with ``climb_guard`` > 0) extends the shield to the torque correction:
there a positive correction is set to zero too. The shield never raises or lowers the torque by itself: on
the dither probe a rule that always climbs, shielded, runs past the peak about as often as no control
does (``python -m agents.probe_rules --climb-guard 0.5``).
``start_spread`` > 0 (training only: ``ResidualVecEnv`` applies it, the evaluation policy and the
Gymnasium wrappers do not) gives *exploring starts*: at each episode start the base's level is multiplied
by ``exp(U(0, start_spread))``, drawn from the wrapper's seeded generator, so that a policy that drives
the level sees, from its first rollouts on, operating points up to the adhesion peak and past it, not only
the start torque (meant for the dither probe; the sensorless PI starts each episode on its ramp, where its
integrator takes no factor). ``decision_period`` K > 1 makes the policy decide every K env steps: its
action is held (the climb applied, the correction multiplied) for K steps and the K rewards are summed,
so that a decision's effect on the return is K times a step's and the horizon in decisions K times
shorter (discount per decision: the step's to the power K). ``ResidualVecEnv`` reports an episode that
ends inside the period at the next decision (its terminal observation, its info, the rewards of its own
steps; the new episode's first steps run on the base alone); ``ResidualPolicy`` holds each env's decision
for K steps from its episode's first step on, as in training; ``ResidualWrapper`` holds it for K steps or
until the episode ends (the vector wrapper steps every env step and refuses K > 1).
``features=True`` appends the base's internal signals (:meth:`base_features`, e.g. its slope estimate and
mode) to the policy's observation. ``ResidualVecEnv`` wraps an SB3 ``VecEnv`` for training (train.py's
``residual`` hyperparameter); ``ResidualPolicy`` is the same composition behind the predictor protocol for
evaluation. ``ResidualWrapper`` (a ``gymnasium.Wrapper``) and ``ResidualVectorWrapper`` (a
``gymnasium.vector.VectorWrapper``, next-step autoreset) give the same task to any Gymnasium learner
(CleanRL, TorchRL, RLlib):

    env = ResidualWrapper(gym.make("railgym/ReAdhesion-v0", scenario="random"),
                          {"base": "sensorless_pi", "scale": 0.25, "target_range": 0.5, "features": True})

The applied action and the base's action of each step are in ``info["applied_action"]`` and
``info["base_action"]``.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorWrapper
from stable_baselines3.common.vec_env import VecEnvWrapper

from agents._common import clip

RESIDUAL_KEYS = ("base", "scale", "brake_scale", "target_range", "features", "climb_range", "start_spread",
                 "climb_guard", "guard_torque", "decision_period")


@dataclass(frozen=True)
class ResidualSpec:
    """How the policy's action composes with the base controller (train.py's ``residual`` hyperparameter
    and policy.json's ``residual`` entry)."""

    base: str
    scale: float = 0.5
    target_range: float = 0.0  # log2 range of the set-point supervision (0: torque residual only)
    features: bool = False  # append the base's internal signals to the policy's observation
    climb_range: float = 0.0  # [1/s] largest rate of the integrator action (0: none)
    start_spread: float = 0.0  # training only: exploring starts, the base's level x exp(U(0, start_spread))
    climb_guard: float = 0.0  # a positive climb only where the slope estimate > climb_guard x s*_0 (0: off)
    guard_torque: bool = False  # the shield also holds a positive torque correction to zero there
    decision_period: int = 1  # env steps per policy decision: the policy's action is held that many steps
    brake_scale: float | None = None  # the correction's scale for a_res < 0 (None: ``scale``)

    def __post_init__(self) -> None:
        if not 0.0 < float(self.scale) <= 2.0:
            raise ValueError(f"residual scale must be in (0, 2] (above 1 the correction can reverse the torque), "
                             f"got {self.scale}")
        if self.brake_scale is not None:
            b = self.brake_scale
            if isinstance(b, bool) or not isinstance(b, (int, float, np.integer, np.floating)) or not 0.0 < b <= 2.0:
                raise ValueError(f"residual brake_scale must be in (0, 2] (the correction's scale below zero; "
                                 f"above 1 a negative correction reverses the torque), got {b!r}")
            object.__setattr__(self, "brake_scale", float(b))
        if not 0.0 <= float(self.target_range) <= 3.0:
            raise ValueError(f"residual target_range must be in [0, 3] (log2 of the set-point ratio), got "
                             f"{self.target_range}")
        if not 0.0 <= float(self.climb_range) <= 20.0:
            raise ValueError(f"residual climb_range must be in [0, 20] (1/s, the integrator action's largest "
                             f"rate), got {self.climb_range}")
        if not 0.0 <= float(self.start_spread) <= 5.0:
            raise ValueError(f"residual start_spread must be in [0, 5] (the log of the largest factor on the base's "
                             f"start level), got {self.start_spread}")
        if not 0.0 <= float(self.climb_guard) <= 10.0:
            raise ValueError(f"residual climb_guard must be in [0, 10] (x the base's nominal slope set-point), got "
                             f"{self.climb_guard}")
        dp = self.decision_period
        whole = isinstance(dp, (int, np.integer)) or (isinstance(dp, float) and dp.is_integer())
        if isinstance(dp, bool) or not whole or not 1 <= dp <= 100:
            raise ValueError(f"residual decision_period must be an integer in [1, 100] (env steps per policy "
                             f"decision), got {dp!r}")
        object.__setattr__(self, "decision_period", int(dp))
        if self.climb_guard > 0.0 and self.climb_range <= 0.0:
            raise ValueError("residual climb_guard shields the integrator action: it needs climb_range > 0")
        if not isinstance(self.guard_torque, (bool, np.bool_)):
            raise ValueError(f"residual guard_torque must be true or false, got {self.guard_torque!r}")
        if self.guard_torque and self.climb_guard <= 0.0:
            raise ValueError("residual guard_torque extends the climb shield to the torque correction: it needs "
                             "climb_guard > 0")

    @classmethod
    def from_dict(cls, d: dict) -> ResidualSpec:
        unknown = sorted(set(d) - set(RESIDUAL_KEYS))
        if unknown:
            raise ValueError(f"residual: unknown key(s) {unknown}; allowed: {', '.join(RESIDUAL_KEYS)}")
        if "base" not in d:
            raise ValueError("residual: 'base' (a controller name) is required")
        return cls(base=str(d["base"]), scale=float(d.get("scale", 0.5)), brake_scale=d.get("brake_scale"),
                   target_range=float(d.get("target_range", 0.0)), features=bool(d.get("features", False)),
                   climb_range=float(d.get("climb_range", 0.0)),
                   start_spread=float(d.get("start_spread", 0.0)),
                   climb_guard=float(d.get("climb_guard", 0.0)), guard_torque=d.get("guard_torque", False),
                   decision_period=d.get("decision_period", 1))

    @property
    def action_dim(self) -> int:
        return 1 + (self.target_range > 0.0) + (self.climb_range > 0.0)

    @property
    def climb_index(self) -> int:
        """The column of the integrator action in the policy's action."""
        return 1 + (self.target_range > 0.0)

    def check_base(self, base) -> None:
        if self.target_range > 0.0 and not hasattr(base, "slope_target"):
            raise ValueError(f"residual target_range needs a base with a set-point (slope_target); "
                             f"{self.base!r} has none")
        for key in ("climb_range", "start_spread"):
            if getattr(self, key) > 0.0 and not hasattr(base, "scale_integrator"):
                raise ValueError(f"residual {key} needs a base with an integrator (scale_integrator); "
                                 f"{self.base!r} has none")
        if self.climb_guard > 0.0 and not hasattr(base, "clear_of_peak"):
            raise ValueError(f"residual climb_guard needs a base that reports where it operates (clear_of_peak); "
                             f"{self.base!r} has none")
        if self.features and not hasattr(base, "features"):
            raise ValueError(f"residual features needs a base with features(state); {self.base!r} has none")


def correction_scale(res, scale: float, brake_scale: float | None = None):
    """The torque correction's scale for each ``res``: ``scale``, or ``brake_scale`` (if given) where
    ``res < 0``."""
    return scale if brake_scale is None else np.where(np.asarray(res) < 0.0, brake_scale, scale)


def combine(base_action: np.ndarray, residual: np.ndarray, scale: float, brake_scale: float | None = None
            ) -> np.ndarray:
    """The applied action ``clip(a_base (1 + c a_res), -1, 1)`` (arrays of shape (n, 1)), ``c`` the
    :func:`correction_scale`."""
    res = clip(np.asarray(residual, dtype=np.float64), -1.0, 1.0)
    c = correction_scale(res, scale, brake_scale)
    return clip(np.asarray(base_action, dtype=np.float64) * (1.0 + c * res), -1.0, 1.0).astype(np.float32)


def augment(obs: np.ndarray, base_action: np.ndarray, features: np.ndarray | None = None) -> np.ndarray:
    """The residual policy's observation: the env's observation, the base action (and its features)."""
    cols = [np.atleast_2d(obs), np.asarray(base_action, dtype=np.float32).reshape(-1, 1)]
    if features is not None:
        cols.append(np.asarray(features, dtype=np.float32))
    return np.concatenate(cols, axis=1).astype(np.float32)


def as_spec(base, spec: ResidualSpec | float) -> ResidualSpec:
    """``spec`` itself, or a torque-residual-only spec with that scale (validated by ResidualSpec)."""
    if isinstance(spec, ResidualSpec):
        return spec
    return ResidualSpec(base=getattr(base, "name", "base"), scale=float(spec))


class _Composition:
    """The one composition of base and policy, shared by the training wrapper and the evaluation policy."""

    def __init__(self, base, spec: ResidualSpec):
        spec.check_base(base)
        self.base, self.spec = base, spec

    def observe(self, obs, state, episode_start):
        """The base's action for ``obs`` and the policy's observation."""
        base_action, state = self.base.predict(obs, state=state, episode_start=episode_start)
        feats = self.base.features(state) if self.spec.features else None
        return base_action, state, augment(obs, base_action, feats)

    def act(self, base_action, res, state):
        """The applied action; sets the base's next set-point when the policy supervises it."""
        res = np.asarray(res, dtype=np.float64).reshape(len(base_action), -1)
        if self.spec.target_range > 0.0:
            a_t = clip(res[:, 1], -1.0, 1.0)
            state["target"] = self.base.slope_target * np.exp2(self.spec.target_range * a_t)
        clear = self.base.clear_of_peak(state, self.spec.climb_guard) if self.spec.climb_guard > 0.0 else None
        if self.spec.climb_range > 0.0:
            a_c = clip(res[:, self.spec.climb_index], -1.0, 1.0)
            if clear is not None:
                a_c = np.where(clear, a_c, np.minimum(a_c, 0.0))
            self.base.scale_integrator(state, np.exp(self.spec.climb_range * self.base.s.dt * a_c))
        torque = res[:, :1]
        if self.spec.guard_torque:
            torque = np.where(clear[:, None], torque, np.minimum(torque, 0.0))
        return combine(base_action, torque, self.spec.scale, self.spec.brake_scale)

    def extra_dims(self, n_env: int) -> int:
        if not self.spec.features:
            return 0
        return int(self.base.features(self.base.predict(np.zeros((n_env, self.base.s.obs_dim)),
                                                        episode_start=np.ones(n_env, dtype=bool))[1]).shape[1])


def _augmented_space(obs_space: spaces.Box, extra: int) -> spaces.Box:
    low = np.concatenate([obs_space.low.reshape(-1), [-1.0], np.full(extra, -np.inf)]).astype(np.float32)
    high = np.concatenate([obs_space.high.reshape(-1), [1.0], np.full(extra, np.inf)]).astype(np.float32)
    return spaces.Box(low, high, dtype=np.float32)


def _spec_and_base(env, spec, base):
    """(spec, base): ``spec`` a ResidualSpec, a dict or a scale; ``base`` built from the registry if None."""
    if isinstance(spec, dict):
        spec = ResidualSpec.from_dict(spec)
    if base is None:
        if not isinstance(spec, ResidualSpec):
            raise TypeError("residual: give a ResidualSpec (or a dict) naming the base, or the base itself")
        from agents.registry import make_controller

        base = make_controller(spec.base, env)
    return as_spec(base, spec), base


class ResidualWrapper(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """Gymnasium wrapper: the agent's action is the residual on ``base``'s action (+ its set-point).

    ``ResidualWrapper(env, spec, base=None)``: ``spec`` a :class:`ResidualSpec`, its dict (train.py's
    ``residual`` hyperparameter) or a torque-residual scale; ``base`` defaults to the registry's
    controller ``spec.base`` built for ``env``. Step for step the same task as :class:`ResidualVecEnv`.
    """

    def __init__(self, env: gym.Env, spec: ResidualSpec | dict | float, base=None):
        gym.utils.RecordConstructorArgs.__init__(self, spec=spec, base=base)
        gym.Wrapper.__init__(self, env)
        spec, base = _spec_and_base(env, spec, base)
        self.comp = _Composition(base, spec)
        self.base, self.residual_spec = base, spec
        self.observation_space = _augmented_space(env.observation_space, self.comp.extra_dims(1))
        self.action_space = spaces.Box(-1.0, 1.0, (spec.action_dim,), np.float32)
        self._state = None
        self._base_action = np.zeros((1, 1), dtype=np.float32)

    def reset(self, *, seed=None, options=None):
        obs, info = self.env.reset(seed=seed, options=options)
        self._base_action, self._state, aug = self.comp.observe(np.asarray(obs)[None], None, np.array([True]))
        return aug[0], info

    def step(self, action):
        """One decision: ``decision_period`` env steps with ``action`` held, their rewards summed (fewer when
        the episode ends inside the period); the info is the last env step's."""
        action, total = np.asarray(action, dtype=np.float64)[None], np.float32(0.0)
        for _ in range(self.residual_spec.decision_period):
            applied = self.comp.act(self._base_action, action, self._state)
            obs, reward, terminated, truncated, info = self.env.step(applied[0])
            info = dict(info)
            info["base_action"], info["applied_action"] = self._base_action[0].copy(), applied[0].copy()
            self._base_action, self._state, aug = self.comp.observe(np.asarray(obs)[None], self._state,
                                                                    np.array([False]))
            total += np.float32(reward)  # summed in float32, as the SB3 wrapper sums its envs' rewards
            if terminated or truncated:
                break
        reward = reward if self.residual_spec.decision_period == 1 else float(total)
        return aug[0], reward, terminated, truncated, info


class ResidualVectorWrapper(VectorWrapper):
    """Gymnasium vector wrapper of the same composition (vector envs with next-step autoreset, the
    Gymnasium default and railgym's): a sub-env that the step resets starts its base controller afresh."""

    def __init__(self, env, spec: ResidualSpec | dict | float, base=None):
        super().__init__(env)
        mode = env.metadata.get("autoreset_mode", AutoresetMode.NEXT_STEP)
        if mode != AutoresetMode.NEXT_STEP:
            raise ValueError(f"ResidualVectorWrapper needs autoreset_mode NEXT_STEP, got {mode}")
        spec, base = _spec_and_base(env, spec, base)
        if spec.decision_period != 1:
            raise ValueError(f"ResidualVectorWrapper steps every env step: residual decision_period must be 1, got "
                             f"{spec.decision_period} (ResidualWrapper per env, or the SB3 ResidualVecEnv, hold "
                             f"the action)")
        self.comp = _Composition(base, spec)
        self.base, self.residual_spec = base, spec
        extra = self.comp.extra_dims(self.num_envs)
        self.single_observation_space = _augmented_space(env.single_observation_space, extra)
        self.observation_space = gym.vector.utils.batch_space(self.single_observation_space, self.num_envs)
        self.single_action_space = spaces.Box(-1.0, 1.0, (spec.action_dim,), np.float32)
        self.action_space = gym.vector.utils.batch_space(self.single_action_space, self.num_envs)
        self._state = None
        self._base_action = np.zeros((self.num_envs, 1), dtype=np.float32)
        self._autoreset = np.zeros(self.num_envs, dtype=bool)

    def reset(self, *, seed=None, options=None):
        obs, info = self.env.reset(seed=seed, options=options)
        start = np.ones(self.num_envs, dtype=bool)
        self._base_action, self._state, aug = self.comp.observe(np.asarray(obs), None, start)
        self._autoreset[:] = False
        return aug, info

    def step(self, actions):
        applied = self.comp.act(self._base_action, np.asarray(actions, dtype=np.float64), self._state)
        obs, reward, terminated, truncated, info = self.env.step(applied)
        # Next-step autoreset: the sub-envs done at the previous step returned their new episode's first obs.
        start = self._autoreset.copy()
        self._base_action, self._state, aug = self.comp.observe(np.asarray(obs), self._state, start)
        self._autoreset = np.asarray(terminated) | np.asarray(truncated)
        return aug, reward, terminated, truncated, info


class ResidualVecEnv(VecEnvWrapper):
    """SB3 ``VecEnv`` wrapper: the agent's action is the residual on ``base``'s action (+ its set-point)."""

    def __init__(self, venv, base, spec: ResidualSpec | float, seed: int | None = None):
        spec = as_spec(base, spec)
        self.comp = _Composition(base, spec)
        self.base, self.scale = base, spec.scale
        super().__init__(venv, observation_space=_augmented_space(venv.observation_space, self.comp.extra_dims(1)),
                         action_space=spaces.Box(-1.0, 1.0, (spec.action_dim,), np.float32))
        self._state = None
        self._base_action = np.zeros((venv.num_envs, 1), dtype=np.float32)
        self._actions = np.zeros((venv.num_envs, spec.action_dim), dtype=np.float32)
        # The exploring starts' draws (start_spread): a stream of their own, apart from the envs' (seed + i).
        self._rng = np.random.default_rng(None if seed is None else [int(seed), 0x5EED])

    def get_wrapper_state(self) -> dict:
        """What this wrapper holds between steps (the base controller's per-env state and last action, the
        exploring starts' generator): saved in training checkpoints so that a resumed run continues the same
        episodes."""
        return {"state": self._state, "base_action": self._base_action, "rng": self._rng.bit_generator.state}

    def set_wrapper_state(self, state: dict) -> None:
        self._state, self._base_action = state["state"], state["base_action"]
        if "rng" in state:
            self._rng.bit_generator.state = state["rng"]

    def _explore(self, started: np.ndarray) -> None:
        """Exploring starts: the level of the envs whose episode starts x exp(U(0, start_spread)), from the
        base's next step on."""
        started, spread = np.asarray(started, dtype=bool), self.comp.spec.start_spread
        if spread > 0.0 and started.any():
            factor = np.ones(self.num_envs)
            factor[started] = np.exp(self._rng.uniform(0.0, spread, int(started.sum())))
            self.base.scale_integrator(self._state, factor)

    def reset(self):
        obs = self.venv.reset()
        start = np.ones(self.num_envs, dtype=bool)
        self._base_action, self._state, aug = self.comp.observe(obs, None, start)
        self._explore(start)
        return aug

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions)
        self.venv.step_async(self.comp.act(self._base_action, actions, self._state))

    def step_wait(self):
        period = self.comp.spec.decision_period
        if period == 1:
            return self._step_wait()
        # The policy's action held for ``period`` env steps: the rewards summed, an env's episode end (its
        # terminal observation, its info) reported at the decision; an env whose episode ended inside the
        # period runs its new episode's first steps on the base alone (a zero action), not counted.
        held = np.array(self._actions, dtype=np.float64, copy=True)
        total = np.zeros(self.num_envs, dtype=np.float32)
        ended = np.zeros(self.num_envs, dtype=bool)
        out_infos: list = [None] * self.num_envs
        for k in range(period):
            if k:
                self.venv.step_async(self.comp.act(self._base_action, held, self._state))
            aug, rewards, dones, infos = self._step_wait()
            total += np.where(ended, np.float32(0.0), rewards).astype(np.float32)
            for i in range(self.num_envs):
                if not ended[i]:
                    out_infos[i] = infos[i]
            new = np.asarray(dones, dtype=bool) & ~ended
            if new.any():
                held[new] = 0.0
                ended |= new
        return aug, total, ended, out_infos

    def _step_wait(self):
        obs, rewards, dones, infos = self.venv.step_wait()
        ended = [i for i in np.flatnonzero(dones) if "terminal_observation" in infos[i]]
        if ended:
            # The terminal observation as the policy would have seen it: the base's action and features on it
            # (from a copy of the base's state: the envs that continue are not stepped twice).
            term_obs = np.array(obs, copy=True)
            for i in ended:
                term_obs[i] = infos[i]["terminal_observation"]
            _, _, term_aug = self.comp.observe(term_obs, copy.deepcopy(self._state), np.zeros(self.num_envs, bool))
            for i in ended:
                infos[i]["terminal_observation"] = term_aug[i]
        # After an autoreset obs is the new episode's first observation: restart the base controller there.
        self._base_action, self._state, aug = self.comp.observe(obs, self._state, dones)
        self._explore(dones)
        return aug, rewards, dones, infos


class ResidualPolicy:
    """A trained residual policy + its base controller, behind the predictor protocol."""

    def __init__(self, base, policy, spec: ResidualSpec | float, name: str = "rl"):
        spec = as_spec(base, spec)
        self.comp = _Composition(base, spec)
        self.base, self.policy, self.scale = base, policy, spec.scale
        self.name = name

    @property
    def batch_invariant(self) -> bool:
        """Rows of a batch computed as alone: when both the base and the policy are (the composition is
        elementwise)."""
        return bool(getattr(self.base, "batch_invariant", False) and getattr(self.policy, "batch_invariant", False))

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        obs = np.atleast_2d(np.asarray(obs, dtype=np.float32))
        base_state, pol_state, hold = (None, None, None) if state is None else (tuple(state) + (None,))[:3]
        base_action, base_state, aug = self.comp.observe(obs, base_state, episode_start)
        period = self.comp.spec.decision_period
        if period == 1:
            res, pol_state = self.policy.predict(aug, state=pol_state, episode_start=episode_start,
                                                 deterministic=deterministic)
            return self.comp.act(base_action, res, base_state), (base_state, pol_state)
        # The decision of each env held for ``period`` steps from its episode's first step on, as in training:
        # the policy runs on the envs that decide at this step only.
        if hold is None:
            decide, res = np.ones(len(obs), dtype=bool), None
        else:
            start = np.zeros(len(obs), bool) if episode_start is None else np.asarray(episode_start, bool)
            decide, res = start | (hold["age"] >= period), hold["res"].copy()
        if decide.any():
            rows = decide if not decide.all() else slice(None)
            starts = None if episode_start is None else np.asarray(episode_start)[rows]
            new, pol_state = self.policy.predict(aug[rows], state=pol_state, episode_start=starts,
                                                 deterministic=deterministic)
            if pol_state is not None:
                raise ValueError("residual decision_period > 1 needs a policy without a recurrent state")
            new = np.asarray(new, dtype=np.float64).reshape(int(decide.sum()), -1)
            if res is None:
                res = new
            else:
                res[decide] = new
        age = np.ones(len(obs), dtype=np.int64) if hold is None else np.where(decide, 1, hold["age"] + 1)
        return self.comp.act(base_action, res, base_state), (base_state, pol_state, {"res": res, "age": age})
