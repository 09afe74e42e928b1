"""The learners written in torch alone, on imitation's policy (a state dict is their
artifact): behavioural cloning (`bc`) and BC then policy iteration on branched rollouts
(`bcpi`), each beside its light `<family>_settings`."""
