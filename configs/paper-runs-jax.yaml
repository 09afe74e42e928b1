# The paper's five learners on the compiled backend (issue 24): merge over configs/paper.yaml.
# Independent runs of each as many as paper-runs.yaml trains (of PPO more: 35 to SB3's 29, as
# JAX runs take a minute), with the paper's settings, seeds and demonstrations, trained by JAX
# instead of stable-baselines3 (bc has one backend, imitation's, and trains as in paper-runs.yaml).
# Compared with question 1's SB3 study on the final seeds:
#   evodemo run --config configs/paper.yaml --config configs/paper-runs-jax.yaml --final --workers 2
#   evodemo compare runs/paper-runs runs/paper-runs-jax --agents dqn,dqnrb,ppo,ppobc --final
name: paper-runs-jax
train:
  runs: 5
  backend: jax
learners:
  bc: 5
  dqn: 10      # 10, 20 and 35 runs of dqn, dqnrb and ppo: with fewer, the backends' equivalence tests could not decide (docs/results/backends.md)
  dqnrb: 20
  ppo: 35      # PPO's runs differ most (final-seed means 18.2 to 22.7)
  ppobc: 5
