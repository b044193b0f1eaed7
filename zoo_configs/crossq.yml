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
  # Tried for issue 6 and not adopted: the released experiments' target entropy -6.0 and batch
  # renormalisation after 1,000 updates. Over 10,000 steps, seed 0 turned less with them (TrackX-JTP
  # 24 deg per eval episode instead of 310), seed 1 more (218 instead of 147; results/sim_results.md).
  # Each alone on MaxX-JTP (2026-12-16): -6.0 gave a median of 1.20 m/s over 6 seeds, renormalisation
  # after 1,000 updates 1.25 over 10 (the config: 1.13); neither reached 1.5, and the latter added eval falls.
  policy_kwargs: "dict(net_arch=dict(pi=[256, 256], qf=[256, 256]))"
  monitor_kwargs: "dict(info_keywords=('fell',))"  # falls in the Monitor CSV
  env_kwargs: &filter
    action_filter: one_euro
    # The released experiments multiplied the reward by 10 before the max(., 0) clip. With the
    # temperature starting at 1.0 it makes the task, not the entropy bonus, drive the first updates:
    # after 10,000 steps (seed 0) TrackX-CPG walked at 0.56 m/s with it, 0.40 m/s without, and
    # MaxX-JTP ran at 1.15 m/s with it, 0.47 m/s without even after 20,000 (results/sim_results.md).
    reward_scale: 10

HoneyBadger-TrackX-JTP-v0: *crossq
HoneyBadger-TrackX-CPG-v0: *crossq
HoneyBadger-MaxX-JTP-v0: *crossq
HoneyBadger-MaxX-CPG-v0: *crossq

HoneyBadger-TrackXY-JTP-v0:
  <<: *crossq
  n_timesteps: 50000
  env_kwargs:
    <<: *filter
    curriculum: true  # the paper's JTP fails at the omnidirectional task without its curriculum

HoneyBadger-TrackXY-CPG-v0:
  <<: *crossq
  n_timesteps: 50000
