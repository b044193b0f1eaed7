# CrossQ on the HoneyBadger envs: the paper's on-robot figures (Gait in Eight, appendix table and
# its released experiments): learning rate 5e-3 for actor, critic and temperature, batch 128,
# 256 x 256 actor and critics, gamma 0.99, update-to-data ratio 1, 1,000 random steps first,
# the actor updated at every step, batch renormalisation in the critic (the default of both
# sb3-contrib's CrossQ and ours). Training lengths: 20,000 steps for the forward tasks, 50,000
# for the omnidirectional one. Every key means the same to sb3_contrib.CrossQ and to
# sb3_crossq_loco.CrossQ, so the file works with plain rl_zoo3 too.
crossq-honeybadger: &crossq
  n_timesteps: 20000
  policy: 'MlpPolicy'
  learning_rate: 0.005
  batch_size: 128
  buffer_size: 1000000
  learning_starts: 1000
  gamma: 0.99
  train_freq: 1
  gradient_steps: 1
  policy_delay: 1
  ent_coef: 'auto'
  # The released experiments' target entropy -6.0 and batch renormalisation after 1,000 updates: MaxX-JTP
  # and both TrackXY entries take both (below). Tried together on the other forward tasks (2026-12-17, 10 seeds
  # each, results/notebook.md) and not taken there: TrackX-JTP fell in 2 of its 30 eval episodes
  # with them (none without) and turned more; TrackX-CPG and MaxX-CPG walked as fast and fell about
  # as often in training.
  policy_kwargs: "dict(net_arch=dict(pi=[256, 256], qf=[256, 256]))"
  monitor_kwargs: "dict(info_keywords=('fell',))"  # falls in the Monitor CSV
  env_kwargs: &filter
    action_filter: one_euro
    # The released experiments multiplied the reward by 10 before the max(., 0) clip. With the
    # temperature starting at 1.0 it makes the task, not the entropy bonus, drive the first updates:
    # after 10,000 steps (seed 0) TrackX-CPG walked at 0.56 m/s with it, 0.40 m/s without, and
    # MaxX-JTP ran at 1.15 m/s with it, 0.47 m/s without even after 20,000 (results/notebook.md).
    reward_scale: 10

HoneyBadger-TrackX-JTP-v0: *crossq
HoneyBadger-TrackX-CPG-v0: *crossq

# The released experiments' two CrossQ figures, which MaxX-JTP and both TrackXY entries take.
release-figures: &release_figures
  <<: *crossq
  # The released experiments' two figures together (2026-12-17, 10 seeds): a target entropy of -6.0
  # (half the action dimension; SB3's default is -12) and batch renormalisation in actor and critic
  # after 1,000 updates (the libraries' default, 100,000, is plain batch normalisation for a whole
  # 20,000-step run). Median 1.37 m/s with them (1.19 to 1.48, faster in 8 of 10 seeds), 1.13
  # without (0.63 to 1.41); each alone gave 1.20 (6 seeds) and 1.25. On ten fresh seeds (10 to 19):
  # 1.27 with them against 1.19, and 40.5 falls in training against 54. No seed of 20 reaches 1.5.
  target_entropy: -6.0
  policy_kwargs: "dict(net_arch=dict(pi=[256, 256], qf=[256, 256]), renorm_warmup_steps=1000)"

HoneyBadger-MaxX-JTP-v0:
  <<: *release_figures
  # The target entropy lowered over the second half of training (2026-12-18, results/notebook.md,
  # "Found on 2026-12-18, evening"): -6 up to step 10,000, where the gait is found, then linearly to -15
  # at 20,000, so the temperature lets the actor's mean move out to the action box's edge. 20 seeds:
  # median 1.39 m/s against 1.34 (seeds 10 to 19: 1.39 against 1.27), faster in 15 of 20, 4 seeds at
  # 1.5 or more against none; a lower end, -24, fell in 6 seeds' eval episodes against 2 here.
  # Needs sb3_crossq_loco installed (for plain rl_zoo3 too); sb3-contrib's CrossQ follows it as well.
  callback:
    - sb3_crossq_loco.callbacks.TargetEntropySchedule:
        start: -6.0
        end: -15.0
        start_step: 10000
        end_step: 20000
  env_kwargs:
    <<: *filter
    # The filter starts each episode at rest at the zero action, the standing pose, instead of at the
    # policy's first action (2026-12-18, "Found on 2026-12-18, late"): a jump from standing then reaches
    # the joints over a few steps, not at once. 20 seeds: median 1.45 m/s against 1.39, no eval fall
    # against 2 seeds (at steps 3 and 4), 35.5 falls in training against 42.5, none within an episode's
    # first 10 steps against 16.
    action_filter_kwargs:
      start: zero
HoneyBadger-MaxX-CPG-v0: *crossq

HoneyBadger-TrackXY-JTP-v0:
  # MaxX-JTP's two figures (2026-12-17, 4 seeds): mean tracking error 0.40, 0.39, 0.44, 0.41
  # with them against 0.44, 0.51, 0.50, 0.44 without; every seed opens bins and tracks backward, three a second
  # direction; 10 to 15 falls in training against 12 to 27. It still stands for five or six of the eight.
  <<: *release_figures
  n_timesteps: 50000
  env_kwargs:
    <<: *filter
    curriculum: true  # the paper's JTP fails at the omnidirectional task without its curriculum

HoneyBadger-TrackXY-CPG-v0:
  # MaxX-JTP's two figures (2026-12-17, 4 seeds): mean tracking error 0.26, 0.28, 0.23,
  # 0.25 with them against 0.33, 0.34, 0.26, 0.27 without, and 33 to 49 falls in training against 46 to 81.
  <<: *release_figures
  n_timesteps: 50000
