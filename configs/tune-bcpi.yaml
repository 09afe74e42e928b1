# bcpi study at the other learners' budget (1,000,000 simulated plant steps a trial), merged
# over configs/paper.yaml. Trials are scored on 50 eval seeds of their own, disjoint from the
# benchmark's, every 50,000 steps; ASHA stops the weak ones from 200,000 steps on.
name: tune-bcpi
eval_seeds: "40100-40149"
train:
  final_eval_episodes: 50
tune:
  trials: 24
  concurrency: 2
  timesteps: 1000000
  eval_freq: 50000
  grace_period: 200000
  reduction_factor: 3
  space:
    seeds_per_iteration: {distribution: int_log, low: 10, high: 100}
    branches_per_episode: {distribution: int_log, low: 2, high: 100}
    epochs: {distribution: int_log, low: 1, high: 20}
    learning_rate: {distribution: loguniform, low: 0.0001, high: 0.003}
    batch_size: {distribution: categorical, choices: [64, 256, 1024]}
