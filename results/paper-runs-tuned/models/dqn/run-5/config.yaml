train:
  timesteps: 1000000
  eval_freq: 10000
  final_eval_episodes: 10
  seed: 0
  torch_threads: 1
  backend: jax
  dqn:
    learning_rate: 0.001240416523685861
    buffer_size: 1000000
    learning_starts: 1000
    batch_size: 128
    gamma: 0.9
    train_freq: 8
    gradient_steps: 1
    target_update_interval: 20000
    exploration_fraction: 0.3425594625636852
    exploration_initial_eps: 1.0
    exploration_final_eps: 0.03879917680746594
    max_grad_norm: 5.0
    net_arch:
    - 256
    - 256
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
run: 5
run_seed: 161328693
