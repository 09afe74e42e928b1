# The paper's study with replicates (issue 15): merge over configs/paper.yaml. Five independent
# training runs of each of the paper's five learners (more of DQN, DQNRB and PPO: the backends'
# equivalence tests needed them, docs/results/backends.md) and
# of bcpi (at its paper.yaml budget, 10M plant steps), three of each other learner beyond the
# paper; the statistics and verdicts
# are over runs and seeds, the headline on the final seeds:
#   evodemo run --config configs/paper.yaml --config configs/paper-runs.yaml --final --workers 1
name: paper-runs
train:
  runs: 5
learners:
  bc: 5
  dqn: 10      # 10, 20 and 29 runs of dqn, dqnrb and ppo: with fewer, the backends' equivalence tests could not decide (docs/results/backends.md)
  dqnrb: 20
  ppo: 29      # PPO's runs differ most (final-seed means 18.2 to 22.7)
  ppobc: 5
  dqn_sym: 3    # beyond the paper
  dqfd: 3       # beyond the paper
  ppobc_kl: 3   # beyond the paper
  bcpi: 5       # beyond the paper
benchmark:
  # The GA, the oracle, also runs five times per seed (GA seeds ga_seed + 0..4): the report puts
  # the best learner's gap to it beside the GA's own spread over its seeds.
  ga_runs: 5
