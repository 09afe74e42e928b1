# A small version of the paper's study that finishes in minutes on two CPUs.
name: quick
horizon: 100
demo_seeds: "10108-10131"
train_seeds: "20000-20199"
eval_seeds: "30000-30004"
benchmark_seeds: "1-20"
tuning_seeds: "40000-40004"
ga:
  population_size: 100
  generations: 25
demos:
  min_margin: 0.15
