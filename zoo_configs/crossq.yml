# CrossQ on the HoneyBadger envs: the paper's on-robot figures (Gait in Eight, appendix table and
# its released experiments): learning rate 5e-3 for actor, critic and temperature, batch 128,
# 256 x 256 actor and critics, gamma 0.99, update-to-data ratio 1, 1,000 random steps first,
# the actor updated at every step, batch renormalisation in the critic (the default of both
# sb3-contrib's CrossQ and ours). Training lengths: 20,000 steps for the forward tasks, 50,000
# for the omnidirectional one. The recommended setting: CrossQ("MlpPolicy", gym.make(env_id)) takes every keyword
# it is not given from this file's entry for the env (defaults_from, docs/crossq.md). The TrackX entries use
# sb3_crossq_loco's symmetric actor; the others mean the same to sb3_contrib.CrossQ. zoo_configs/crossq_paper.yml
# is the paper's setting, for every env and for plain rl_zoo3 with sb3-contrib too.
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
  # No env_kwargs: the registered envs' defaults are the recommended setting's (honeybadger_gym.registered_kwargs:
  # the release's reward scale of 10, MaxX-JTP's filter start, TrackXY-JTP's curriculum; docs/settings.md).

# TrackX: the mirror-equivariant actor, pi(M o) = M pi(o) by construction with the env's left-right mirror maps
# (sb3_crossq_loco's only), and for the CPG mirrored replay too: it walks straight. Chosen on seeds 0 to 7
# (zoo_configs/crossq_symmetric.yml, results/notebook.md "Found on 2026-12-18") and confirmed on the held-out seeds
# 100 to 109 (docs/settings.md): yaw drift per 10 s episode, median, 5 deg (JTP) and 2 deg (CPG) against 51 and 80
# with the plain actor; in the 0.45 to 1.0 m/s band in 10 and 10 of 10 seeds against 8 and 9; no eval fall against
# 4 (CPG); falls in training, median, 19 and 8 against 25 and 23.5.
HoneyBadger-TrackX-JTP-v0:
  <<: *crossq
  policy_kwargs: "dict(net_arch=dict(pi=[256, 256], qf=[256, 256]), symmetric_actor=True)"
HoneyBadger-TrackX-CPG-v0:
  <<: *crossq
  policy_kwargs: "dict(net_arch=dict(pi=[256, 256], qf=[256, 256]), symmetric_actor=True)"
  replay_buffer_class: MirrorReplayBuffer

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
HoneyBadger-MaxX-CPG-v0: *crossq

HoneyBadger-TrackXY-JTP-v0:
  # MaxX-JTP's two figures (2026-12-17, 4 seeds): mean tracking error 0.40, 0.39, 0.44, 0.41
  # with them against 0.44, 0.51, 0.50, 0.44 without; every seed opens bins and tracks backward, three a second
  # direction; 10 to 15 falls in training against 12 to 27. It still stands for five or six of the eight.
  <<: *release_figures
  n_timesteps: 50000  # with the curriculum, a registered default of TrackXY-JTP

HoneyBadger-TrackXY-CPG-v0:
  # MaxX-JTP's two figures (2026-12-17, 4 seeds): mean tracking error 0.26, 0.28, 0.23,
  # 0.25 with them against 0.33, 0.34, 0.26, 0.27 without, and 33 to 49 falls in training against 46 to 81.
  <<: *release_figures
  n_timesteps: 50000
