"""Asymmetric actor-critic: a sensorless actor trained with a critic that also sees the privileged truth.

In training only, the env appends the true creepage, the true creepage at the adhesion peak and the true
vehicle speed to each observation frame (``privileged=True``); the critic (the value function) reads every
column, the actor only the sensorless ones (``actor_columns``). The value of a state near the adhesion peak
depends on where the peak is, which the sensorless observation can only estimate; a critic that knows it
gives the policy gradient lower-variance advantages, while the policy that is deployed never reads the
truth (Pinto et al., "Asymmetric actor critic for image-based robot learning", RSS 2018).

:func:`actor_columns` finds the sensorless columns from the env's observation names;
:func:`export_actor` turns a trained model into a plain ``MlpPolicy`` PPO on the sensorless observation
(the actor's weights, the sensorless columns' normalisation statistics), which the benchmark, the registry
and the numpy forward pass treat as any other policy.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.policies import ActorCriticPolicy
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor, FlattenExtractor, MlpExtractor

PRIVILEGED_PREFIX = "privileged_"


def actor_columns(obs_names: list[str] | tuple[str, ...], n_obs: int) -> list[int]:
    """The indices of the observation's sensorless columns: every column whose name does not start with
    ``privileged_`` (``obs_names`` covers the env's columns; the ``n_obs - len(obs_names)`` columns after
    them, a residual composition's features, are sensorless)."""
    if n_obs < len(obs_names):
        raise ValueError(f"n_obs must be >= len(obs_names) = {len(obs_names)}, got {n_obs}")
    cols = [i for i, name in enumerate(obs_names) if not name.startswith(PRIVILEGED_PREFIX)]
    if len(cols) == len(obs_names):
        raise ValueError("the observation has no privileged column: make the env with privileged=True")
    return cols + list(range(len(obs_names), n_obs))


class ColumnSelect(BaseFeaturesExtractor):
    """The chosen columns of a flat observation."""

    def __init__(self, observation_space: spaces.Box, columns: list[int]):
        super().__init__(observation_space, len(columns))
        self.register_buffer("columns", th.as_tensor(columns, dtype=th.long), persistent=False)

    def forward(self, observations: th.Tensor) -> th.Tensor:
        return observations.flatten(1)[:, self.columns]


class AsymmetricActorCriticPolicy(ActorCriticPolicy):
    """``MlpPolicy`` whose actor reads ``actor_columns`` of the observation and whose critic reads all of it
    (the module doc). ``net_arch`` as for ``MlpPolicy``; the features extractors are not shared."""

    def __init__(self, observation_space, action_space, lr_schedule, actor_columns: list[int], **kwargs):
        n = int(np.prod(observation_space.shape))
        cols = [int(c) for c in actor_columns]
        if not cols or min(cols) < 0 or max(cols) >= n or len(set(cols)) != len(cols):
            raise ValueError(f"actor_columns must be distinct indices in [0, {n - 1}], got {actor_columns}")
        self.actor_columns = cols
        kwargs["share_features_extractor"] = False
        kwargs.setdefault("features_extractor_class", FlattenExtractor)
        if kwargs["features_extractor_class"] is not FlattenExtractor:
            raise ValueError("AsymmetricActorCriticPolicy reads flat observations (features_extractor_class: "
                             "FlattenExtractor)")
        super().__init__(observation_space, action_space, lr_schedule, **kwargs)

    def _build_mlp_extractor(self) -> None:
        self.pi_features_extractor = ColumnSelect(self.observation_space, self.actor_columns)
        self.features_extractor = self.pi_features_extractor
        actor = MlpExtractor(len(self.actor_columns), self.net_arch, self.activation_fn, self.device)
        critic = MlpExtractor(self.features_dim, self.net_arch, self.activation_fn, self.device)
        actor.value_net, actor.latent_dim_vf = critic.value_net, critic.latent_dim_vf
        self.mlp_extractor = actor

    def _get_constructor_parameters(self) -> dict:
        data = super()._get_constructor_parameters()
        data["actor_columns"] = list(self.actor_columns)
        data.pop("share_features_extractor", None)
        return data


def export_actor(model, obs_mean=None, obs_var=None):
    """A plain PPO ``MlpPolicy`` on the sensorless observation with ``model``'s actor (weights, log std),
    and the sensorless columns of the normalisation statistics ``obs_mean`` / ``obs_var`` (None: none).
    Its deterministic and stochastic actions equal ``model``'s on the same observation."""
    from stable_baselines3 import PPO

    pol = model.policy
    if not isinstance(pol, AsymmetricActorCriticPolicy):
        raise ValueError(f"export_actor needs an AsymmetricActorCriticPolicy model, got {type(pol).__name__}")
    cols = np.asarray(pol.actor_columns)
    box = model.observation_space
    space = spaces.Box(np.asarray(box.low).reshape(-1)[cols], np.asarray(box.high).reshape(-1)[cols],
                       dtype=box.dtype)
    kwargs = {k: v for k, v in pol._get_constructor_parameters().items()
              if k in ("net_arch", "activation_fn", "log_std_init", "ortho_init", "optimizer_class",
                       "optimizer_kwargs", "normalize_images")}
    if pol.use_sde:
        raise ValueError("export_actor exports a Gaussian actor without gSDE")
    plain = PPO("MlpPolicy", _SpacesEnv(space, model.action_space), policy_kwargs=kwargs, device="cpu",
                n_steps=2, batch_size=2)
    src = pol.state_dict()
    dst = plain.policy.state_dict()
    for key in dst:
        if key.startswith(("mlp_extractor.policy_net.", "action_net.")) or key == "log_std":
            dst[key] = src[key].clone()
    plain.policy.load_state_dict(dst)
    mean = None if obs_mean is None else np.asarray(obs_mean).reshape(-1)[cols]
    var = None if obs_var is None else np.asarray(obs_var).reshape(-1)[cols]
    return plain, mean, var


class _SpacesEnv(gym.Env):
    """Just the spaces SB3 needs to build a model that is never trained."""

    def __init__(self, observation_space, action_space):
        self.observation_space, self.action_space = observation_space, action_space

    def reset(self, *, seed=None, options=None):
        return self.observation_space.sample(), {}

    def step(self, action):
        return self.observation_space.sample(), 0.0, True, False, {}


def export_checkpoint(model_zip, vecnormalize_pkl, out_zip, out_vecnormalize) -> None:
    """Write a trained asymmetric checkpoint (``model_zip`` + ``vecnormalize_pkl``, None: no normalisation) as a
    plain sensorless policy: ``out_zip`` (:func:`export_actor`) and ``out_vecnormalize`` (the statistics of
    the sensorless columns), both written atomically."""
    import pickle
    from pathlib import Path

    from stable_baselines3 import PPO
    from stable_baselines3.common.running_mean_std import RunningMeanStd
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    from agents.checkpoints import atomic_save

    model = PPO.load(str(model_zip), device="cpu")
    vn = None
    if vecnormalize_pkl is not None and Path(vecnormalize_pkl).is_file():
        with open(vecnormalize_pkl, "rb") as fh:
            vn = pickle.load(fh)
    plain, mean, var = export_actor(model, *((vn.obs_rms.mean, vn.obs_rms.var) if vn is not None else (None, None)))
    atomic_save(Path(out_zip), lambda tmp: plain.save(str(tmp)))
    if vn is not None:
        out = VecNormalize(DummyVecEnv([lambda: _SpacesEnv(plain.observation_space, plain.action_space)]),
                           training=False, norm_obs=vn.norm_obs, norm_reward=vn.norm_reward, clip_obs=vn.clip_obs,
                           clip_reward=vn.clip_reward, gamma=vn.gamma, epsilon=vn.epsilon)
        out.obs_rms = RunningMeanStd(shape=mean.shape)
        out.obs_rms.mean, out.obs_rms.var, out.obs_rms.count = mean.copy(), var.copy(), vn.obs_rms.count
        out.ret_rms = vn.ret_rms
        atomic_save(Path(out_vecnormalize), lambda tmp: out.save(str(tmp)))
