# SAC baselines of Gait in Eight (appendix table): learning rate 3e-3, batch 256, 256 x 256,
# 2 critics, gamma 0.99, at an update-to-data ratio of 1. SAC-20, the previous works' setting,
# is the same with 20 gradient steps per env step: add `-params gradient_steps:20` to the command.
sac-honeybadger: &sac
  n_timesteps: 20000
  policy: 'MlpPolicy'
  learning_rate: 0.003
  batch_size: 256
  buffer_size: 1000000
  learning_starts: 1000
  gamma: 0.99
  train_freq: 1
  gradient_steps: 1
  ent_coef: 'auto'
  policy_kwargs: "dict(net_arch=[256, 256])"
  monitor_kwargs: "dict(info_keywords=('fell',))"  # falls in the Monitor CSV
  env_kwargs: &filter
    action_filter: one_euro
    reward_scale: 10  # as crossq.yml (the released experiments' reward x10): one scale for every algorithm

HoneyBadger-TrackX-JTP-v0: *sac
HoneyBadger-TrackX-CPG-v0: *sac
HoneyBadger-MaxX-JTP-v0: *sac
HoneyBadger-MaxX-CPG-v0: *sac

HoneyBadger-TrackXY-JTP-v0:
  <<: *sac
  n_timesteps: 50000
  env_kwargs:
    <<: *filter
    curriculum: true

HoneyBadger-TrackXY-CPG-v0:
  <<: *sac
  n_timesteps: 50000
