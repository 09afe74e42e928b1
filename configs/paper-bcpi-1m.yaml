# bcpi at the paper learners' budget, 1,000,000 simulated plant steps (branches included),
# five runs (issue 15, question 3; beyond the paper). Merge over configs/paper.yaml, then
# compare with PPOBC at 1M of configs/paper-runs.yaml:
#   evodemo run --config configs/paper.yaml --config configs/paper-bcpi-1m.yaml --final
#   evodemo compare runs/paper-runs runs/paper-bcpi-1m --agents ppobc:bcpi --final
name: paper-bcpi-1m
train:
  runs: 5
  bcpi:
    simulator_steps: 1000000
learners:
  bcpi: 5
benchmark:
  ga_runs: 5
