"""The learners, one file per family, each beside a light `<family>_settings` module that
declares its settings classes and registers its `LearnerSpec` in `registry`.

- `bc`: behavioural cloning (the paper); `sb3`: DQN, DQN with a preloaded replay buffer,
  PPO and PPO from BC (the paper); `demo_dqn`: DQN that keeps its demonstrations (dqn_sym,
  dqfd); `ppo_kl`: PPO from BC with a KL leash; `bcpi`: BC and policy iteration on branched
  rollouts (beyond the paper).
- `common`: the train settings and job, and the shared evaluate-and-keep-the-best helper;
  `loading`: a run directory as an agent.

Importing this package registers every learner, the paper's five first, then every backend
beyond the reference one (`jax_backend`: the compiled one), and imports none of their code: a
spec names its train functions, imported (with torch, stable-baselines3 or JAX) when the
learner trains.
"""

# isort: off
# Registration order is the order of the registry (training, the report, the command line):
# the paper's five first.
from workloads.learners.torch_only import bc_settings  # noqa: F401
from workloads.learners.sb3 import dqn_ppo_settings  # noqa: F401
from workloads.learners.sb3 import demo_dqn_settings, ppo_kl_settings  # noqa: F401
from workloads.learners.torch_only import bcpi_settings  # noqa: F401

# Backends beyond the reference one, after the learners they train.
from workloads.learners.compiled import backend as compiled_backend  # noqa: F401

# isort: on
from workloads.learners.registry import LearnerSpec, get, names, paper_learners, register, registered, specs

__all__ = ["LearnerSpec", "get", "names", "paper_learners", "register", "registered", "specs"]
