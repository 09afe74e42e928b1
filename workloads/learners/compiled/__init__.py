"""The compiled backend: a learner's whole training loop, plant included, compiled with JAX
(PureJaxRL's pattern) with stable-baselines3 2.2's semantics. `backend` declares it;
`arrays` is what its learners share (`CompiledLearner`, `JaxAgent`); `ppo` and `dqn` are the
algorithms; `training` runs them through the lifecycle."""
