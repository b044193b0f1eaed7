# REDQ baseline of Gait in Eight (appendix table): learning rate 3e-4, batch 256, 256 x 256, an ensemble of
# 10 critics whose TD target is the minimum over a random subset of 2, gamma 0.99, update-to-data ratio 20
# (train_freq 1, gradient_steps 20), polyak tau 0.005, automatic entropy tuning. The paper ran the baselines at
# 20 Hz; these configs keep the envs' 40 Hz. Needs sb3_crossq_loco's zoo (python -m sb3_crossq_loco.zoo).
redq-honeybadger: &redq
  n_timesteps: 20000
  policy: 'MlpPolicy'
  learning_rate: 0.0003
  batch_size: 256
  buffer_size: 1000000
  learning_starts: 1000
  gamma: 0.99
  tau: 0.005
  train_freq: 1
  gradient_steps: 20
  ent_coef: 'auto'
  n_target_critics: 2
  policy_kwargs: "dict(net_arch=[256, 256], n_critics=10)"
  monitor_kwargs: "dict(info_keywords=('fell',))"  # falls in the Monitor CSV
  env_kwargs: &filter
    action_filter: one_euro
    reward_scale: 10  # as crossq.yml (the released experiments' reward x10): one scale for every algorithm

HoneyBadger-TrackX-JTP-v0: *redq
HoneyBadger-TrackX-CPG-v0: *redq
HoneyBadger-MaxX-JTP-v0: *redq
HoneyBadger-MaxX-CPG-v0: *redq

HoneyBadger-TrackXY-JTP-v0:
  <<: *redq
  n_timesteps: 50000
  env_kwargs:
    <<: *filter
    curriculum: true  # the paper's JTP fails at the omnidirectional task without its curriculum

HoneyBadger-TrackXY-CPG-v0:
  <<: *redq
  n_timesteps: 50000
