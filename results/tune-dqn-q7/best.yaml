# Best dqn settings of this study (trial 52d9fb73: mean 34.2247 of 3 new training runs).
train:
  dqn:
    learning_rate: 0.001240416523685861
    batch_size: 128
    buffer_size: 1000000
    learning_starts: 1000
    train_freq: 8
    gradient_steps: 1
    target_update_interval: 20000
    exploration_fraction: 0.3425594625636852
    exploration_final_eps: 0.03879917680746594
    gamma: 0.9
    max_grad_norm: 5.0
    net_arch:
    - 256
    - 256
