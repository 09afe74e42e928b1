"""The learners, in one folder per what they run on, one file per family, each beside a light
`<family>_settings` module that declares its settings classes and registers its
`LearnerSpec` in `registry`, the one place a learner or a backend is named:

- `shared/`: what every learner and backend uses: the train settings, the training job, the
  lifecycle of one run, keep-best, checkpoints, and loading a run directory as an agent;
- `sb3/`: the learners on stable-baselines3 (the reference backend): `dqn_ppo` (DQN, DQN
  with a preloaded replay buffer, PPO and PPO from BC: the paper), `demo_dqn` (DQN that
  keeps its demonstrations: dqn_sym, dqfd), `ppo_kl` (PPO from BC with a KL leash);
- `torch_only/`: the learners in torch alone, on imitation's policy: `bc` (the paper) and
  `bcpi` (BC and policy iteration on branched rollouts);
- `compiled/`: the compiled backend (`backend`, its declaration), its learners' shared base
  (`arrays`), PPO and DQN compiled in JAX (`ppo`, `dqn`) and their training (`training`).

Importing this package registers every learner, the paper's five first, then every backend
beyond the reference one (`compiled.backend`), and imports none of their code: a spec names
its train functions, imported (with torch, stable-baselines3 or JAX) when the learner trains.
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

# The module names of before the folders, for one release (moved.py).
from workloads.learners.moved import keep_old_names

# isort: on
from workloads.learners.registry import LearnerSpec, get, names, paper_learners, register, registered, specs

keep_old_names()

__all__ = ["LearnerSpec", "get", "names", "paper_learners", "register", "registered", "specs"]
