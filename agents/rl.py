"""Trained stable-baselines3 policies behind the same predictor protocol as the baselines.

``SB3Policy.load(model_zip, vecnormalize_pkl)`` normalises observations with the saved VecNormalize
statistics (exactly as during training) and calls the model's ``predict``.
"""

from __future__ import annotations

import pickle
from pathlib import Path

import numpy as np

ALGO_NAMES = ("ppo", "sac", "td3", "recurrent_ppo", "tqc")


def _algo(name: str):
    if name in ("ppo", "sac", "td3"):
        import stable_baselines3 as sb3

        return {"ppo": sb3.PPO, "sac": sb3.SAC, "td3": sb3.TD3}[name]
    import sb3_contrib

    return {"recurrent_ppo": sb3_contrib.RecurrentPPO, "tqc": sb3_contrib.TQC}[name]


class SB3Policy:
    """A trained policy: model + observation normalisation (VecNormalize statistics)."""

    def __init__(self, model, obs_mean=None, obs_var=None, clip_obs: float = 10.0, epsilon: float = 1e-8,
                 name: str = "rl"):
        self.model = model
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
        model = _algo(algo).load(str(model_path), device="cpu")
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
        action, state = self.model.predict(self.normalise(obs), state=state, episode_start=episode_start,
                                           deterministic=deterministic)
        return np.clip(np.asarray(action, dtype=np.float32).reshape(obs.shape[0], -1), -1.0, 1.0), state
