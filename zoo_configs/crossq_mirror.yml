# CrossQ with mirrored replay (`replay_buffer_class: MirrorReplayBuffer`, sb3_crossq_loco's only): each entry is
# zoo_configs/crossq.yml's entry for the env with that one key added (tests/test_configs.py checks it), for the
# envs where it helped in results/notebook.md ("Tried on 2026-12-17, last", and "after the mirror"):
# - TrackXY-CPG: mean tracking error median 0.20 against 0.26 over 8 seeds, a third fewer falls in training;
# - TrackXY-JTP: tracks all three backward directions (0.34 and 0.38 against 0.40 and 0.39, 2 seeds);
# - TrackX-CPG: yaw drift median 55 against 105 deg, falls in training 13.5 against 22 (8 seeds);
# - MaxX-CPG: falls in training median 28.5 against 38, as fast (0.90 against 0.89 m/s; 8 seeds).
# Not for the JTP's forward tasks: on TrackX-JTP two of four seeds stood still with it, and MaxX-JTP ran
# slower (median 1.21 against 1.31 m/s, 4 seeds).
# Use: sb3-crossq-zoo train --env HoneyBadger-TrackXY-CPG-v0 -conf crossq_mirror
#      python benchmarks/paper_sim.py --config crossq_mirror --envs HoneyBadger-TrackXY-CPG-v0 --out results/mirror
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
  replay_buffer_class: MirrorReplayBuffer
  policy_kwargs: "dict(net_arch=dict(pi=[256, 256], qf=[256, 256]))"
  monitor_kwargs: "dict(info_keywords=('fell',))"

HoneyBadger-TrackX-CPG-v0: *crossq
HoneyBadger-MaxX-CPG-v0: *crossq

HoneyBadger-TrackXY-JTP-v0: &release_figures
  <<: *crossq
  n_timesteps: 50000
  target_entropy: -6.0
  policy_kwargs: "dict(net_arch=dict(pi=[256, 256], qf=[256, 256]), renorm_warmup_steps=1000)"

HoneyBadger-TrackXY-CPG-v0:
  <<: *release_figures
