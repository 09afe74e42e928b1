# Question 3 of the replicated study (beyond the paper): bcpi at the paper learners' budget,
# 1,000,000 simulated plant steps (branches included), five runs. Merge over configs/paper.yaml:
#   evodemo train --config configs/paper.yaml --config configs/paper-bcpi-1m.yaml --algo bcpi --store runs/paper-runs/demos --out runs/paper-bcpi-1m/models
#   evodemo benchmark --config configs/paper.yaml --config configs/paper-bcpi-1m.yaml --models runs/paper-bcpi-1m/models [--final]
name: paper-bcpi-1m
train:
  runs: 5
  bcpi:
    simulator_steps: 1000000
benchmark:
  ga_runs: 5
