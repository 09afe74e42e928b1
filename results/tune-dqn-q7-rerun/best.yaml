# Best dqn settings of this study (trial 9dd7dc9c: mean 33.5390 of 3 new training runs).
train:
  dqn:
    learning_rate: 0.0009749056988143524
    batch_size: 64
    buffer_size: 500000
    learning_starts: 1000
    train_freq: 4
    gradient_steps: 1
    target_update_interval: 15000
    exploration_fraction: 0.30922470769343297
    exploration_final_eps: 0.05066064375893092
    gamma: 0.999
    max_grad_norm: 5.0
    net_arch:
    - 256
    - 256
