# PPO study: 200,000 steps a trial, evaluated every 20,000; ASHA stops the weak ones.
name: tune-ppo
tune:
  trials: 24
  concurrency: 2
  timesteps: 200000
  eval_freq: 20000
  grace_period: 40000
  reduction_factor: 3
  space:
    learning_rate: {distribution: loguniform, low: 0.00003, high: 0.003}
    n_steps: {distribution: categorical, choices: [256, 512, 1024, 2048]}
    batch_size: {distribution: categorical, choices: [32, 64, 128, 256]}
    gamma: {distribution: uniform, low: 0.9, high: 0.999}
    ent_coef: {distribution: loguniform, low: 0.0001, high: 0.05}
    clip_range: {distribution: uniform, low: 0.1, high: 0.3}
