"""The compiled backend, declared once: the whole training loop of a learner, plant included,
compiled with JAX (PureJaxRL's pattern) with stable-baselines3 2.2's semantics.

Its learners are the paper's reinforcement learners (dqn and dqnrb on `dqn`, ppo and ppobc
on `ppo`, in this folder), trained as a run by `training`; a run's artifact is its kept parameters as
named arrays (`JAX_PARAMS_FILE`), read back by `loading.load_compiled_agent` (in this folder). A light module:
it imports neither JAX nor torch, and names its train functions and its loader by
"module:function".
"""

from __future__ import annotations

from workloads.learners import registry
from workloads.run_layout import JAX_PARAMS_FILE

COMPILED = registry.register_backend(
    registry.BackendSpec(
        name="jax",
        summary="the whole training loop compiled",
        loader="workloads.learners.compiled.loading:load_compiled_agent",
        trains={
            "dqn": "workloads.learners.compiled.training:train_dqn",
            "dqnrb": "workloads.learners.compiled.training:train_dqnrb",
            "ppo": "workloads.learners.compiled.training:train_ppo",
            "ppobc": "workloads.learners.compiled.training:train_ppobc",
        },
        artifact=JAX_PARAMS_FILE,
    )
)
"""The compiled backend's declaration."""
