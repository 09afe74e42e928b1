# Why DQNRB differs from the paper (issue 15, question 2): the published code's episode-end
# flags, the 100-step horizon stored as a termination, online and in the preloaded
# demonstrations. Merge over configs/paper.yaml; five runs of dqn and dqnrb, then compare with
# the study of configs/paper-runs.yaml (the same learners with the horizon as a truncation):
#   evodemo run --config configs/paper.yaml --config configs/paper-horizon-termination.yaml --final
#   evodemo compare runs/paper-runs runs/paper-horizon-termination --agents dqn,dqnrb --contrast dqnrb-dqn --final
name: paper-horizon-termination
train:
  runs: 5
  dqn:
    horizon_as_termination: true
learners:
  dqn: 5
  dqnrb: 5
