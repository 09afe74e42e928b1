"""The sorting plant: one batch-first simulation core and its Gymnasium view.

`import envs` registers `SortingPlant-v0` (100-step episodes, truncated at the horizon).
"""

import gymnasium

# First: the shared cache of compiled code must be in place before the plant's functions are defined.
from envs import compile_cache  # noqa: F401
from envs.core import Rollout, Trace, simulate
from envs.env import SortingPlantEnv, observation_bounds
from envs.params import CONTAINERS, MATERIALS, OBS_SIZE, PlantParams

ENV_ID = "SortingPlant-v0"
HORIZON = 100

if ENV_ID not in gymnasium.registry:
    gymnasium.register(id=ENV_ID, entry_point="envs.env:SortingPlantEnv", max_episode_steps=HORIZON)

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
