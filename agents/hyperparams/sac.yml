# SAC hyperparameters, keyed by <env id>:<recipe> (rl-baselines3-zoo style; YAML, never eval'd).
# plain: the network's output is the torque command (no base controller).
railgym/ReAdhesion-v0:plain:
  env_kwargs:
    preset: traction
    scenario: random
    history: 4
  n_envs: 4
  n_timesteps: !!float 5e5
  policy: MlpPolicy
  normalize:
    norm_obs: true
    norm_reward: false
  learning_rate: !!float 3e-4
  buffer_size: 300000
  batch_size: 256
  gamma: 0.99
  tau: 0.01
  learning_starts: 5000
  train_freq: 1
  gradient_steps: 1
  ent_coef: auto
  policy_kwargs:
    net_arch: [128, 128]
    activation_fn: relu
