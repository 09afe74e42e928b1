"""The learners on stable-baselines3 (the reference backend): DQN, DQNRB, PPO and PPOBC
(`dqn_ppo`), the DQN learners that keep their demonstrations (`demo_dqn`: dqn_sym, dqfd) and
PPO from BC with a KL leash (`ppo_kl`), each beside its light `<family>_settings`."""
