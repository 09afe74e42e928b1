train:
  timesteps: 1000000
  eval_freq: 10000
  final_eval_episodes: 10
  seed: 0
  torch_threads: 1
  bc:
    epochs: 100
    batch_size: 256
    learning_rate: 0.001
    ent_weight: 0.001
    l2_weight: 0.0
  bcpi:
    simulator_steps: 10000000
    seeds_per_iteration: 100
    branches_per_episode: 0
    epochs: 20
    batch_size: 256
    learning_rate: 0.001
train_seeds: 20000-20999
eval_seeds: 30000-30009
plant:
  sorting_noise: 0.05
  bale_size: 200
  press_time: 10
  thresholds:
  - 0.85
  - 0.8
  - 0.75
  - 0.7
timesteps_override: null
run: 2
run_seed: 993632895
demo_seeds: 10108-10347
demo_settings_id: 0fe294b430eff1fa
