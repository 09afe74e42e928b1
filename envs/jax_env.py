"""The JAX plant behind gymnax's `Environment` interface (gymnax 0.0.9: `step` returns
`(obs, state, reward, done, info)` and resets a finished episode by itself).

Episodes are those of `SortingPlant-v0`: `max_steps_in_episode` steps (100), then a
truncation, or a termination under `horizon_as_termination`; `info` says which
(`terminated`, `truncated`), with `discount` 0 only on a termination, and names the
scenario seed. Every reset draws the scenario from the training seed pool, as the
Gymnasium environment does with a `seed_pool`.
"""

from __future__ import annotations

from collections.abc import Sequence

import jax
import jax.numpy as jnp
from gymnax.environments import environment, spaces

from envs import jax_plant
from envs.env import observation_bounds
from envs.params import OBS_SIZE, PlantParams

# The public API (docs/reference/api-*.md renders it from the docstrings).
__all__ = [
    "EnvParams",
    "EnvState",
    "SortingPlantJax",
]


EnvState = jax_plant.EnvState
"""The plant's state in an episode, a pytree (`envs.jax_plant.EnvState`)."""
EnvParams = jax_plant.EnvParams
"""The plant's parameters and the pool of scenarios, a pytree (`envs.jax_plant.EnvParams`)."""


class SortingPlantJax(environment.Environment):
    """The sorting plant (shared/SPEC-environment.md) as a gymnax environment.

    `seed_pool`: the scenario seeds episodes are drawn from; `params`: plant parameters
    (thresholds of two decimals); `horizon`: steps per episode; `horizon_as_termination`:
    report the horizon as a termination (the published code) instead of a truncation.
    The scenarios live in `default_params`; pass them to `reset` and `step` explicitly, so
    that a jitted program takes them as an argument rather than as constants.
    """

    def __init__(
        self,
        seed_pool: Sequence[int],
        params: PlantParams | None = None,
        horizon: int = jax_plant.HORIZON,
        horizon_as_termination: bool = False,
    ) -> None:
        super().__init__()
        self.plant_params = params if params is not None else PlantParams()
        self._env_params = jax_plant.make_env_params(seed_pool, self.plant_params, horizon, horizon_as_termination)

    @property
    def default_params(self) -> EnvParams:
        return self._env_params

    def step_env(self, key: jax.Array, state: EnvState, action, params: EnvParams):
        del key  # the scenario is frozen: the step draws nothing
        obs, state, reward, terminated, truncated = jax_plant.step(state, action, params)
        info = {
            "terminated": terminated,
            "truncated": truncated,
            "discount": jnp.where(terminated, 0.0, 1.0).astype(jnp.float32),
            "scenario_seed": params.seeds[state.scenario],
        }
        return obs, state, reward, terminated | truncated, info

    def reset_env(self, key: jax.Array, params: EnvParams):
        return jax_plant.reset(key, params)

    def get_obs(self, state: EnvState, params: EnvParams | None = None, key=None) -> jax.Array:
        return jax_plant.observe(state, params if params is not None else self.default_params)

    def is_terminal(self, state: EnvState, params: EnvParams) -> jax.Array:
        return (state.time >= params.max_steps_in_episode) & params.horizon_as_termination

    @property
    def name(self) -> str:
        return "SortingPlant-jax"

    @property
    def num_actions(self) -> int:
        return 2

    def action_space(self, params: EnvParams | None = None) -> spaces.Discrete:
        """The sensor mode: 0 boosts A and C, 1 boosts B and D."""
        return spaces.Discrete(2)

    def observation_space(self, params: EnvParams | None = None) -> spaces.Box:
        """The 33 values with the Gymnasium environment's bounds (envs.env.observation_bounds)."""
        low, high = observation_bounds(self.plant_params)
        return spaces.Box(jnp.asarray(low), jnp.asarray(high), (OBS_SIZE,), jnp.float32)
