"""Trained stable-baselines3 policies behind the same predictor protocol as the baselines.

``SB3Policy.load(model_zip, vecnormalize_pkl)`` normalises observations with the saved VecNormalize
statistics (exactly as during training) and calls the model's ``predict``.
"""

from __future__ import annotations

import pickle
from pathlib import Path

import numpy as np

ALGO_NAMES = ("ppo", "sac", "td3", "ars", "recurrent_ppo", "tqc")
CONTRIB_ALGOS = ("recurrent_ppo", "tqc")  # the ones from sb3-contrib, an optional dependency


def algo_class(name: str):
    """The class of the algorithm ``name`` (one of :data:`ALGO_NAMES`); ImportError where it is one of
    :data:`CONTRIB_ALGOS` and sb3-contrib is not installed."""
    if name in ("ppo", "sac", "td3"):
        import stable_baselines3 as sb3

        return {"ppo": sb3.PPO, "sac": sb3.SAC, "td3": sb3.TD3}[name]
    if name == "ars":
        from agents.ars import ARS

        return ARS
    if name not in CONTRIB_ALGOS:
        raise ValueError(f"algo must be one of {ALGO_NAMES}, got {name!r}")
    import sb3_contrib

    return {"recurrent_ppo": sb3_contrib.RecurrentPPO, "tqc": sb3_contrib.TQC}[name]


def _numpy_actor(model) -> list | None:
    """The deterministic actor of a PPO/A2C ``MlpPolicy`` (flatten, Linear/Tanh/ReLU layers, a Gaussian's
    mean, no gSDE, no squashing) as numpy float32 layers [("linear", W, b) | ("tanh",) | ("relu",)];
    None for any other policy."""
    try:
        import torch.nn as nn
        from stable_baselines3.common.distributions import DiagGaussianDistribution
        from stable_baselines3.common.policies import ActorCriticPolicy
        from stable_baselines3.common.torch_layers import FlattenExtractor
    except ImportError:  # pragma: no cover - SB3 is a dependency
        return None
    pol = getattr(model, "policy", None)
    if type(pol) is not ActorCriticPolicy or pol.squash_output or getattr(pol, "use_sde", False):
        return None
    if not isinstance(pol.action_dist, DiagGaussianDistribution):
        return None
    if not isinstance(pol.pi_features_extractor, FlattenExtractor) or len(model.observation_space.shape) != 1:
        return None
    layers = []
    for mod in [*pol.mlp_extractor.policy_net, pol.action_net]:
        if isinstance(mod, nn.Linear):
            layers.append(("linear", mod.weight.detach().cpu().numpy().astype(np.float32),
                           mod.bias.detach().cpu().numpy().astype(np.float32)))
        elif isinstance(mod, (nn.Tanh, nn.ReLU)):
            layers.append(("tanh",) if isinstance(mod, nn.Tanh) else ("relu",))
        else:
            return None
    return layers


def _rowwise_forward(layers: list, x: np.ndarray) -> np.ndarray:
    """The actor's output for each row of ``x`` computed on its own: each unit's weighted sum is a numpy sum
    over one contiguous row of products (no BLAS blocking that depends on the batch size), activations in
    float64 then rounded to float32 (the same for a row whatever its position in the batch)."""
    h = np.ascontiguousarray(x, dtype=np.float32)
    for layer in layers:
        if layer[0] == "linear":
            _, w, b = layer
            h = (h[:, None, :] * w[None, :, :]).sum(axis=2, dtype=np.float32) + b
        elif layer[0] == "tanh":
            h = np.tanh(h.astype(np.float64)).astype(np.float32)
        else:
            h = np.maximum(h, np.float32(0.0))
    return h


class SB3Policy:
    """A trained policy: model + observation normalisation (VecNormalize statistics).

    A PPO/A2C ``MlpPolicy`` is evaluated by a numpy forward pass of its deterministic actor that computes
    every row of a batch as it would alone (``batch_invariant``), so that an episode's numbers do not depend
    on the episodes batched with it; it agrees with the model's own ``predict`` to float32 rounding (a test).
    Other policies (stochastic actions, recurrent, SAC/TD3/TQC) go through the model's ``predict``.
    """

    def __init__(self, model, obs_mean=None, obs_var=None, clip_obs: float = 10.0, epsilon: float = 1e-8,
                 name: str = "rl"):
        self.model = model
        self._actor = _numpy_actor(model)
        self.batch_invariant = self._actor is not None
        self.obs_mean = None if obs_mean is None else np.asarray(obs_mean, dtype=np.float64)
        self.obs_var = None if obs_var is None else np.asarray(obs_var, dtype=np.float64)
        self.clip_obs = clip_obs
        self.epsilon = epsilon
        self.name = name

    @classmethod
    def load(cls, model_path, vecnormalize_path=None, algo: str = "ppo", name: str | None = None) -> SB3Policy:
        if algo not in ALGO_NAMES:
            raise ValueError(f"algo must be one of {ALGO_NAMES}, got {algo!r}")
        model_path = Path(model_path)
        if not model_path.is_file():
            raise ValueError(f"model file {model_path} does not exist")
        model = algo_class(algo).load(str(model_path), device="cpu")
        mean = var = None
        clip, eps = 10.0, 1e-8
        if vecnormalize_path is not None:
            with open(vecnormalize_path, "rb") as fh:
                vn = pickle.load(fh)
            if vn.norm_obs:
                mean, var = vn.obs_rms.mean, vn.obs_rms.var
            clip, eps = vn.clip_obs, vn.epsilon
        return cls(model, mean, var, clip, eps, name or f"rl_{algo}")

    def normalise(self, obs: np.ndarray) -> np.ndarray:
        if self.obs_mean is None:
            return obs
        return np.clip((obs - self.obs_mean) / np.sqrt(self.obs_var + self.epsilon), -self.clip_obs,
                       self.clip_obs).astype(np.float32)

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        obs = np.atleast_2d(np.asarray(obs, dtype=np.float64))
        if deterministic and self._actor is not None:
            action = _rowwise_forward(self._actor, self.normalise(obs))  # cast to float32 inside
            low, high = self.model.action_space.low, self.model.action_space.high
            return np.clip(np.clip(action, low, high), -1.0, 1.0).reshape(obs.shape[0], -1), state
        action, state = self.model.predict(self.normalise(obs), state=state, episode_start=episode_start,
                                           deterministic=deterministic)
        return np.clip(np.asarray(action, dtype=np.float32).reshape(obs.shape[0], -1), -1.0, 1.0), state
