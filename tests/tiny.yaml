# Budgets small enough for tests, merged over configs/quick.yaml.
name: tiny
demo_seeds: "10108-10113"
train:
  # stable-baselines3, the reference: at budgets of a few hundred steps it has no compile to
  # amortise, and the suite starts many fresh processes. The compiled backend is tested by
  # name (tests/test_jax_training.py, the learner contract's jax cases).
  backend: sb3
  runs: 1
  timesteps: 600
  eval_freq: 300
  final_eval_episodes: 2
  bc:
    epochs: 4
  dqn:
    learning_starts: 200
    buffer_size: 5000
    target_update_interval: 200
  ppo:
    n_steps: 200
    batch_size: 50
    n_epochs: 2
