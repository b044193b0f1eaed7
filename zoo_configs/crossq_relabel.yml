# CrossQ for TrackXY-CPG at the paper's 50,000 steps: zoo_configs/crossq_symmetric.yml's entry (the symmetric actor
# and mirrored replay) with two figures added (tests/test_configs.py checks it), both ours, neither the paper's:
# - command relabelling (`replay_buffer_class: CommandRelabelingReplayBuffer` with `command_relabeling=0.5` and
#   `mirror=True`, sb3_crossq_loco's only): half of each replay batch read under a new command
#   from the task's square, with the reward the env would have paid under it;
# - the CPG's sideways box widened from +-0.06 to +-0.09 m (`cpg_offset_bound: [0.12, 0.09, 0.02]`, an env keyword of
#   the sim and the real env), where a tanh policy reaches the fast sideways trot inside the box's edge.
# From results/notebook.md ("Tried on 2026-12-24"; 8 seeds of 50,000 steps): mean tracking error median 0.125
# (0.104 to 0.148), all 8 seeds at 0.15 or less with every eval episode walked to its end (the paper's 0.15 met at
# its own budget), against 0.200 for crossq_symmetric.yml (1 seed), 0.157 for the wider box alone and 0.179 for
# relabelling alone; falls in training median 23 against 16.5 (crossq_symmetric.yml) and 35 (the wider box alone).
# Use: sb3-crossq-zoo train --env HoneyBadger-TrackXY-CPG-v0 -conf crossq_relabel
#      python benchmarks/paper_sim.py --config crossq_relabel --envs HoneyBadger-TrackXY-CPG-v0 --out results/relabel
HoneyBadger-TrackXY-CPG-v0:
  n_timesteps: 50000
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
  replay_buffer_class: CommandRelabelingReplayBuffer
  replay_buffer_kwargs: "dict(command_relabeling=0.5, mirror=True)"
  policy_kwargs: "dict(net_arch=dict(pi=[256, 256], qf=[256, 256]), renorm_warmup_steps=1000, symmetric_actor=True)"
  monitor_kwargs: "dict(info_keywords=('fell',))"
  env_kwargs:
    cpg_offset_bound: [0.12, 0.09, 0.02]
