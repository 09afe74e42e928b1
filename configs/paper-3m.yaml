# Question 3 of the replicated study (beyond the paper): bcpi against PPOBC at equal simulated
# steps, 3,000,000 each (bcpi counts every plant step it simulates, branches included). Merge
# over configs/paper.yaml; five runs of bcpi, three of PPOBC (each PPOBC run is about 35 minutes
# on one core), then the benchmarks:
#   evodemo train --config configs/paper.yaml --config configs/paper-3m.yaml --algo bcpi --store runs/paper-runs/demos --out runs/paper-3m/models
#   evodemo train --config configs/paper.yaml --config configs/paper-3m.yaml --algo ppobc --runs 3 --store runs/paper-runs/demos --out runs/paper-3m/models
#   evodemo benchmark --config configs/paper.yaml --config configs/paper-3m.yaml --models runs/paper-3m/models [--final]
name: paper-3m
train:
  runs: 5
  timesteps: 3000000
  bcpi:
    simulator_steps: 3000000
benchmark:
  ga_runs: 5
