# AQE baseline of Gait in Eight (appendix table): learning rate 3e-4, batch 256, 256 x 256, 10 networks of
# 2 heads each, TD target the mean of the 16 lowest of the 20 target values (4 highest dropped), gamma 0.99,
# update-to-data ratio 5 (train_freq 1, gradient_steps 5), polyak tau 0.005, automatic entropy tuning. The paper
# ran the baselines at 20 Hz; these configs keep the envs' 40 Hz. Needs sb3_crossq_loco's zoo.
aqe-honeybadger: &aqe
  n_timesteps: 20000
  policy: 'MlpPolicy'
  learning_rate: 0.0003
  batch_size: 256
  buffer_size: 1000000
  learning_starts: 1000
  gamma: 0.99
  tau: 0.005
  train_freq: 1
  gradient_steps: 5
  ent_coef: 'auto'
  n_dropped: 4
  policy_kwargs: "dict(net_arch=[256, 256], n_critics=10, n_heads=2)"
  monitor_kwargs: "dict(info_keywords=('fell',))"  # falls in the Monitor CSV
  env_kwargs: &filter
    action_filter: one_euro
    reward_scale: 10  # as crossq.yml (the released experiments' reward x10): one scale for every algorithm

HoneyBadger-TrackX-JTP-v0: *aqe
HoneyBadger-TrackX-CPG-v0: *aqe
HoneyBadger-MaxX-JTP-v0: *aqe
HoneyBadger-MaxX-CPG-v0: *aqe

HoneyBadger-TrackXY-JTP-v0:
  <<: *aqe
  n_timesteps: 50000
  env_kwargs:
    <<: *filter
    curriculum: true  # the paper's JTP fails at the omnidirectional task without its curriculum

HoneyBadger-TrackXY-CPG-v0:
  <<: *aqe
  n_timesteps: 50000
