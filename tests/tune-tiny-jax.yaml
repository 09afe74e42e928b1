# A JAX learner study small enough for a two-node test (merged over configs/quick.yaml and
# tests/tiny.yaml, with --backend jax): two trials at once, one on each node's single CPU, of
# 800 steps (four PPO updates of 200), no early stopping (the grace period is the budget), the
# better trained again with one new seed.
eval_seeds: "30000-30001"
tuning_seeds: "40000-40001"
tune:
  trials: 2
  concurrency: 2
  timesteps: 800
  eval_freq: 400
  grace_period: 800
  reduction_factor: 2
  select_top: 1
  select_runs: 1
  space:
    learning_rate: {distribution: loguniform, low: 0.00001, high: 0.01}
