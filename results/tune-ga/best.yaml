# Best ga settings of the study in tune-ga (score 42.3800).
ga:
  population_size: 49
  crossover_rate: 0.8744679941831305
  mutation_rate: 0.04683247110111168
  mutation: resample
  tournament_size: 8
  elitism: 1
  generations: 52
