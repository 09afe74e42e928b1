"""The exact best action sequence of a short horizon, by depth-first search over prefixes.

Each node of the binary tree of prefixes is one plant-step from its parent's snapshotted
state, so a search costs about 2^(T+1) plant-steps instead of T * 2^T. The sensor mode of
step t only sets the accuracy that sorts at step t + 2, so the last two choices cannot
change the return within the horizon: only mode 0 is explored there, which quarters the
tree without changing the result (ties go to the first sequence in lexicographic order,
0 before 1, as in plain enumeration).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numba
import numpy as np

from envs import core
from envs.params import PlantParams
from envs.settings import InputError
from workloads.progress import tracked

# Prefix length enumerated in Python (one progress-bar tick each) when the tree is large.
_SPLIT_ABOVE = 16


@dataclass(frozen=True)
class SearchResult:
    """best_actions (T,) int8 and best_return; plant_steps is the number of tree nodes simulated."""

    best_actions: np.ndarray
    best_return: float
    plant_steps: int
    wall_s: float


@numba.njit(cache=True)
def _search_subtree(
    sort_true,
    sort_false,
    sort_residue,
    t_start,
    horizon,
    root_state,
    root_quality,
    root_return,
    best_return,
    best_suffix,
    thresholds,
    bale_size,
    press_time,
):
    """Depth-first search below a plant that has done t_start steps; returns (best, plant-steps).

    best_suffix receives the actions t_start.. of the first sequence strictly better than
    `best_return` that has the highest return, and is left alone when none is better.
    """
    depth_max = horizon - t_start
    states = np.empty((depth_max + 1, root_state.shape[0]), dtype=np.int64)
    qualities = np.empty((depth_max + 1, 2))
    returns = np.empty(depth_max + 1)
    choice = np.full(depth_max + 1, -1, dtype=np.int64)
    events = np.empty((3, 3))
    terms = np.empty((2, 4))
    states[0] = root_state
    qualities[0] = root_quality
    returns[0] = root_return
    plant_steps = 0
    depth = 0
    while depth >= 0:
        if depth == depth_max:
            if returns[depth] > best_return:
                best_return = returns[depth]
                best_suffix[:] = choice[:depth_max]
            depth -= 1
            continue
        t = t_start + depth
        last_choice = 0 if t >= horizon - 2 else 1
        action = choice[depth] + 1
        if action > last_choice:
            choice[depth] = -1
            depth -= 1
            continue
        choice[depth] = action
        states[depth + 1] = states[depth]
        qualities[depth + 1] = qualities[depth]
        reward = core.step_plant(
            sort_true,
            sort_false,
            sort_residue,
            t,
            action,
            states[depth + 1],
            qualities[depth + 1],
            thresholds,
            bale_size,
            press_time,
            events,
            terms,
        )
        returns[depth + 1] = returns[depth] + reward
        plant_steps += 1
        depth += 1
    return best_return, plant_steps


def best_sequence(
    scenario_seed: int, horizon: int, params: PlantParams | None = None, progress: bool | None = None
) -> SearchResult:
    """The exact best sequence of `horizon` steps on a scenario (ties: lexicographically first).

    Above 16 steps the first T - 16 choices are enumerated in Python with a progress bar
    (shown when `progress` is True, or None and the search is long).
    """
    if horizon < 1:
        raise InputError(f"horizon must be at least 1, got {horizon}")
    if horizon > 30:
        raise InputError(f"exhaustive search over {horizon} steps visits 2^{horizon} sequences; use at most 30")
    params = params if params is not None else PlantParams()
    started = time.perf_counter()
    scenario = core.scenario_for(scenario_seed, params, horizon)
    tables = (scenario.sort_true, scenario.sort_false, scenario.sort_residue)
    thresholds = np.asarray(params.thresholds)
    split = max(0, horizon - _SPLIT_ABOVE)
    # Prefix choices at steps >= horizon - 2 are irrelevant, as in the search itself.
    free = min(split, max(horizon - 2, 0))
    prefixes = np.array(
        [[(p >> (free - 1 - i)) & 1 if i < free else 0 for i in range(split)] for p in range(2**free)], dtype=np.int64
    ).reshape(2**free, split)
    show = progress if progress is not None else horizon >= 22
    best_return, best_actions, plant_steps = -np.inf, np.zeros(horizon, dtype=np.int8), 0
    for prefix in tracked(prefixes, f"exhaustive T={horizon}", "subtrees", enabled=show):
        states, qualities = core.initial_state(1)
        rewards = np.empty((1, split))
        returns = np.zeros(1)
        core.simulate_batch(
            *tables,
            scenario.batches,
            scenario.acc,
            0,
            prefix[None, :],
            states,
            qualities,
            thresholds,
            params.bale_size,
            params.press_time,
            rewards,
            returns,
            core.NO_OBSERVATIONS,
            core.NO_TRACE_STATES,
            core.NO_TRACE_EVENTS,
        )
        plant_steps += split
        suffix = np.zeros(horizon - split, dtype=np.int64)
        found, steps = _search_subtree(
            *tables,
            split,
            horizon,
            states[0],
            qualities[0],
            returns[0],
            best_return,
            suffix,
            thresholds,
            params.bale_size,
            params.press_time,
        )
        plant_steps += steps
        if found > best_return:
            best_return = found
            best_actions = np.concatenate([prefix, suffix]).astype(np.int8)
    return SearchResult(best_actions, float(best_return), plant_steps, time.perf_counter() - started)
