# PPO hyperparameters, keyed by env id (rl-baselines3-zoo style). Values are YAML, never eval'd.
# The shipped policy is a residual on the sensorless PI (agents/residual.py): a from-scratch policy over the
# full +-3.6 kN m action range explores by slipping the wheel (on very-low rail the usable torque is 4 % of
# the range); drop the `residual` entry to train one anyway.
railgym/ReAdhesion-v0:
  env_kwargs:
    preset: traction
    scenario: random
    history: 4
    # Near the peak the traction term is flat: weigh excursions past it heavily, so that utilisation is
    # not bought with time on the unstable side (at the default weights a 150k-step policy gained 1.3
    # points of utilisation over its base but spent 1.9 % of the time past the peak against 0.3 %).
    reward:
      past_peak: 2.0
      creep: 2.0
  n_envs: 8
  n_timesteps: !!float 2e6
  policy: MlpPolicy
  normalize:
    norm_obs: true
    norm_reward: true
    gamma: 0.995
  n_steps: 512
  batch_size: 256
  # The set-point acts through the PI's integrator (seconds): a 2 s horizon (0.995 at 10 ms).
  gamma: 0.995
  gae_lambda: 0.95
  learning_rate: !!float 3e-4
  ent_coef: 0.0
  clip_range: 0.2
  n_epochs: 10
  max_grad_norm: 0.5
  residual:
    base: sensorless_pi
    scale: 0.5
    # The PI's integral action removes any constant torque correction: a second action supervises its
    # slope set-point, s* = 0.6 x 2^(a), and the policy sees the PI's slope estimate and mode.
    target_range: 1.0
    features: true
  policy_kwargs:
    net_arch: [64, 64]
    log_std_init: -2.0
    activation_fn: tanh
