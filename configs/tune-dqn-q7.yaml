# Question 7 (docs/results/question-7.md): DQN tuned at the paper's budget on the compiled backend.
# Merge over configs/paper.yaml:
#   evodemo tune dqn --config configs/paper.yaml --config configs/tune-dqn-q7.yaml
# The same effort as every RL learner of question 7 (configs/tune-ppo-q7.yaml says how): 64 trials
# of 1,000,000 env steps, TPE seeded 0, ASHA from a fifth of the budget, trials scored on the tuning
# seeds, the best five trained again with three new seeds each.
#
# The space follows rl-baselines3-zoo's DQN sampler (rl_zoo3/hyperparams_opt.py), with these changes:
# - train_freq 4-16 and gradient_steps 1-2, batch_size 16-128 (zoo: train_freq 1 to 1,000, gradient
#   steps train_freq / 1, 2, 4 or 8, batches to 512): at most one gradient step in two env steps
#   (SB3's default is one in four). On this machine a gradient step of 256 transitions every env
#   step on a [256, 256] network trains 700-900 env steps a second (benchmarks/bench_dqn_round.py,
#   `every_step`), so a million would take about 20 minutes of a core; the slowest trial here
#   costs a few.
# - buffer_size 50,000 to 1,000,000 (zoo: from 10,000): DQNRB's buffer must hold its demonstration
#   transitions, and DQN and DQNRB search the same space.
# - learning_rate 1e-5 to 1e-2 (zoo: to 1), as for PPO; exploration_fraction from 0.01 (zoo: 0),
#   so that epsilon has a schedule to fall along.
# - max_grad_norm, which zoo leaves at SB3's 10, is searched too, as for PPO.
# - net_arch: SB3's default [64, 64], zoo's "tiny" [64] and "medium" [256, 256].
name: tune-dqn-q7
train:
  backend: jax
tune:
  trials: 64
  concurrency: 1
  timesteps: 1000000
  eval_freq: 10000
  grace_period: 200000
  reduction_factor: 3
  seed: 0
  select_top: 5
  select_runs: 3
  space:
    learning_rate: {distribution: loguniform, low: 0.00001, high: 0.01}
    batch_size: {distribution: categorical, choices: [16, 32, 64, 128]}
    buffer_size: {distribution: categorical, choices: [50000, 100000, 500000, 1000000]}
    learning_starts: {distribution: categorical, choices: [0, 1000, 5000, 10000, 20000, 50000]}
    train_freq: {distribution: categorical, choices: [4, 8, 16]}
    gradient_steps: {distribution: categorical, choices: [1, 2]}
    target_update_interval: {distribution: categorical, choices: [1, 1000, 5000, 10000, 15000, 20000]}
    exploration_fraction: {distribution: uniform, low: 0.01, high: 0.5}
    exploration_final_eps: {distribution: uniform, low: 0.0, high: 0.2}
    gamma: {distribution: categorical, choices: [0.9, 0.95, 0.98, 0.99, 0.995, 0.999]}
    max_grad_norm: {distribution: categorical, choices: [0.5, 1.0, 5.0, 10.0, 20.0]}
    net_arch: {distribution: categorical, choices: [[64], [64, 64], [256, 256]]}
