# A learner study small enough for a test (merged over configs/quick.yaml and tests/tiny.yaml);
# at 1,600 steps a trial has rungs at 400 and 800, and 3 of the 5 trials stop early; the two
# that train the whole budget are trained again with one new seed each.
eval_seeds: "30000-30001"
tuning_seeds: "40000-40001"
tune:
  trials: 5
  concurrency: 1
  timesteps: 1600
  eval_freq: 400
  grace_period: 400
  reduction_factor: 2
  select_top: 2
  select_runs: 1
  space:
    learning_rate: {distribution: loguniform, low: 0.00001, high: 0.01}
    exploration_fraction: {distribution: uniform, low: 0.05, high: 0.9}
