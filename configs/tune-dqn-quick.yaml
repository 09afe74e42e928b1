# A small DQN study (4 trials of 6,000 steps); what it took is in docs/guides/tuning.md (378 s at load 6 to 30).
name: tune-dqn-quick
eval_seeds: "30000-30002"
train:
  dqn:
    learning_starts: 500
tune:
  trials: 4
  concurrency: 2
  timesteps: 6000
  eval_freq: 1000
  grace_period: 1000
  reduction_factor: 2
  space:
    learning_rate: {distribution: loguniform, low: 0.00003, high: 0.003}
    target_update_interval: {distribution: int_log, low: 200, high: 2000}
    exploration_fraction: {distribution: uniform, low: 0.05, high: 0.5}
