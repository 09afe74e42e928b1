# DQN study: 200,000 steps a trial, evaluated every 20,000; ASHA stops the weak ones.
name: tune-dqn
tune:
  trials: 24
  concurrency: 2
  timesteps: 200000
  eval_freq: 20000
  grace_period: 40000
  reduction_factor: 3
  space:
    learning_rate: {distribution: loguniform, low: 0.00003, high: 0.003}
    batch_size: {distribution: categorical, choices: [32, 64, 128]}
    gamma: {distribution: uniform, low: 0.9, high: 0.999}
    learning_starts: {distribution: int_log, low: 1000, high: 50000}
    target_update_interval: {distribution: int_log, low: 500, high: 10000}
    exploration_fraction: {distribution: uniform, low: 0.05, high: 0.5}
    exploration_final_eps: {distribution: uniform, low: 0.01, high: 0.1}
