# The paper's setting, by name: CrossQ as Gait in Eight trained it (its appendix table and its released
# experiments' configuration), on every env alike, with none of the project's own choices. Every key means the same
# to sb3_contrib.CrossQ and to sb3_crossq_loco.CrossQ, so the file works with plain rl_zoo3 too.
#   CrossQ("MlpPolicy", gym.make(env_id, **load_hyperparams(env_id, "crossq_paper")[1]), defaults_from="crossq_paper")
#   sb3-crossq-zoo train --env HoneyBadger-TrackX-JTP-v0 -conf crossq_paper
#   python benchmarks/paper_sim.py --config crossq_paper
# What the paper gives: learning rate 5e-3, batch 128, 256 x 256 actor and critics, two critics, gamma 0.99,
# update-to-data ratio 1, Adam beta1 0.5 (CrossQ's default), the One-Euro filter. What its release adds: 1,000
# random steps, the temperature from 1.0, a target entropy of -6 (half the action dimension), the actor updated at
# every step, batch renormalisation after 1,000 updates, the reward multiplied by 10 (a registered env's default),
# and the curriculum for TrackXY-JTP (the paper: JTP fails without it). The training lengths are the paper's
# curves': 20,000 steps forward, 50,000 omnidirectional. zoo_configs/crossq.yml, the recommended setting, differs
# on each env where a study measured better (docs/settings.md).
crossq-paper: &paper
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
  target_entropy: -6.0
  policy_kwargs: "dict(net_arch=dict(pi=[256, 256], qf=[256, 256]), renorm_warmup_steps=1000)"
  monitor_kwargs: "dict(info_keywords=('fell',))"
  env_kwargs: &paper_env
    action_filter: one_euro
    reward_scale: 10
    action_filter_kwargs:
      start: first  # the filter passes the policy's first action (MaxX-JTP's registered default starts at rest)

HoneyBadger-TrackX-JTP-v0: *paper
HoneyBadger-TrackX-CPG-v0: *paper
HoneyBadger-MaxX-JTP-v0: *paper
HoneyBadger-MaxX-CPG-v0: *paper
HoneyBadger-TrackXY-JTP-v0:
  <<: *paper
  n_timesteps: 50000
  env_kwargs:
    <<: *paper_env
    curriculum: true
HoneyBadger-TrackXY-CPG-v0:
  <<: *paper
  n_timesteps: 50000
