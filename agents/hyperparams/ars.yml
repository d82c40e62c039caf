# Augmented Random Search (agents/ars.py) on the from-scratch action design: no base controller; the
# policy's output is the change of the log torque per step (up to 20 /s) and a +-25 % correction of the
# step's torque around the dither probe's level (agents/dither_probe.py), as PPO's scratch_memory recipe.
# ARS explores in parameter space: every episode runs a deterministic policy, the one the benchmark runs.
railgym/ReAdhesion-v0:scratch_memory:
  env_kwargs:
    preset: traction
    scenario: random
    history: 4
    reward:
      past_peak: 5.0
      creep: 3.0
    max_creepage: null
  # 16 directions, each run + and - on the same seed: 32 sub-envs, one 30 s episode each per iteration
  # (96,000 env steps).
  n_envs: 32
  n_delta: 16
  n_top: 8
  # The perturbation's scale on the normalised observation. Exploratory runs (seed 0, learning rate 0.05,
  # the unperturbed policy on four validation episodes at 3.84M steps): 0.003 reached 0.10 of the
  # achievable traction, 0.01 0.41, both at 0 % past the peak; 0.03 (learning rates 0.02-0.1) 0.16-0.21
  # after 2.4-3.8M steps (24 other episodes of the training distribution). With common random numbers a
  # narrow perturbation still measures a direction; a wide one scores the direction's whole neighbourhood,
  # slides included, as action noise does. This recipe's two seeds at 10M steps: 0.15-0.21 on the 24
  # validation episodes (README's from-scratch variants).
  delta_std: 0.01
  learning_rate: 0.05
  n_timesteps: !!float 1e7
  policy: MlpPolicy
  # ARS-V2: the states' running statistics normalise the observation; the returns are the env's own.
  normalize:
    norm_obs: true
    norm_reward: false
  policy_kwargs:
    net_arch: []
  residual:
    base: dither_probe_memory
    scale: 0.25
    climb_range: 20.0
    features: true
