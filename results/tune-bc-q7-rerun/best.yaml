# Best bc settings of this study (trial adaa8083: mean 27.8333 of 3 new training runs).
train:
  bc:
    epochs: 25
    batch_size: 256
    learning_rate: 0.005495716186411619
    ent_weight: 0.0821246192225687
    l2_weight: 0.0
