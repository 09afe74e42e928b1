# bcpi against PPOBC at equal simulated steps, 3,000,000 each (issue 15, question 3; beyond
# the paper; bcpi counts every plant step it simulates, branches included). Merge over
# configs/paper.yaml; five runs of each. PPOBC trains on the compiled backend (issue 24: at 1M
# steps its runs are equivalent to stable-baselines3's within +/-1, docs/results/backends.md),
# about 80 s a run instead of SB3's 50 minutes; bc and bcpi have one backend and train as in
# paper-runs.yaml. Question 3 compares PPOBC's 3M runs with its 1M runs of
# configs/paper-runs-jax.yaml, on the same backend:
#   evodemo run --config configs/paper.yaml --config configs/paper-3m.yaml --final --workers 2
#   evodemo compare runs/paper-3m runs/paper-3m --agents ppobc:bcpi --final
#   evodemo compare runs/paper-runs-jax runs/paper-3m --agents ppobc --final
name: paper-3m
train:
  runs: 5
  backend: jax
  timesteps: 3000000
  bcpi:
    simulator_steps: 3000000
learners:
  bcpi: 5
  ppobc: 5
