# PPO hyperparameters, keyed by ``<env id>:<recipe>`` (rl-baselines3-zoo style, one entry per recipe;
# values are YAML, never eval'd). train.py --recipe chooses the entry (default: the first, ``residual_climb``).
#
# residual_climb: the shipped rl_residual policy (agents/policies/rl_residual.*) is this configuration, one
# of seeds 0-4 with its checkpoint chosen by agents/select_checkpoint.py on validation scenarios (its json
# has the commands). It is a residual on the sensorless PI (agents/residual.py) with three levers: a +-25 %
# torque correction, the PI's slope set-point and its integrated torque.
# residual: the same without the integrator lever, at a heavier past-peak weight (the rl_residual shipped
# before; it tied the PI on every seed).
# plain: the same PPO without a base controller (the network's output is the torque command). Over the
# full +-3.6 kN m action range it explores by slipping the wheel (on very-low rail the usable torque is
# 4 % of the range): a recipe to start from, not a tuned one.
railgym/ReAdhesion-v0:residual_climb: &ppo
  env_kwargs:
    preset: traction
    scenario: random
    history: 4
    # Near the peak the traction term is flat: weigh excursions past it, so that utilisation is not bought
    # with time on the unstable side. With the integrator lever, 2.5 (the residual recipe's) made the policy
    # hold back: five seeds x 1M steps tied the PI held out (-0.0002 [-0.0156, +0.0125]); at 1.5 they beat it
    # on every seed (+0.0138 [+0.0075, +0.0206]), chosen checkpoints late in the runs, hence the 2M budget.
    # At 2M steps (five seeds each, held out against the PI): 1.5 gave +0.0305 utilisation at +0.91 points of
    # time past the peak, 2.0 +0.0306 at +0.59. At 3.0 (five seeds, 2M) seed 0's checkpoints after 1.2M ran
    # 1.9-6.6 % of the validation time past the peak (the PI 0.96 %): not pursued.
    # At 3M steps (--n-timesteps 3e6, the learning rate decaying over the 3M) and deployed with climb_guard
    # 0.5, five seeds gained +0.0321 held out at +0.10 points of time past the peak (2M: +0.0278 at +0.06):
    # the recipe of the shipped rl_residual_shielded. Seed 0 ran more time past the peak at 3M (no checkpoint
    # of 1.4-3.0M within the PI's on validation, at climb_guard 0.5 or 0.75).
    reward:
      past_peak: 2.0
      creep: 2.0
  # 16 envs x 512 steps: rollouts of 8,192 steps (the batches and the updates per env step of 8 x 1024),
  # 1.0-1.5x the env steps per second in adjacent runs (the PI base and the policy's forward pass cost per
  # call, shared by twice the envs); five seeds of the residual recipe train to the same held-out utilisation
  # as 8 x 1024.
  # 32 x 256 runs faster still but trained more conservatively (chosen checkpoints 0.862 and 0.854 on
  # validation against 0.875 and 0.876 for seeds 0 and 1).
  n_envs: 16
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
  # A constant 3e-4 with 10 epochs collapsed late in training (episode return -30 % after 1.5M steps).
  learning_rate: lin_1e-4
  ent_coef: 0.0
  clip_range: 0.2
  n_epochs: 5
  max_grad_norm: 0.5
  policy_kwargs:
    net_arch: [64, 64]
    log_std_init: -2.0
    activation_fn: tanh
  residual:
    base: sensorless_pi
    scale: 0.25
    # The PI's integral action removes any constant torque correction: a second action supervises its
    # slope set-point, s* = 0.6 x 2^(0.5 a) in [0.42, 0.85], and the policy sees the PI's slope estimate
    # and mode. A range of 1.0 (s* in [0.3, 1.2]) with scale 0.5 drifted past the peak.
    target_range: 0.5
    # The PI climbs to a newly higher adhesion peak at 0.1-1.25 /s in the log domain; a third action scales
    # its integrated torque by exp(10 a dt), up to e^(+-0.1) per 10 ms step (2 and 5 /s: no checkpoint beat
    # the PI on both utilisation and time past the peak). Trained with climb_guard: 1.0 (a positive climb
    # only where the PI's slope estimate reads above its nominal set-point), seeds 0 and 1 ran 0.9-2.2 % of
    # the validation time past the peak at 0.85-0.89 (the PI 0.855 / 0.96 %), more than shielded after
    # training (0.5-1.2 %): the shield is a deployment option (select_checkpoint --climb-guard).
    climb_range: 10.0
    features: true

railgym/ReAdhesion-v0:residual:
  <<: *ppo
  env_kwargs:
    preset: traction
    scenario: random
    history: 4
    # Measured on random:100000-100023 (1M steps each): 2 / 2 with a wider residual (set-point range 1.0,
    # scale 0.5) drifted to 2-8 % past the peak; 5 / 3 made the policy conservative (0.6-0.7 % past the peak, utilisation 0.84-0.87
    # against the PI's 0.877); 2.5 / 2.0 gave 0.88 at 0.6-1.0 %.
    reward:
      past_peak: 2.5
      creep: 2.0
  n_timesteps: !!float 1e6
  residual:
    base: sensorless_pi
    scale: 0.25
    target_range: 0.5
    features: true

railgym/ReAdhesion-v0:plain:
  <<: *ppo
  env_kwargs:
    preset: traction
    scenario: random
    history: 4
    reward:
      past_peak: 2.5
      creep: 2.0
  n_timesteps: !!float 1e6
  residual: null

# scratch: no base controller; the network's output is the change of the log torque per step (the
# "log_rate" action design: the torque starts each episode at T_max / 1000 and can double or halve per
# step, so holding the torque is the zero action and every rail's feasible torque is reachable).
railgym/ReAdhesion-v0:scratch:
  <<: *ppo
  env_kwargs:
    preset: traction
    scenario: random
    history: 4
    action: log_rate
    reward:
      past_peak: 2.5
      creep: 2.0
      # The rate action's exploration noise would cost 0.5 x (a_k - a_k-1)^2 per step at the default.
      torque_rate: 0.1
  # the shape the policy shipped as rl_scratch until the scratch_probe recipe was trained with
  n_envs: 8
  n_steps: 1024
  n_timesteps: !!float 2e6
  learning_rate: lin_3e-4
  residual: null

# scratch_probe: no control law inside; the network's output is the change of the log torque per step (up
# to 20 /s, residual's climb_range) and a +-25 % correction of the step's torque, around a level that the
# dither probe (agents/dither_probe.py) only dithers and measures: the policy sees the adhesion-slope
# estimate, the slip flag and the slow-runaway signal the sensorless PI would see, and decides everything.
railgym/ReAdhesion-v0:scratch_probe: &scratch_probe
  <<: *ppo
  n_timesteps: !!float 1e6
  env_kwargs:
    preset: traction
    scenario: random
    history: 4
    # Past-peak weights 5 / 3 (random:100000-100023, checkpoints every 0.2M): at 2.5 / 2.0 the two seeds of
    # five that learned ran 5-28 % of the time past the peak, at 4 / 2.5 (one of two) 3.7-17 %, at 5 / 3
    # (three of five learned) 1.1-15 %, seed 0's 0.8M checkpoint 0.72 at 1.9 % (shipped as rl_scratch).
    reward:
      past_peak: 5.0
      creep: 3.0
    # No runaway termination in training: with it, a policy past the peak does better by running away to
    # the limit (-10 once) than by the recovery's seconds of past-peak penalties, and never learns to come
    # back (measured: 14-50 % of the validation time past the peak at 0.4-1M steps; 0-10 % without).
    max_creepage: null
  # The climb action must explore the torque level: at the residual's std of 0.135 (log_std -2) two of five
  # seeds never left the start torque; at a climb range of 5 /s instead of 20 neither of two did. Exploring
  # starts (residual start_spread: 3.0, each training episode starting at 0.025 x exp(U(0, 3))) did not
  # help: two of five seeds held the start torque, one ran 20-63 % of the time past the peak.
  # At log_std_init -0.5 (std 0.61, five seeds, 1M) four of five left the start torque: held out 0.479 across
  # the seeds against 0.399 at -1.0 (inside both intervals; the PI 0.855).
  policy_kwargs:
    net_arch: [64, 64]
    log_std_init: -1.0
    activation_fn: tanh
  residual:
    base: dither_probe
    scale: 0.25
    climb_range: 20.0
    features: true

# scratch_memory: scratch_probe on the probe with memory features (agents/dither_probe.py,
# DitherProbeMemory): the time since the slip flag last rose and the level against the level at the slip,
# which the four observation frames (40 ms) forget; a slide's slow runaway otherwise reads much like the
# flat top near the peak.
railgym/ReAdhesion-v0:scratch_memory:
  <<: *scratch_probe
  residual:
    base: dither_probe_memory
    scale: 0.25
    climb_range: 20.0
    features: true

# scratch_anneal: scratch_probe exploring at std 0.61 at first (log_std_init -0.5: four of five seeds leave the
# start torque) and annealed to the residual's 0.135 by the run's end (agents/exploration.py), so that the
# mean action the benchmark evaluates was learnt for the closed loop it runs in. At a learnt std of 0.61
# (five seeds, 2M steps: it stayed at 0.53-0.61) seed 0's checkpoints after 0.4M ran 18-37 % of the
# validation time past the peak at utilisation 0.79-0.93.
railgym/ReAdhesion-v0:scratch_anneal:
  <<: *scratch_probe
  exploration_std:
    start: 0.61
    end: 0.135

# scratch_budget: scratch_probe at exploration std 0.61 with the past-peak weight as a Lagrange multiplier
# (agents/lagrangian.py) on a budget of 1 % of the time past the peak: it starts at 2.5 (the first
# scratch recipe's, light enough for the policy to leave the start torque), rises while a rollout runs past
# the peak more than the budget allows and falls back while it keeps inside (by up to e^0.1 per rollout).
railgym/ReAdhesion-v0:scratch_budget:
  <<: *scratch_probe
  env_kwargs:
    preset: traction
    scenario: random
    history: 4
    reward:
      past_peak: 2.5
      creep: 3.0
    max_creepage: null
  policy_kwargs:
    net_arch: [64, 64]
    log_std_init: -0.5
    activation_fn: tanh
  past_peak_budget:
    budget: 0.01
    lr: 0.1
    min: 0.5
    max: 20.0

# scratch_shielded (rl_scratch): scratch_memory at exploration std 0.61 (log_std_init -0.5), 2M steps, with
# the scenario curriculum (agents/curriculum.py: every rail segment's mu_0 >= 0.2 at first, the full
# distribution mixed in by half-way) and the climbs shielded (residual climb_guard 0.5 and guard_torque: a
# positive change of the level or torque correction acts only where the probe's slope estimate reads above
# half the PI's set-point 0.6 with no slip flag; backing off is never blocked). The shield moves no torque
# by itself (python -m agents.probe_rules --climb-guard 0.5: rules that always climb slide as no control
# does). Five seeds held out: 0.677 across the seeds, IQM 0.748, at 6.9 % of the time past the peak
# (without the shield 0.642 at 15.6 %, two of five seeds conservative; with only the climb shielded 0.760,
# IQM 0.761, at 6.0 %). Seed 1's 1.8M checkpoint, the best on validation (0.846 / 1.93 %), is rl_scratch.
# On the probe with the recovery features (base dither_probe_recovery, five seeds): 0.659 at 5.6 %; with
# the exploration std annealed to 0.135 as well, 0.741 at 16.8 %; at past-peak weights 3 / 2 0.765 at 8.9 %,
# at 2 / 1.5 0.793 at 13.0 %: a lighter weight buys utilisation with time past the peak.
railgym/ReAdhesion-v0:scratch_shielded:
  <<: *scratch_probe
  n_timesteps: !!float 2e6
  policy_kwargs:
    net_arch: [64, 64]
    log_std_init: -0.5
    activation_fn: tanh
  scenario_curriculum:
    easy_mu: 0.2
    until: 0.5
  residual:
    base: dither_probe_memory
    scale: 0.25
    climb_range: 20.0
    features: true
    climb_guard: 0.5
    guard_torque: true
