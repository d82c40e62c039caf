"""Augmented Random Search on railgym's batched env: exploration in parameter space, no action noise.

ARS (Mania, Guy and Recht, "Simple random search of static linear policies is competitive for
reinforcement learning", NeurIPS 2018; the V2-t variant) improves a deterministic policy ``theta`` by
finite differences along random directions. Each iteration draws ``n_delta`` directions ``delta_k``
(standard normal, one entry per actor parameter), runs ``theta + nu delta_k`` and ``theta - nu delta_k``
for one episode each, and steps along the ``n_top`` directions whose better episode returned most::

    theta <- theta + alpha / (n_top sigma_R) sum_k (R_k+ - R_k-) delta_k

``sigma_R`` the standard deviation of the ``2 n_top`` returns used, ``nu`` = ``delta_std``, ``alpha`` the
learning rate. Observations are normalised by the run's ``VecNormalize`` running statistics, which every
state of every episode updates (V2).

Here all ``2 n_delta`` episodes of an iteration run in one batch of the railgym VecEnv (``n_envs`` must be
``2 n_delta``): sub-env ``k`` runs ``theta + nu delta_k``, sub-env ``n_delta + k`` runs ``theta - nu delta_k``,
and both start from the same seed (the same scenario and sensor noise: common random numbers), so that
``R_k+ - R_k-`` measures the direction, not the scenario. The seeds are drawn from the algorithm's own
generator (seeded by ``seed``), so a run is reproducible and resumes exactly from a checkpoint.

Why it is here: PPO, SAC and TD3 explore by adding noise to the actions, and they improve the return of
the *noisy* policy. On the re-adhesion task that noise is itself the hazard: a random walk of the torque
level slides the wheel past the adhesion peak, and the noisy policy's best return is to hold a low torque
(docs/training.md). ARS evaluates and improves exactly the deterministic policy that the benchmark runs.
Measured on the from-scratch design, it removes the slides but hardly leaves the start torque: the valley
between holding and recovering lies in the deterministic return as well (docs/training.md).

The policy is SB3's ``ActorCriticPolicy`` (``"MlpPolicy"``): ``net_arch: []`` gives ARS's linear policy
(``a = clip(W x + b)``), hidden layers an MLP. Only the actor (``mlp_extractor.policy_net`` and
``action_net``) is searched; the value head and the log standard deviation are unused. ``predict``,
``save``/``load``, the checkpoints, train.py's evaluations and evaluate.py treat the model as any SB3
model, and a saved policy runs through the benchmark's batch-invariant numpy forward pass.
"""

from __future__ import annotations

import numpy as np
import torch
import torch.nn as nn
from gymnasium import spaces
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.policies import ActorCriticPolicy
from stable_baselines3.common.utils import safe_mean

from railgym._validation import check_bool, check_int, check_positive


def actor_modules(policy: ActorCriticPolicy) -> list[nn.Module]:
    """The actor's layers, input to output: the policy net's Linear and activation modules, then
    ``action_net``. Anything else (a feature extractor with parameters, gSDE, squashing) is refused."""
    if policy.squash_output or getattr(policy, "use_sde", False):
        raise ValueError("ARS searches a plain Gaussian-mean actor: no gSDE, no squashed output")
    mods = [*policy.mlp_extractor.policy_net, policy.action_net]
    for m in mods:
        if not isinstance(m, (nn.Linear, nn.Tanh, nn.ReLU)):
            raise ValueError(f"ARS: the actor may hold Linear, Tanh and ReLU layers only, got {type(m).__name__}")
    if any(True for _ in policy.pi_features_extractor.parameters()):
        raise ValueError("ARS: the features extractor must have no parameters (use the flatten extractor)")
    return mods


def actor_vector(policy: ActorCriticPolicy) -> np.ndarray:
    """The actor's parameters as one float64 vector (weight then bias of each Linear, input to output)."""
    return np.concatenate([p.detach().cpu().numpy().astype(np.float64).ravel()
                           for m in actor_modules(policy) for p in m.parameters()])


def set_actor_vector(policy: ActorCriticPolicy, theta: np.ndarray) -> None:
    """Write ``theta`` (the layout of :func:`actor_vector`) into the actor."""
    theta = np.asarray(theta, dtype=np.float64).ravel()
    params = [p for m in actor_modules(policy) for p in m.parameters()]
    size = sum(p.numel() for p in params)
    if theta.size != size:
        raise ValueError(f"ARS: theta has {theta.size} entries, the actor {size}")
    off = 0
    with torch.no_grad():
        for p in params:
            n = p.numel()
            p.copy_(torch.as_tensor(theta[off:off + n].reshape(p.shape), dtype=p.dtype))
            off += n


def batched_actions(policy: ActorCriticPolicy, thetas: np.ndarray, obs: np.ndarray) -> np.ndarray:
    """Row ``i`` of ``obs`` (normalised) through the actor with parameters ``thetas[i]`` (float64), before
    clipping: the means of ``len(obs)`` different policies in one pass."""
    h = np.asarray(obs, dtype=np.float64)
    off = 0
    n = len(h)
    for m in actor_modules(policy):
        if isinstance(m, nn.Linear):
            o, i = m.out_features, m.in_features
            w = thetas[:, off:off + o * i].reshape(n, o, i)
            off += o * i
            b = thetas[:, off:off + o]
            off += o
            h = np.einsum("noi,ni->no", w, h) + b
        elif isinstance(m, nn.Tanh):
            h = np.tanh(h)
        else:
            h = np.maximum(h, 0.0)
    return h


def top_directions(r_plus: np.ndarray, r_minus: np.ndarray, n_top: int) -> np.ndarray:
    """Indices of the ``n_top`` directions whose better episode returned most (ties: the lower index)."""
    best = np.maximum(r_plus, r_minus)
    return np.argsort(-best, kind="stable")[:n_top]


def ars_step(r_plus: np.ndarray, r_minus: np.ndarray, deltas: np.ndarray, n_top: int,
             alpha: float) -> np.ndarray:
    """The update of ``theta`` (the module doc's formula) from the directions' returns."""
    k = top_directions(r_plus, r_minus, n_top)
    sigma = float(np.concatenate([r_plus[k], r_minus[k]]).std())
    if sigma <= 0.0:  # every return equal: no direction to prefer
        return np.zeros(deltas.shape[1])
    return alpha / (n_top * sigma) * ((r_plus[k] - r_minus[k]) @ deltas[k])


class ARS(BaseAlgorithm):
    """Augmented Random Search (the module doc) as an SB3 algorithm: ``ARS("MlpPolicy", venv, ...)``.

    | parameter | default | range | meaning |
    |---|---|---|---|
    | learning_rate | 0.02 | > 0 (or a schedule) | alpha, the step size |
    | n_delta | 16 | >= 1 | directions per iteration; the env must have 2 n_delta sub-envs |
    | n_top | n_delta | 1 .. n_delta | directions used in the step |
    | delta_std | 0.03 | > 0 | nu, the perturbation's scale (on the normalised observation) |
    | zero_policy | True | bool | start with a zero output layer (the zero action), as ARS does |

    ``venv`` is an SB3 VecEnv over :class:`railgym.envs.sb3_vec.RailVecEnv` (any wrappers; the seeds go to
    the railgym env at the bottom). One iteration is one episode on every sub-env, so its env steps are
    ``2 n_delta`` x the longest episode; ``learn`` stops after the iteration that reaches
    ``total_timesteps``.
    """

    policy_aliases = {"MlpPolicy": ActorCriticPolicy}

    def __init__(self, policy, env, learning_rate=0.02, n_delta: int = 16, n_top: int | None = None,
                 delta_std: float = 0.03, zero_policy: bool = True, policy_kwargs: dict | None = None,
                 tensorboard_log: str | None = None, verbose: int = 0, seed: int | None = None,
                 device="cpu", _init_setup_model: bool = True):
        self.n_delta = check_int("ARS", "n_delta", n_delta, 1, 1 << 16)
        self.n_top = self.n_delta if n_top is None else check_int("ARS", "n_top", n_top, 1, self.n_delta)
        check_positive("ARS", "delta_std", delta_std)
        self.delta_std = float(delta_std)
        self.zero_policy = check_bool("ARS", "zero_policy", zero_policy)
        if not callable(learning_rate):
            check_positive("ARS", "learning_rate", learning_rate)
        super().__init__(policy, env, learning_rate, policy_kwargs=policy_kwargs, tensorboard_log=tensorboard_log,
                         verbose=verbose, device=device, support_multi_env=True, seed=seed,
                         supported_action_spaces=(spaces.Box,))
        self._rng = None
        if _init_setup_model:
            self._setup_model()

    # --- model -----------------------------------------------------------------------------------------
    def _setup_model(self) -> None:
        self._setup_lr_schedule()
        self.set_random_seed(self.seed)
        if self.env is not None and self.env.num_envs != 2 * self.n_delta:
            raise ValueError(f"ARS: n_envs must be 2 x n_delta = {2 * self.n_delta} (each direction runs + and -), "
                             f"got {self.env.num_envs}")
        self.policy = self.policy_class(self.observation_space, self.action_space, self.lr_schedule,
                                        **self.policy_kwargs).to(self.device)
        actor_modules(self.policy)  # refuses an actor ARS cannot search
        if self.zero_policy:
            with torch.no_grad():
                self.policy.action_net.weight.zero_()
                self.policy.action_net.bias.zero_()
        if self._rng is None:  # (a loaded model keeps the generator it was saved with)
            self._rng = np.random.default_rng(self.seed)

    def _get_torch_save_params(self) -> tuple[list[str], list[str]]:
        return ["policy"], []

    # --- the env's bottom and its seeds ----------------------------------------------------------------
    def _railgym_env(self):
        venv = self.env.unwrapped  # (SB3's wrappers hand down to the VecEnv at the bottom)
        if not hasattr(venv, "seed_each"):
            raise TypeError(f"ARS needs railgym's RailVecEnv at the bottom of its env, got {type(venv).__name__}")
        return venv

    # --- training --------------------------------------------------------------------------------------
    def _rollout(self, thetas: np.ndarray, seeds: np.ndarray, callback) -> tuple[np.ndarray, bool]:
        """One episode on every sub-env, sub-env ``i`` driven by ``thetas[i]``; the episodes' returns (the
        env's reward, not a normalised one) and whether the callbacks let training continue."""
        n = self.env.num_envs
        self._railgym_env().seed_each([int(s) for s in seeds])
        obs = self.env.reset()
        low, high = self.action_space.low, self.action_space.high
        returns = np.zeros(n)
        alive = np.ones(n, dtype=bool)
        vn = self.get_vec_normalize_env()
        while alive.any():
            # (VecNormalize, when the run has it, has normalised obs)
            actions = np.clip(batched_actions(self.policy, thetas, obs), low, high)
            obs, rewards, dones, infos = self.env.step(actions.astype(np.float32))
            if vn is not None:
                rewards = vn.get_original_reward()
            self.num_timesteps += n
            returns += np.where(alive, rewards, 0.0)
            self._update_info_buffer(infos, dones)
            callback.update_locals(locals())
            if not callback.on_step():
                return returns, False
            alive &= ~np.asarray(dones, dtype=bool)
        self._last_obs = obs
        return returns, True

    def learn(self, total_timesteps: int, callback=None, log_interval: int = 1, tb_log_name: str = "ARS",
              reset_num_timesteps: bool = True, progress_bar: bool = False):
        total_timesteps, callback = self._setup_learn(total_timesteps, callback, reset_num_timesteps, tb_log_name,
                                                      progress_bar)
        callback.on_training_start(locals(), globals())
        theta = actor_vector(self.policy)
        while self.num_timesteps < total_timesteps:
            callback.on_rollout_start()
            deltas = self._rng.standard_normal((self.n_delta, theta.size))
            seeds = self._rng.integers(0, 2**31 - 1, self.n_delta)
            thetas = np.concatenate([theta + self.delta_std * deltas, theta - self.delta_std * deltas])
            returns, go_on = self._rollout(thetas, np.concatenate([seeds, seeds]), callback)
            callback.on_rollout_end()
            if not go_on:
                break
            self._update_current_progress_remaining(self.num_timesteps, total_timesteps)
            alpha = float(self.lr_schedule(self._current_progress_remaining))
            r_plus, r_minus = returns[:self.n_delta], returns[self.n_delta:]
            theta = theta + ars_step(r_plus, r_minus, deltas, self.n_top, alpha)
            set_actor_vector(self.policy, theta)
            theta = actor_vector(self.policy)  # the float32 policy's own values: a resumed run continues from them
            self._n_updates += 1
            if log_interval and self._n_updates % log_interval == 0:
                self.logger.record("ars/return_mean", float(returns.mean()))
                self.logger.record("ars/return_max", float(returns.max()))
                self.logger.record("ars/theta_norm", float(np.linalg.norm(theta)))
                self.logger.record("train/learning_rate", alpha)
                self.logger.record("train/n_updates", self._n_updates)
                if self.ep_info_buffer:
                    self.logger.record("rollout/ep_rew_mean", safe_mean([e["r"] for e in self.ep_info_buffer]))
                self.logger.record("time/iterations", self._n_updates)
                self.logger.dump(step=self.num_timesteps)
        callback.on_training_end()
        return self

    def predict(self, observation, state=None, episode_start=None, deterministic: bool = True):
        """The deterministic actor (ARS's policy has no noise; ``deterministic`` is ignored)."""
        return self.policy.predict(observation, state, episode_start, deterministic=True)


def episode_steps(env_kwargs: dict) -> int:
    """Control steps of one episode of the env ``env_kwargs`` builds (its scenario's duration / the control
    period; the random scenarios all last the same)."""
    from railgym.envs.sb3_vec import RailVecEnv

    venv = RailVecEnv(1, **env_kwargs)
    venv.seed(0)
    venv.reset()
    return int(round(float(venv.core.durations[0]) / float(venv.core.dt)))
