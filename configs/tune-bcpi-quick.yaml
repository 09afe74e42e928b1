# A small bcpi study (6 trials of 60,000 steps), merged over configs/quick.yaml and reading its store;
# the command and what it took are in docs/guides/tuning.md (572 s at load 20 to 33).
name: tune-bcpi-quick
eval_seeds: "30000-30004"
tune:
  trials: 6
  concurrency: 2
  timesteps: 60000
  eval_freq: 10000
  grace_period: 20000
  reduction_factor: 2
  space:
    seeds_per_iteration: {distribution: int_log, low: 2, high: 20}
    branches_per_episode: {distribution: int_log, low: 1, high: 100}
    learning_rate: {distribution: loguniform, low: 0.0001, high: 0.003}
