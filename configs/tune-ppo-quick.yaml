# A small PPO study (4 trials of 6,000 steps); what it took is in docs/guides/tuning.md (581 s at load 14 to 20).
name: tune-ppo-quick
eval_seeds: "30000-30002"
tune:
  trials: 4
  concurrency: 2
  timesteps: 6000
  eval_freq: 1000
  grace_period: 1000
  reduction_factor: 2
  space:
    learning_rate: {distribution: loguniform, low: 0.00003, high: 0.003}
    n_steps: {distribution: categorical, choices: [256, 512]}
    ent_coef: {distribution: loguniform, low: 0.0001, high: 0.05}
