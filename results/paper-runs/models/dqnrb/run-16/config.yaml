train:
  timesteps: 1000000
  eval_freq: 10000
  final_eval_episodes: 10
  seed: 0
  torch_threads: 1
  dqn:
    learning_rate: 0.0001
    buffer_size: 1000000
    learning_starts: 50000
    batch_size: 32
    gamma: 0.99
    train_freq: 4
    gradient_steps: 1
    target_update_interval: 10000
    exploration_fraction: 0.1
    exploration_initial_eps: 1.0
    exploration_final_eps: 0.05
    net_arch:
    - 64
    - 64
    horizon_as_termination: false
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
run: 16
run_seed: 1737051717
demo_seeds: 10108-10347
demo_settings_id: 0fe294b430eff1fa
