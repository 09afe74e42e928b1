train:
  final_eval_episodes: 10
  seed: 0
  torch_threads: 1
  bc:
    epochs: 25
    batch_size: 256
    learning_rate: 0.005495716186411619
    ent_weight: 0.0821246192225687
    l2_weight: 0.0
train_seeds: 20000-20999
eval_seeds: 30000-30009
plant:
  sorting_noise: 0.05
  bale_size: 200
  press_time: 10
  thresholds:
  - 0.85
  - 0.8
  - 0.75
  - 0.7
timesteps_override: null
run: 0
run_seed: 0
demo_seeds: 10108-10347
demo_settings_id: 0fe294b430eff1fa
