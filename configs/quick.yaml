# A small version of the paper's study that finishes in minutes on two CPUs.
name: quick
horizon: 100
demo_seeds: "10108-10131"
train_seeds: "20000-20199"
eval_seeds: "30000-30004"
benchmark_seeds: "1-20"
tuning_seeds: "40000-40004"
ga:
  population_size: 100
  generations: 25
demos:
  min_margin: 0.15
train:
  # The compiled backend: dqn, dqnrb, ppo and ppobc train in JAX (bc in torch, as on sb3),
  # which makes this study faster from a fresh clone (benchmarks/bench_first_run.py); sb3,
  # the paper's, with --backend sb3 or train.backend: sb3.
  backend: jax
  runs: 3
  timesteps: 20000
  eval_freq: 5000
  final_eval_episodes: 5
  bc:
    epochs: 100
  dqn:
    learning_starts: 1000
    buffer_size: 100000
    target_update_interval: 1000
  ppo:
    n_steps: 1024
benchmark:
  short_horizon_seeds: 20
  bootstrap_samples: 5000
