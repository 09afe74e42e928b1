"""The sorting plant: one batch-first simulation core and its Gymnasium view.

`import envs` registers `SortingPlant-v0` (100-step episodes, truncated at the horizon).
The plant's names below are imported when first used, so that `import envs.settings` (every
settings class and the command line's help) does not compile or load numba.
"""

import importlib
from typing import TYPE_CHECKING

import gymnasium

if TYPE_CHECKING:  # what type checkers and the API reference see; at run time __getattr__ imports them
    from envs.core import Rollout, Trace, simulate
    from envs.env import SortingPlantEnv, observation_bounds
    from envs.params import CONTAINERS, MATERIALS, OBS_SIZE, PlantParams

ENV_ID = "SortingPlant-v0"
"""The Gymnasium id of the plant: `gymnasium.make(ENV_ID)` after `import envs`."""
HORIZON = 100
"""Steps of an episode of `SortingPlant-v0`, after which it is truncated (the paper's 100)."""

if ENV_ID not in gymnasium.registry:
    gymnasium.register(id=ENV_ID, entry_point="envs.env:SortingPlantEnv", max_episode_steps=HORIZON)

# The public names defined in a submodule, by the submodule that holds them.
_LAZY = {
    "Rollout": "envs.core",
    "Trace": "envs.core",
    "simulate": "envs.core",
    "SortingPlantEnv": "envs.env",
    "observation_bounds": "envs.env",
    "CONTAINERS": "envs.params",
    "MATERIALS": "envs.params",
    "OBS_SIZE": "envs.params",
    "PlantParams": "envs.params",
}

__all__ = [
    "CONTAINERS",
    "ENV_ID",
    "HORIZON",
    "MATERIALS",
    "OBS_SIZE",
    "PlantParams",
    "Rollout",
    "SortingPlantEnv",
    "Trace",
    "observation_bounds",
    "simulate",
]


def __getattr__(name: str):
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'envs' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *__all__})
