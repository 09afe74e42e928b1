"""Plants on many scenario seeds stepped together: plant p runs on its own scenario p.

The core (`envs.core`) advances many plants on one scenario; evaluating an agent needs one
plant on each of many scenarios, each step decided by one batched `predict` over all of
them. `SeedLockstep` stacks the frozen scenarios of its seeds and steps every plant with the
core's own `step_plant` and `observe`, so plant p sees exactly what the Gymnasium view
(`SortingPlantEnv.reset(seed=seeds[p])`, then `step`) shows for the same actions.
"""

from __future__ import annotations

from collections.abc import Sequence

import numba
import numpy as np

from envs import core
from envs.params import N_MATERIALS, OBS_SIZE, PlantParams
from envs.scenario import get_scenario
from envs.settings import InputError


@numba.njit(cache=True)
def observe_each(batches, acc, steps_done, states, thresholds, observations):
    """observations[p] of plant p after `steps_done` steps on scenario p (arrays stacked over plants)."""
    for p in range(states.shape[0]):
        core.observe(batches[p], acc[p], steps_done, states[p], thresholds, observations[p])


@numba.njit(cache=True)
def step_each(
    sort_true,
    sort_false,
    sort_residue,
    batches,
    acc,
    t,
    actions,
    states,
    qualities,
    thresholds,
    bale_size,
    press_time,
    rewards,
    observations,
):
    """Step t of plant p on scenario p with actions[p], for every p: rewards[p] and the
    observation after the step, observations[p]. Scenario arrays are stacked over plants,
    (P, T, ...); states (P, STATE_SIZE) and qualities (P, 2) are updated in place."""
    events = np.empty((3, 3))
    terms = np.empty((2, N_MATERIALS))
    for p in range(actions.shape[0]):
        rewards[p] = core.env_step(
            sort_true[p],
            sort_false[p],
            sort_residue[p],
            batches[p],
            acc[p],
            t,
            actions[p],
            states[p],
            qualities[p],
            thresholds,
            bale_size,
            press_time,
            events,
            terms,
            observations[p],
        )


class SeedLockstep:
    """One plant on each of `seeds`, reset on construction and stepped together for at most
    `steps` steps. Memory: about 25 kB a seed for 100 steps (the stacked scenarios)."""

    def __init__(self, seeds: Sequence[int], steps: int, params: PlantParams | None = None) -> None:
        if isinstance(steps, bool) or not isinstance(steps, (int, np.integer)) or steps < 1:
            raise InputError(f"steps must be a whole number of at least 1, got {steps!r}")
        self.params = params if params is not None else PlantParams()
        self.seeds = [int(s) for s in seeds]
        if not self.seeds:
            raise InputError("seeds must name at least one scenario seed")
        self.steps = int(steps)
        scenarios = [get_scenario(s, self.params.sorting_noise, self.steps) for s in self.seeds]

        def stack(name: str) -> np.ndarray:
            return np.ascontiguousarray(np.stack([getattr(s, name)[: self.steps] for s in scenarios]))

        self._sort_true, self._sort_false = stack("sort_true"), stack("sort_false")
        self._sort_residue, self._batches, self._acc = stack("sort_residue"), stack("batches"), stack("acc")
        self._thresholds = np.asarray(self.params.thresholds, dtype=np.float64)
        self._states, self._qualities = core.initial_state(len(self.seeds))
        self.t = 0

    def observe(self) -> np.ndarray:
        """(P, 33) float32: every plant's observation now."""
        observations = np.empty((len(self.seeds), OBS_SIZE), dtype=np.float32)
        observe_each(self._batches, self._acc, self.t, self._states, self._thresholds, observations)
        return observations

    def step(self, actions) -> tuple[np.ndarray, np.ndarray]:
        """Plant p takes actions[p] (0 or 1): (observations (P, 33) float32 after the step,
        rewards (P,) float64). InputError for a wrong shape, an action outside {0, 1} or a
        step past `steps`."""
        if self.t >= self.steps:
            raise InputError(f"the plants have run their {self.steps} steps; build a SeedLockstep with more")
        actions = core.validate_actions(np.asarray(actions).reshape(1, -1))[0]
        if actions.shape[0] != len(self.seeds):
            raise InputError(f"actions: expected one for each of {len(self.seeds)} plants, got {actions.shape[0]}")
        observations = np.empty((len(self.seeds), OBS_SIZE), dtype=np.float32)
        rewards = np.empty(len(self.seeds))
        p = self.params
        step_each(
            self._sort_true,
            self._sort_false,
            self._sort_residue,
            self._batches,
            self._acc,
            self.t,
            actions,
            self._states,
            self._qualities,
            self._thresholds,
            p.bale_size,
            p.press_time,
            rewards,
            observations,
        )
        self.t += 1
        return observations, rewards
