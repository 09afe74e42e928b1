# Best ppo settings of this study (trial 335e067c: mean 32.8577 of 3 new training runs).
train:
  ppo:
    learning_rate: 0.00404581116522583
    n_steps: 4096
    batch_size: 128
    n_epochs: 10
    gamma: 0.9
    gae_lambda: 0.95
    clip_range: 0.3
    ent_coef: 0.07397526150453043
    vf_coef: 0.701302551970597
    max_grad_norm: 0.5
    pi_arch:
    - 32
    - 32
    vf_arch:
    - 32
    - 32
