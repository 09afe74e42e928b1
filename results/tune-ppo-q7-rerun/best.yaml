# Best ppo settings of this study (trial 34cd330f: mean 33.1213 of 3 new training runs).
train:
  ppo:
    learning_rate: 0.0021185019739249776
    n_steps: 1024
    batch_size: 64
    n_epochs: 10
    gamma: 0.9
    gae_lambda: 0.95
    clip_range: 0.1
    ent_coef: 0.013015836078914596
    vf_coef: 0.6573506105896039
    max_grad_norm: 0.9
    pi_arch:
    - 32
    - 32
    vf_arch:
    - 32
    - 32
