# The paper's five learners on the compiled backend (issue 24): merge over configs/paper.yaml.
# Five independent runs of each (ten of PPO and DQNRB), with the paper's settings, seeds and demonstrations, trained
# by JAX instead of stable-baselines3 (bc has one backend, imitation's, and trains as in
# paper-runs.yaml). Compared with question 1's SB3 study on the final seeds:
#   evodemo run --config configs/paper.yaml --config configs/paper-runs-jax.yaml --final --workers 2
#   evodemo compare runs/paper-runs runs/paper-runs-jax --agents dqn,dqnrb,ppo,ppobc --final
name: paper-runs-jax
train:
  runs: 5
  backend: jax
learners:
  bc: 5
  dqn: 5
  dqnrb: 10    # ten: with five a side its equivalence interval just crossed -1 (docs/results/backends.md)
  ppo: 10      # as in paper-runs.yaml: PPO's runs differ most, five left the equivalence test too wide
  ppobc: 5
