train:
  timesteps: 1000000
  eval_freq: 10000
  final_eval_episodes: 10
  seed: 0
  torch_threads: 1
  backend: jax
  ppo:
    learning_rate: 0.00404581116522583
    n_steps: 4096
    batch_size: 128
    n_epochs: 10
    gamma: 0.9
    gae_lambda: 0.95
    clip_range: 0.3
    ent_coef: 0.07397526150453043
    vf_coef: 0.701302551970597
    max_grad_norm: 0.5
    pi_arch:
    - 32
    - 32
    vf_arch:
    - 32
    - 32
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
run: 0
run_seed: 0
