# CrossQ with a mirror-equivariant actor (`symmetric_actor=True` in `policy_kwargs`, sb3_crossq_loco's only:
# pi(M o) = M pi(o)
# by construction, with the env's left-right mirror maps), and for the CPG envs mirrored replay as in
# crossq_mirror.yml. Each entry is zoo_configs/crossq.yml's entry for the env with those keys added
# (tests/test_configs.py checks it). From results/notebook.md ("Found on 2026-12-18"; TrackX: 8 seeds of 20,000 steps):
# - TrackX-JTP walks straight: yaw drift median 3 deg per 10 s episode (2 to 24) against 70 deg for the same
#   seeds with crossq.yml; 8 of 8 seeds in the 0.5 to 1.0 m/s band; half the falls in training (15.5 against 29.5).
# - TrackX-CPG walks straight: median 3 deg (1 to 15) against 105 (crossq.yml) and 55 (crossq_mirror.yml);
#   7 of 8 seeds in the band (seed 7 walks at 0.39); 14 falls in training against 22.
# - MaxX-CPG (4 seeds): 0.93 m/s against 0.88, straight, 19.5 falls in training against 36.5.
# - TrackXY-CPG (4 seeds of 50,000 steps): tracking error 0.22 as with mirrored replay alone (0.20), with a third
#   of the falls in training (13.5 against 43 for crossq.yml and 32.5 for crossq_mirror.yml).
# Not for MaxX-JTP: slower (1.21 against 1.31 m/s, 4 seeds), and seed 0 fell in two of its three eval episodes;
# nor for TrackXY-JTP: no better than mirrored replay alone (0.38 and 0.44 against 0.34 and 0.38, 2 seeds).
# Use: sb3-crossq-zoo train --env HoneyBadger-TrackX-JTP-v0 -conf crossq_symmetric
#      python benchmarks/paper_sim.py --config crossq_symmetric --envs HoneyBadger-TrackX-JTP-v0 --out results/symmetric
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
  policy_kwargs: "dict(net_arch=dict(pi=[256, 256], qf=[256, 256]), symmetric_actor=True)"
  monitor_kwargs: "dict(info_keywords=('fell',))"

HoneyBadger-TrackX-JTP-v0: *crossq
HoneyBadger-TrackX-CPG-v0: &mirrored
  <<: *crossq
  replay_buffer_class: MirrorReplayBuffer
HoneyBadger-MaxX-CPG-v0: *mirrored

HoneyBadger-TrackXY-CPG-v0:
  <<: *mirrored
  n_timesteps: 50000
  target_entropy: -6.0
  policy_kwargs: "dict(net_arch=dict(pi=[256, 256], qf=[256, 256]), renorm_warmup_steps=1000, symmetric_actor=True)"
