# Question 7 (docs/results/question-7.md): PPOBC (PPO warm-started from BC) tuned at the paper's budget on the compiled backend.
# Merge over configs/paper.yaml:
#   evodemo tune ppobc --config configs/paper.yaml --config runs/q7/tune-bc/best.yaml --config configs/tune-ppobc-q7.yaml
# Every RL learner of question 7 gets the same effort: 64 trials of 1,000,000 env steps (the budget
# the findings are about), Optuna's TPE seeded 0, ASHA with its first rung at a fifth of the budget
# (200,000 steps; rungs at 200k and 600k, one in three goes on), each trial evaluated and kept-best
# on the tuning seeds (40000-40019), never on the eval seeds the study's runs keep their best on nor
# on the final seeds. The best five trials that ran the whole budget are trained again with three
# new seeds each; the best mean of those is the choice (tune.select_top, tune.select_runs).
#
# PPOBC starts every trial from the BC policy of the tuned BC settings (merged before this file,
# from the BC study of question 7), trained once for all trials; its space is PPO's (the file
# configs/tune-ppo-q7.yaml) applied after the warm start, without pi_arch: the policy network is
# the BC network it starts from. vf_arch stays: BC never trains its value network (imitation's loss
# reads no values), so a trial whose vf_arch is not BC's [32, 32] keeps PPO's own initial value
# network and copies BC's policy (sb3.copy_bc_into_ppo, jax_ppo.params_from_state_dict). Before
# this was so, 25 of the first 45 trials (at commit cd6d38f) refused to start; the study restarted.
#
# The space follows rl-baselines3-zoo's PPO sampler (rl_zoo3/hyperparams_opt.py), with these changes:
# - n_steps 256-4096 and batch_size 64-256: zoo samples both down to 8 and drops a pair whose batch
#   exceeds the rollout; here the two ranges cannot clash (every batch fits every rollout), so no
#   trial is lost, a 100-step episode fits in the shortest rollout twice, and the most minibatch
#   steps a trial takes (20 epochs of batches of 64) are about 310,000, minutes of one core.
# - learning_rate 1e-5 to 1e-2 (zoo: to 1): above 1e-2 Adam only diverges on networks this size,
#   and a trial spent there is a minute of a two-core machine.
# - networks: pi_arch and vf_arch each of the paper's [32, 32], zoo's "small" [64, 64] and
#   "medium" [256, 256] (tanh as SB3's MlpPolicy; zoo also searches the activation, which the
#   compiled learner does not have). A new width is a new program: its first trial compiles it.
name: tune-ppobc-q7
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
    n_steps: {distribution: categorical, choices: [256, 512, 1024, 2048, 4096]}
    batch_size: {distribution: categorical, choices: [64, 128, 256]}
    n_epochs: {distribution: categorical, choices: [1, 5, 10, 20]}
    gamma: {distribution: categorical, choices: [0.9, 0.95, 0.98, 0.99, 0.995, 0.999]}
    gae_lambda: {distribution: categorical, choices: [0.8, 0.9, 0.92, 0.95, 0.98, 0.99, 1.0]}
    clip_range: {distribution: categorical, choices: [0.1, 0.2, 0.3, 0.4]}
    ent_coef: {distribution: loguniform, low: 0.00000001, high: 0.1}
    vf_coef: {distribution: uniform, low: 0.0, high: 1.0}
    max_grad_norm: {distribution: categorical, choices: [0.3, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0, 2.0, 5.0]}
    vf_arch: {distribution: categorical, choices: [[32, 32], [64, 64], [256, 256]]}
