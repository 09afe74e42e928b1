# DQN long enough (about 10 s a run on a free core, twice that when two share the cores) for a
# test to kill the node a run trains on in the middle of it, with a checkpoint early and often.
train:
  # stable-baselines3's DQN: its TensorBoard file names the process training it, which is how
  # the test finds the run on the worker node (the compiled backend trains the same budget in
  # a second or two, too fast to be killed in the middle).
  backend: sb3
  timesteps: 20000
  eval_freq: 4000
  checkpoint_every: 2000
  final_eval_episodes: 2
