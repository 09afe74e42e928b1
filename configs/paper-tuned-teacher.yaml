# Does a better teacher make a better student? (issue 15, question 5; beyond the paper.)
# Demonstrations of the GA settings that `evodemo tune ga --config configs/tune-ga.yaml` found
# (runs/tune-ga/best.yaml, README "Tuning", rounded as quoted there). Merge over
# configs/paper.yaml; three runs of bc, ppobc and dqfd, then compare with the same learners
# on the paper GA's demonstrations (configs/paper-runs.yaml):
#   evodemo run --config configs/paper.yaml --config configs/paper-tuned-teacher.yaml --final
#   evodemo compare results/paper-runs runs/paper-tuned-teacher --agents bc,ppobc,dqfd --final \
#       --differ-in demonstrations
name: paper-tuned-teacher
ga:
  population_size: 64
  generations: 39
  crossover_rate: 0.94
  mutation_rate: 0.035
  mutation: resample
  tournament_size: 7
  elitism: 2
train:
  runs: 3
learners:
  bc: 3
  ppobc: 3
  dqfd: 3
