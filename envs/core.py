"""The one simulation core: N plants on one frozen scenario, advanced in lockstep.

Why numba: a plant-step is a handful of integer updates and four two-decimal roundings, and
the GA, the exhaustive search and the Gymnasium environment all need it in tight loops over
plants and steps. Compiled loops run it in tens of nanoseconds without temporary arrays;
vectorised NumPy would allocate per step and could not express the depth-first search.

The dynamics are written once, in `step_plant` and `observe`; every view (the batched
`simulate`, the Gymnasium environment, the exhaustive search) calls them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from envs import compile_cache  # noqa: F401  (in place before the njit(cache=True) functions below)
from envs.params import (
    INITIAL_ACCURACY,
    INITIAL_BATCH_UNITS,
    N_MATERIALS,
    OBS_SIZE,
    PlantParams,
    make_params,
)
from envs.scenario import Scenario, get_scenario
from envs.settings import InputError

# Layout of a plant's integer state row.
TRUE = 0  # true_k of containers A-D: columns 0..3
FALSE = 4  # false_k of containers A-D: columns 4..7
RESIDUE = 8  # units in container E
TIMER = 9  # timers of press 1 and 2: columns 9, 10
PRESS_MATERIAL = 11  # container a press holds (0..4), -1 when idle: columns 11, 12
PRESS_AMOUNT = 13  # units a press holds: columns 13, 14
PREVIOUS_MODE = 15  # sensor mode chosen at the previous step (-1 before the first)
MODE_BEFORE = 16  # sensor mode chosen two steps before (-1 before the second)
STATE_SIZE = 17
# Layout of a step's event record, rows 0 and 1 for presses 1 and 2 finishing
# (material, amount, quality), row 2 for a press starting (container, press, amount).
EVENT_STARTED = 2
NO_EVENT = -1.0


@numba.njit(cache=True)
def _two_product(a, b):
    """a * b as an unevaluated sum hi + lo, exactly (Dekker)."""
    hi = a * b
    split = 134217729.0  # 2**27 + 1
    c = split * a
    a_hi = c - (c - a)
    a_lo = a - a_hi
    c = split * b
    b_hi = c - (c - b)
    b_lo = b - b_hi
    lo = ((a_hi * b_hi - hi) + a_hi * b_lo + a_lo * b_hi) + a_lo * b_lo
    return hi, lo


@numba.njit(cache=True)
def round2(x):
    """Python's `round(x, 2)` exactly: the double nearest the decimal x rounded half to even."""
    scaled = x * 100.0
    k = np.rint(scaled)
    # scaled is within an ulp of the exact x*100, so rint is right unless scaled is near a half.
    if abs(abs(scaled - k) - 0.5) > 1e-7:
        result = k / 100.0
    else:
        result = _round2_exact(x)
    if result == 0.0:
        return np.copysign(0.0, x)
    return result


@numba.njit(cache=True)
def _round2_exact(x):
    """round(x, 2) decided on the exact value of x*100 (near-ties)."""
    hi, lo = _two_product(x, 100.0)
    k = np.floor(hi)
    if hi == k and lo < 0.0:
        k -= 1.0
    # Sign of (exact x*100 - k - 0.5); (hi - k) - 0.5 is exact where the sign is in doubt.
    above_half = ((hi - k) - 0.5) + lo
    if above_half > 0.0 or (above_half == 0.0 and k % 2.0 != 0.0):
        k += 1.0
    return k / 100.0


@numba.njit(cache=True)
def purity(true_units, false_units, threshold):
    """Container purity rounded to two decimals; the threshold when the container is empty."""
    total = true_units + false_units
    if total == 0:
        return threshold
    return round2(true_units / total)


@numba.njit(cache=True)
def step_plant(
    sort_true,
    sort_false,
    sort_residue,
    t,
    action,
    state,
    quality,
    thresholds,
    bale_size,
    press_time,
    events,
    terms,
):
    """Advance one plant by step t (spec, "One step") and return the reward.

    state (STATE_SIZE,) int64 and quality (2,) float64 are updated in place. events (3, 3)
    receives presses finishing and starting this step; terms (2, 4) the purities and the
    reward terms d_k of containers A-D.
    """
    option = state[MODE_BEFORE] if t >= 2 else 0
    for k in range(N_MATERIALS):
        state[TRUE + k] += sort_true[t, option, k]
        state[FALSE + k] += sort_false[t, option, k]
    state[RESIDUE] += sort_residue[t, option]
    state[MODE_BEFORE] = state[PREVIOUS_MODE]
    state[PREVIOUS_MODE] = action

    for row in range(3):
        events[row, 0] = NO_EVENT
    for press in range(2):
        if state[TIMER + press] > 0:
            state[TIMER + press] -= 1
            if state[TIMER + press] == 0:
                events[press, 0] = state[PRESS_MATERIAL + press]
                events[press, 1] = state[PRESS_AMOUNT + press]
                events[press, 2] = quality[press]
                state[PRESS_MATERIAL + press] = -1
                state[PRESS_AMOUNT + press] = 0
                quality[press] = 0.0

    fullest = 0
    fullest_volume = state[TRUE] + state[FALSE]
    for k in range(1, N_MATERIALS + 1):
        volume = state[RESIDUE] if k == N_MATERIALS else state[TRUE + k] + state[FALSE + k]
        if volume > fullest_volume:
            fullest = k
            fullest_volume = volume
    if fullest_volume > bale_size:
        for press in range(2):
            if state[TIMER + press] == 0:
                if fullest == N_MATERIALS:
                    quality[press] = 0.0
                    state[RESIDUE] = 0
                else:
                    quality[press] = round2(state[TRUE + fullest] / fullest_volume)
                    state[TRUE + fullest] = 0
                    state[FALSE + fullest] = 0
                state[TIMER + press] = press_time
                state[PRESS_MATERIAL + press] = fullest
                state[PRESS_AMOUNT + press] = fullest_volume
                events[EVENT_STARTED, 0] = fullest
                events[EVENT_STARTED, 1] = press
                events[EVENT_STARTED, 2] = fullest_volume
                break

    total = 0.0
    for k in range(N_MATERIALS):
        p = purity(state[TRUE + k], state[FALSE + k], thresholds[k])
        d = p - thresholds[k]
        if d < 0.0:
            d *= 5.0
        d = round2(d)
        terms[0, k] = p
        terms[1, k] = d
        total += d
    return round2(total)


@numba.njit(cache=True)
def observe(batches, acc, steps_done, state, thresholds, out):
    """Write the 33-value observation of a plant that has done `steps_done` steps into out."""
    for k in range(N_MATERIALS):
        initial = INITIAL_BATCH_UNITS / 1000.0
        out[k] = batches[steps_done - 1, k] / 1000.0 if steps_done >= 1 else initial
        out[4 + k] = batches[steps_done - 2, k] / 1000.0 if steps_done >= 2 else initial
        out[12 + k] = batches[steps_done - 3, k] / 1000.0 if steps_done >= 3 else initial
        if steps_done >= 1:
            out[8 + k] = acc[steps_done - 1, state[PREVIOUS_MODE], k]
        else:
            out[8 + k] = INITIAL_ACCURACY
        if steps_done >= 2:
            out[16 + k] = acc[steps_done - 2, state[MODE_BEFORE], k]
        else:
            out[16 + k] = INITIAL_ACCURACY
        p = purity(state[TRUE + k], state[FALSE + k], thresholds[k])
        out[20 + k] = round2(p - thresholds[k])
        out[24 + 2 * k] = state[TRUE + k] / 1000.0
        out[25 + 2 * k] = state[FALSE + k] / 1000.0
    out[32] = state[RESIDUE] / 1000.0


@numba.njit(cache=True)
def simulate_batch(
    sort_true,
    sort_false,
    sort_residue,
    batches,
    acc,
    t_start,
    actions,
    states,
    qualities,
    thresholds,
    bale_size,
    press_time,
    rewards,
    returns,
    observations,
    trace_states,
    trace_events,
):
    """Run every plant through actions[n, :] from step t_start; observations and traces are
    written only when their arrays are not empty."""
    n_plants, horizon = actions.shape
    record_obs = observations.shape[0] > 0
    record_trace = trace_states.shape[0] > 0
    events = np.empty((3, 3))
    terms = np.empty((2, N_MATERIALS))
    for n in range(n_plants):
        state = states[n]
        quality = qualities[n]
        if record_obs:
            observe(batches, acc, t_start, state, thresholds, observations[n, 0])
        total = returns[n]
        for i in range(horizon):
            t = t_start + i
            reward = step_plant(
                sort_true,
                sort_false,
                sort_residue,
                t,
                actions[n, i],
                state,
                quality,
                thresholds,
                bale_size,
                press_time,
                events,
                terms,
            )
            rewards[n, i] = reward
            total += reward
            if record_obs:
                observe(batches, acc, t + 1, state, thresholds, observations[n, i + 1])
            if record_trace:
                trace_states[n, i] = state
                trace_events[n, i] = events
        returns[n] = total


@numba.njit(cache=True)
def env_step(
    sort_true,
    sort_false,
    sort_residue,
    batches,
    acc,
    t,
    action,
    state,
    quality,
    thresholds,
    bale_size,
    press_time,
    events,
    terms,
    obs,
):
    """One step of one plant followed by its observation (the Gymnasium view's hot path)."""
    reward = step_plant(
        sort_true, sort_false, sort_residue, t, action, state, quality, thresholds, bale_size, press_time, events, terms
    )
    observe(batches, acc, t + 1, state, thresholds, obs)
    return reward


def initial_state(n_plants: int) -> tuple[np.ndarray, np.ndarray]:
    """State rows of n freshly reset plants: empty containers, idle presses, no modes yet."""
    states = np.zeros((n_plants, STATE_SIZE), dtype=np.int64)
    states[:, PRESS_MATERIAL : PRESS_MATERIAL + 2] = -1
    states[:, PREVIOUS_MODE] = -1
    states[:, MODE_BEFORE] = -1
    return states, np.zeros((n_plants, 2))


@dataclass(frozen=True)
class Trace:
    """Per-step plant state after each step, for plots and logs.

    states (N, T, STATE_SIZE) int64 in the layout of this module; events (N, T, 3, 3) with
    rows for press 1 finishing, press 2 finishing (material, amount, quality) and a press
    starting (container, press, amount); -1 in column 0 where nothing happened.
    """

    states: np.ndarray
    events: np.ndarray

    @property
    def containers(self) -> np.ndarray:
        """(N, T, 5) volumes of containers A-E after each step."""
        s = self.states
        volumes = s[:, :, TRUE : TRUE + 4] + s[:, :, FALSE : FALSE + 4]
        return np.concatenate([volumes, s[:, :, RESIDUE : RESIDUE + 1]], axis=2)


@dataclass(frozen=True)
class Rollout:
    """Result of `simulate`: rewards (N, T) float64, returns (N,) float64 (rewards summed in
    step order), observations (N, T+1, 33) float32 when asked, trace when asked."""

    rewards: np.ndarray
    returns: np.ndarray
    observations: np.ndarray | None = None
    trace: Trace | None = None


def validate_actions(actions) -> np.ndarray:
    """Actions as an (N, T) int64 array of sensor modes; ValueError naming a bad entry."""
    array = np.asarray(actions)
    if array.ndim == 1:
        array = array[None, :]
    if array.ndim != 2:
        raise InputError(f"actions must have shape (N, T), got shape {array.shape}")
    if array.size and not np.issubdtype(array.dtype, np.integer) and array.dtype != bool:
        bad = ~np.isin(array, (0, 1))
    else:
        bad = (array != 0) & (array != 1)
    if bad.any():
        n, t = np.argwhere(bad)[0]
        raise InputError(
            f"sensor mode must be 0 (boost A and C) or 1 (boost B and D); "
            f"got {array[n, t].item()!r} for plant {n} at step {t}"
        )
    return np.ascontiguousarray(array, dtype=np.int64)


# Empty outputs for callers of simulate_batch that record no observations or trace (the
# exhaustive search, and simulate when it is not asked for them).
NO_OBSERVATIONS = np.empty((0, 1, OBS_SIZE), dtype=np.float32)
NO_TRACE_STATES = np.empty((0, 1, STATE_SIZE), dtype=np.int64)
NO_TRACE_EVENTS = np.empty((0, 1, 3, 3))


def _run_batch(
    scenario: Scenario,
    t_start: int,
    actions: np.ndarray,
    states: np.ndarray,
    qualities: np.ndarray,
    params: PlantParams,
    rewards: np.ndarray,
    returns: np.ndarray,
    observations: np.ndarray = NO_OBSERVATIONS,
    trace_states: np.ndarray = NO_TRACE_STATES,
    trace_events: np.ndarray = NO_TRACE_EVENTS,
) -> None:
    simulate_batch(
        scenario.sort_true,
        scenario.sort_false,
        scenario.sort_residue,
        scenario.batches,
        scenario.acc,
        t_start,
        actions,
        states,
        qualities,
        np.asarray(params.thresholds),
        params.bale_size,
        params.press_time,
        rewards,
        returns,
        observations,
        trace_states,
        trace_events,
    )


def scenario_for(scenario_seed: int, params: PlantParams, steps: int) -> Scenario:
    return get_scenario(scenario_seed, params.sorting_noise, steps)


def simulate(
    scenario_seed: int,
    actions,
    *,
    observations: bool = False,
    trace: bool = False,
    params: PlantParams | None = None,
    **plant_params,
) -> Rollout:
    """Simulate N plants on scenario `scenario_seed`, plant n taking actions[n, t] at step t.

    actions: (N, T) of 0/1 (a 1-D sequence is one plant). Plant parameters come from
    `params` and keyword overrides (sorting_noise, bale_size, press_time, thresholds).
    Raises ValueError for an action outside {0, 1}.
    """
    params = make_params(params, **plant_params)
    actions = validate_actions(actions)
    n_plants, horizon = actions.shape
    scenario = scenario_for(scenario_seed, params, horizon)
    states, qualities = initial_state(n_plants)
    rewards = np.empty((n_plants, horizon))
    returns = np.zeros(n_plants)
    obs = np.empty((n_plants, horizon + 1, OBS_SIZE), dtype=np.float32) if observations else NO_OBSERVATIONS
    if trace:
        trace_states = np.empty((n_plants, horizon, STATE_SIZE), dtype=np.int64)
        trace_events = np.empty((n_plants, horizon, 3, 3))
    else:
        trace_states, trace_events = NO_TRACE_STATES, NO_TRACE_EVENTS
    _run_batch(scenario, 0, actions, states, qualities, params, rewards, returns, obs, trace_states, trace_events)
    return Rollout(
        rewards=rewards,
        returns=returns,
        observations=obs if observations else None,
        trace=Trace(trace_states, trace_events) if trace else None,
    )


def advance(
    scenario: Scenario,
    t_start: int,
    actions: np.ndarray,
    states: np.ndarray,
    qualities: np.ndarray,
    returns: np.ndarray,
    observations: np.ndarray,
    params: PlantParams,
) -> None:
    """Advance plants in place from step t_start through actions (N, k) int64 on `scenario`
    (built for at least t_start + k steps): states (N, STATE_SIZE) and qualities (N, 2) are
    the plants' state rows (see `initial_state`), rewards are added to returns (N,), and
    observations (N, k + 1, 33) float32 receive the observation before and after each step.
    Rows of views work, so a caller can advance a slice of its plants."""
    n_plants, steps = actions.shape
    _run_batch(
        scenario, t_start, actions, states, qualities, params, np.empty((n_plants, steps)), returns, observations
    )
