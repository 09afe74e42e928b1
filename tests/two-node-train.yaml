# DQN long enough (about 10 s a run on a free core, twice that when two share the cores) for a
# test to kill the node a run trains on in the middle of it, with a checkpoint early and often.
train:
  timesteps: 20000
  eval_freq: 4000
  checkpoint_every: 2000
  final_eval_episodes: 2
