# Best dqnrb settings of this study (trial cd80fb97: mean 34.1737 of 3 new training runs).
train:
  dqn:
    learning_rate: 0.00048631893324703126
    batch_size: 64
    buffer_size: 1000000
    learning_starts: 1000
    train_freq: 4
    gradient_steps: 1
    target_update_interval: 15000
    exploration_fraction: 0.24749855207378527
    exploration_final_eps: 0.1456098972940223
    gamma: 0.98
    max_grad_norm: 20.0
    net_arch:
    - 256
    - 256
