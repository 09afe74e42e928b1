# bcpi against PPOBC at equal simulated steps, 3,000,000 each (issue 15, question 3; beyond
# the paper; bcpi counts every plant step it simulates, branches included). Merge over
# configs/paper.yaml; five runs of bcpi, three of PPOBC (about 35 minutes each on one core):
#   evodemo run --config configs/paper.yaml --config configs/paper-3m.yaml --final
#   evodemo compare runs/paper-3m runs/paper-3m --agents ppobc:bcpi --final
name: paper-3m
train:
  runs: 5
  timesteps: 3000000
  bcpi:
    simulator_steps: 3000000
learners:
  bcpi: 5
  ppobc: 3
benchmark:
  ga_runs: 5
