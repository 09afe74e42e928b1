# A small GA study (12 trials); what it took is in docs/guides/tuning.md (445 s at load 11 to 21).
name: tune-ga-quick
tuning_seeds: "40000-40004"
tune:
  trials: 12
  concurrency: 2
  evaluations_per_seed: 2600
  space:
    population_size: {distribution: int_log, low: 10, high: 260}
    mutation_rate: {distribution: loguniform, low: 0.002, high: 0.3}
    tournament_size: {distribution: int, low: 2, high: 8}
    elitism: {distribution: int, low: 0, high: 5}
