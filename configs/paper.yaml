# The paper's study: 240 demonstration seeds from 10108, 100-step horizon, GA 100 x 25,
# demonstrations accepted at a 15% margin over the rule-based agent.
name: paper
horizon: 100
demo_seeds: "10108-10347"
train_seeds: "20000-20999"
eval_seeds: "30000-30009"
benchmark_seeds: "1-100"
tuning_seeds: "40000-40019"
plant:
  sorting_noise: 0.05
  bale_size: 200
  press_time: 10
  thresholds: [0.85, 0.80, 0.75, 0.70]
ga:
  population_size: 100
  generations: 25
  crossover_rate: 0.7
  mutation_rate: 0.1
  mutation: resample
  tournament_size: 2
  elitism: 0
  seed_with_rule_based: false
demos:
  min_margin: 0.15
  ga_seed: 0
  random_seed: 0
train:
  timesteps: 1000000
  eval_freq: 10000
  final_eval_episodes: 10
  seed: 0
  bc:
    epochs: 100
    batch_size: 256
  dqn: {}          # stable-baselines3 2.2 defaults
  ppo:
    ent_coef: 0.01
    pi_arch: [32, 32]
    vf_arch: [32, 32]
  bcpi:                       # beyond the paper: plant steps it may simulate, branches included,
    simulator_steps: 10000000 # ten times the others' budget in a tenth of their wall time
benchmark:
  short_horizon_steps: 15
  short_horizon_seeds: 50
  bootstrap_samples: 10000
  confidence: 0.95
