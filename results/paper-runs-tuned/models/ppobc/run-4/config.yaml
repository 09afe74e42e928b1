train:
  timesteps: 1000000
  eval_freq: 10000
  final_eval_episodes: 10
  seed: 0
  torch_threads: 1
  backend: jax
  bc:
    epochs: 25
    batch_size: 256
    learning_rate: 0.005495716186411619
    ent_weight: 0.0821246192225687
    l2_weight: 0.0
  ppo:
    learning_rate: 0.002298756443671552
    n_steps: 4096
    batch_size: 256
    n_epochs: 20
    gamma: 0.95
    gae_lambda: 0.8
    clip_range: 0.3
    ent_coef: 0.08664139019653154
    vf_coef: 0.8329122542712578
    max_grad_norm: 0.5
    pi_arch:
    - 32
    - 32
    vf_arch:
    - 64
    - 64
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
run: 4
run_seed: 1874364848
demo_seeds: 10108-10347
demo_settings_id: 0fe294b430eff1fa
