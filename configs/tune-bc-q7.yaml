# Question 7 (docs/results/question-7.md): BC tuned (imitation's trainer, its own budget in epochs).
# Merge over configs/paper.yaml (after the demonstrations are generated):
#   evodemo tune bc --config configs/paper.yaml --config configs/tune-bc-q7.yaml --store runs/paper/demos
# Tuned first: PPOBC's study starts every trial from the tuned BC. 16 trials, not the RL learners'
# 64: BC has five settings and no interaction with the plant, each trial trains on the same
# demonstrations, and a trial costs more than an RL one here (imitation's trainer in torch: the
# first, 50 epochs of batches of 512, took 167 s of a core beside other work), so epochs stop at
# 100 (the paper's) and batches start at 128. Every trial trains its whole budget (grace_period = timesteps: ASHA stops none, as
# a BC trial's budget is its epochs, which are searched); trials are scored on the tuning seeds, and
# the best five trained again with three new seeds each.
# The space: imitation's defaults (learning rate 1e-3, ent_weight 1e-3, l2 0) and the paper's (100
# epochs, batch 256) inside each range; l2_weight as choices, as zero is one of them.
name: tune-bc-q7
tune:
  trials: 16
  concurrency: 1
  timesteps: 1000000
  eval_freq: 10000
  grace_period: 1000000
  reduction_factor: 3
  seed: 0
  select_top: 5
  select_runs: 3
  space:
    epochs: {distribution: categorical, choices: [25, 50, 100]}
    batch_size: {distribution: categorical, choices: [128, 256, 512]}
    learning_rate: {distribution: loguniform, low: 0.0001, high: 0.01}
    ent_weight: {distribution: loguniform, low: 0.00001, high: 0.1}
    l2_weight: {distribution: categorical, choices: [0.0, 0.000001, 0.00001, 0.0001, 0.001]}
