# GA study: the paper's budget of 2,600 fitness evaluations per seed, spent as TPE finds best.
name: tune-ga
tune:
  trials: 60
  concurrency: 2
  seed: 0
  evaluations_per_seed: 2600
  space:
    population_size: {distribution: int_log, low: 10, high: 260}
    crossover_rate: {distribution: uniform, low: 0.3, high: 1.0}
    mutation_rate: {distribution: loguniform, low: 0.002, high: 0.3}
    mutation: {distribution: categorical, choices: [resample, flip]}
    tournament_size: {distribution: int, low: 2, high: 8}
    elitism: {distribution: int, low: 0, high: 5}
