# Best ppobc settings of this study (trial 71180aaf: mean 33.7687 of 3 new training runs).
train:
  ppo:
    learning_rate: 0.002298756443671552
    n_steps: 4096
    batch_size: 256
    n_epochs: 20
    gamma: 0.95
    gae_lambda: 0.8
    clip_range: 0.3
    ent_coef: 0.08664139019653154
    vf_coef: 0.8329122542712578
    max_grad_norm: 0.5
    vf_arch:
    - 64
    - 64
