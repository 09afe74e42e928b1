name: paper-runs-tuned
horizon: 100
demo_seeds: 10108-10347
train_seeds: 20000-20999
eval_seeds: 30000-30009
benchmark_seeds: 1-100
tuning_seeds: 40000-40019
final_seeds: 900000-900499
plant:
  sorting_noise: 0.05
  bale_size: 200
  press_time: 10
  thresholds:
  - 0.85
  - 0.8
  - 0.75
  - 0.7
ga:
  population_size: 100
  generations: 25
  crossover_rate: 0.7
  mutation_rate: 0.1
  mutation: resample
  tournament_size: 2
  elitism: 0
  seed_with_rule_based: false
demos:
  min_margin: 0.15
  ga_seed: 0
  random_seed: 0
  store: ''
  chunk_size: 0
train:
  timesteps: 1000000
  eval_freq: 10000
  final_eval_episodes: 10
  seed: 0
  runs: 1
  torch_threads: 1
  checkpoint_every: 200000
  backend: jax
  numerics: native
  bc:
    epochs: 100
    batch_size: 256
    learning_rate: 0.001
    ent_weight: 0.001
    l2_weight: 0.0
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
    max_grad_norm: 10.0
    net_arch:
    - 64
    - 64
    horizon_as_termination: false
  ppo:
    learning_rate: 0.0003
    n_steps: 2048
    batch_size: 64
    n_epochs: 10
    gamma: 0.99
    gae_lambda: 0.95
    clip_range: 0.2
    ent_coef: 0.01
    vf_coef: 0.5
    max_grad_norm: 0.5
    pi_arch:
    - 32
    - 32
    vf_arch:
    - 32
    - 32
  demo_dqn:
    demo_share: 0.5
    margin: 0.8
    margin_weight: 1.0
    n_step: 10
    n_step_weight: 1.0
    l2: 1.0e-05
    pretrain_steps: 10000
  ppo_kl:
    kl_coef: 0.5
    kl_decay_fraction: 0.25
  bcpi:
    simulator_steps: 10000000
    seeds_per_iteration: 100
    branches_per_episode: 0
    epochs: 20
    batch_size: 256
    learning_rate: 0.001
benchmark:
  short_horizon_steps: 15
  short_horizon_seeds: 50
  bootstrap_samples: 10000
  confidence: 0.95
  ga_seed: 1
  ga_runs: 1
  random_seed: 0
  chunk_size: 0
tune:
  trials: 40
  concurrency: 2
  seed: 0
  evaluations_per_seed: 2600
  timesteps: 100000
  eval_freq: 10000
  grace_period: 20000
  reduction_factor: 3
  runs_per_trial: 1
  select_top: 0
  select_runs: 3
  space: {}
learners:
  bc: 10
  dqn: 10
  dqnrb: 10
  ppo: 10
  ppobc: 10
learner_settings:
  bc:
    bc:
      epochs: 25
      batch_size: 256
      learning_rate: 0.005495716186411619
      ent_weight: 0.0821246192225687
      l2_weight: 0.0
  dqn:
    dqn:
      learning_rate: 0.001240416523685861
      batch_size: 128
      buffer_size: 1000000
      learning_starts: 1000
      train_freq: 8
      gradient_steps: 1
      target_update_interval: 20000
      exploration_fraction: 0.3425594625636852
      exploration_final_eps: 0.03879917680746594
      gamma: 0.9
      max_grad_norm: 5.0
      net_arch:
      - 256
      - 256
  dqnrb:
    dqn:
      learning_rate: 0.00048631893324703126
      batch_size: 64
      buffer_size: 1000000
      learning_starts: 1000
      train_freq: 4
      gradient_steps: 1
      target_update_interval: 15000
      exploration_fraction: 0.24749855207378527
      exploration_final_eps: 0.1456098972940223
      gamma: 0.98
      max_grad_norm: 20.0
      net_arch:
      - 256
      - 256
  ppo:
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
  ppobc:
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
      vf_arch:
      - 64
      - 64
