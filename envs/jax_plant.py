"""The plant's step in JAX: the core's dynamics (shared/SPEC-environment.md) as pure functions.

This is the second implementation of the spec, for learners whose whole training loop
compiles into one program (PureJaxRL's pattern). The numba core (envs/core.py) stays the
authority; tests/test_jax_plant.py holds this twin to it step for step.

What makes the twin exact:

- Scenarios are computed on the host by envs.scenario, the code the core runs on, and handed
  to JAX as arrays (`make_env_params`): a seed means the same plant everywhere. The step only
  does the container bookkeeping, with the core's state layout (envs.core.TRUE ...
  MODE_BEFORE) in int32.
- int32 cannot overflow: every count is at most the units held by the plant, below
  500 press_time + 5 bale_size + 100 (envs.env.observation_bounds), so below 1.01e7 with the
  largest parameters (envs.params.MAX_PRESS_TIME, MAX_BALE_SIZE); the largest intermediate,
  100 true_k in the purity rounding, stays below 1.01e9 < 2**31.
- Purities are rounded in integer arithmetic: `round(true/n, 2)` is `k/100` with `k` the
  nearest integer to 100 true/n. On an exact tie (100 true/n = k + 1/2) Python's `round`
  decides on the double nearest true/n, which is above or below the tie; the 100 possible tie
  values are looked up in `TIE_ROUNDS_UP`, made with Python's `round` itself.
- With thresholds of two decimals (checked), every reward term and purity term is a whole
  number of hundredths; their float values are looked up in tables made on the host from the
  core's float64 value. Rewards are the float32 nearest the core's float64 reward, down to the
  sign of a zero reward, which the core's float64 sum of the four terms decides: it is looked
  up by the purities of containers A-C (`negative_zero_rewards`, the purity of D follows).
- Counts / 1000 are computed as the float32 nearest the exact quotient in integer arithmetic
  (`thousandths`), not by dividing: XLA rewrites a division by a constant into a
  multiplication by its rounded reciprocal, which is off by an ulp for about half the counts.

Batched use: every function here works on one plant; `jax.vmap` them over states (and, for
different plant parameters, over params).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from envs import jax_runtime
from envs.core import (
    FALSE,
    MODE_BEFORE,
    PRESS_AMOUNT,
    PRESS_MATERIAL,
    PREVIOUS_MODE,
    RESIDUE,
    TIMER,
    TRUE,
    initial_state,
)
from envs.params import INITIAL_ACCURACY, INITIAL_BATCH_UNITS, N_MATERIALS, OBS_SIZE, PlantParams
from envs.scenario import get_scenario
from envs.settings import InputError

# XLA reads its flags when the first computation starts its backend, not at `import jax`.
jax_runtime.configure()

HORIZON = 100
"""Steps in an episode of the registered environment (envs.HORIZON)."""

TIE_ROUNDS_UP = np.array([round((2 * k + 1) / 200, 2) > (2 * k + 1) / 200 for k in range(100)])
"""TIE_ROUNDS_UP[k]: whether Python's round(q, 2) rounds q = (k + 1/2) / 100 up (the double
nearest q is above it) or down; q is the exact value of true/n on a tie."""
PURITY_TERM_MIN = -100
PURITY_TERM_VALUES = np.array([j / 100 for j in range(PURITY_TERM_MIN, 101)], dtype=np.float32)
"""The observation's purity term round(p_k - threshold_k, 2) = j/100 as float32, at j - PURITY_TERM_MIN."""
REWARD_MIN = -2000
REWARD_VALUES = np.array([s / 100 for s in range(REWARD_MIN, 401)], dtype=np.float32)
"""A reward of s hundredths (four terms, each from -500 to 100) as float32, at s - REWARD_MIN."""
INITIAL_BATCH_VALUE = np.float32(INITIAL_BATCH_UNITS / 1000.0)
INITIAL_ACCURACY_VALUE = np.float32(INITIAL_ACCURACY)
ODD_PART_OF_1000 = 125
"""1000 = 125 * 2**3: thousandths divide by 125 in integers and scale by 2**-3 exactly."""


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class EnvState:
    """One plant between steps.

    time: steps done in the episode (int32 scalar); scenario: index of the scenario in the
    pool of `EnvParams` (int32 scalar); plant: the core's state row (STATE_SIZE,) int32 in the
    layout of envs.core; press_quality: quality of each press's load in hundredths (2,) int32
    (the core's quality times 100).
    """

    time: jax.Array
    scenario: jax.Array
    plant: jax.Array
    press_quality: jax.Array


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class EnvParams:
    """Plant parameters and the frozen scenarios of a seed pool, P seeds of T steps each.

    seeds (P,) int32: the scenario seeds; sort_true, sort_false (P, T, 2, 4) and sort_residue
    (P, T, 2) int32: what sorting at step t adds to containers A-D and E when the accuracy was
    set by mode m (envs.scenario.Scenario); batch_values (P, T, 4) float32: the input batch of
    step t / 1000; accuracy_values (P, T, 2, 4) float32: the belt accuracy of step t under mode
    m; thresholds (4,) int32 in hundredths; negative_zero_reward: `negative_zero_rewards` of the
    thresholds (bits, uint8); bale_size, press_time int32; max_steps_in_episode:
    the horizon (at most T); horizon_as_termination: whether the horizon ends an episode as a
    termination (the published code) rather than a truncation.
    """

    seeds: jax.Array
    sort_true: jax.Array
    sort_false: jax.Array
    sort_residue: jax.Array
    batch_values: jax.Array
    accuracy_values: jax.Array
    thresholds: jax.Array
    negative_zero_reward: jax.Array
    bale_size: jax.Array
    press_time: jax.Array
    max_steps_in_episode: jax.Array
    horizon_as_termination: jax.Array


def threshold_hundredths(params: PlantParams) -> np.ndarray:
    """The thresholds as whole hundredths; InputError when one has more than two decimals
    (then the reward's roundings are not whole hundredths and this twin would not be exact)."""
    hundredths = np.array([round(x * 100) for x in params.thresholds], dtype=np.int32)
    for letter, threshold, k in zip("ABCD", params.thresholds, hundredths, strict=True):
        if k / 100 != threshold:
            raise InputError(
                f"thresholds: the JAX plant needs purities with at most two decimals, got {threshold!r} "
                f"for container {letter}; use the numba core (envs.simulate) for other thresholds"
            )
    return hundredths


def negative_zero_rewards(thresholds: np.ndarray) -> np.ndarray:
    """Bit (p_A * 101 + p_B) * 101 + p_C (purities in hundredths, bits packed little-endian):
    whether the core's reward is -0.0 when the four reward terms add up to zero hundredths.

    The core adds the terms as float64 in the order A, B, C, D; their rounding errors leave a
    zero sum, or a tiny one that rounds to a signed zero. Computed here with the same float64
    additions, over every purity of A, B and C, with D's term the one that makes the sum zero.
    """
    purity = np.arange(101)

    def term(k: int) -> np.ndarray:
        distance = purity - k
        return np.where(distance < 0, 5 * distance, distance)

    a, b, c = (term(int(k)) for k in thresholds[:3])
    needed = -(a[:, None, None] + b[None, :, None] + c[None, None, :])
    total = ((a / 100)[:, None, None] + (b / 100)[None, :, None]) + (c / 100)[None, None, :]
    total = total + needed / 100
    return np.packbits(np.signbit(total).reshape(-1), bitorder="little")


def make_env_params(
    seed_pool: Sequence[int],
    params: PlantParams | None = None,
    horizon: int = HORIZON,
    horizon_as_termination: bool = False,
) -> EnvParams:
    """EnvParams for episodes of `horizon` steps on the scenarios of `seed_pool`, computed on
    the host by envs.scenario (the same arrays the core steps on).

    Raises InputError for an empty pool, a seed outside [0, 2**31), a horizon below 1 or
    thresholds with more than two decimals.
    """
    params = params if params is not None else PlantParams()
    seeds = [int(s) for s in seed_pool]
    if not seeds or min(seeds) < 0 or max(seeds) >= 2**31:
        raise InputError(
            f"seed_pool must be a non-empty list of whole numbers in [0, 2**31) (int32 in JAX), got {seed_pool!r}"
        )
    if isinstance(horizon, bool) or not isinstance(horizon, int) or horizon < 1:
        raise InputError(f"horizon must be a whole number of at least 1, got {horizon!r}")
    thresholds = threshold_hundredths(params)
    scenarios = [get_scenario(s, params.sorting_noise, horizon) for s in seeds]

    def stack(name: str, dtype) -> jax.Array:
        return jnp.asarray(np.stack([getattr(s, name)[:horizon] for s in scenarios]).astype(dtype))

    batch_values = np.stack([s.batches[:horizon] / 1000.0 for s in scenarios]).astype(np.float32)
    return EnvParams(
        seeds=jnp.asarray(np.array(seeds, dtype=np.int32)),
        sort_true=stack("sort_true", np.int32),
        sort_false=stack("sort_false", np.int32),
        sort_residue=stack("sort_residue", np.int32),
        batch_values=jnp.asarray(batch_values),
        accuracy_values=stack("acc", np.float32),
        thresholds=jnp.asarray(thresholds),
        negative_zero_reward=jnp.asarray(negative_zero_rewards(thresholds)),
        bale_size=jnp.int32(params.bale_size),
        press_time=jnp.int32(params.press_time),
        max_steps_in_episode=jnp.int32(horizon),
        horizon_as_termination=jnp.bool_(horizon_as_termination),
    )


def thousandths(n: jax.Array) -> jax.Array:
    """float32 nearest n / 1000 for int32 0 <= n < 2**24, exactly as float32(n / 1000.0).

    n / 1000 = N / (125 * 2**(s + 3)) with N = n * 2**s chosen so that N / 125 lies in
    [2**23, 2**24): its nearest integer M (125 is odd, so never a tie) is the 24-bit
    significand, and M * 2**-(s + 3) is exact in float32.
    """
    n = jnp.asarray(n, jnp.int32)
    shift = lax.clz(n) - 1  # n << shift has 31 bits: in [2**30, 2**31)
    scaled = lax.shift_left(n, shift)
    too_big = scaled >= ODD_PART_OF_1000 * 2**24
    shift = jnp.where(too_big, shift - 1, shift)
    scaled = jnp.where(too_big, lax.shift_right_logical(scaled, 1), scaled)
    significand = scaled // ODD_PART_OF_1000
    remainder = scaled - significand * ODD_PART_OF_1000
    significand = significand + (2 * remainder > ODD_PART_OF_1000)
    power = lax.bitcast_convert_type(lax.shift_left(127 - (shift + 3), 23), jnp.float32)
    return significand.astype(jnp.float32) * power


def purity_hundredths(true_units: jax.Array, total: jax.Array) -> jax.Array:
    """round(true_units / total, 2) * 100 as int32, exactly as Python's round (total > 0)."""
    scaled = 100 * true_units
    total = jnp.maximum(total, 1)
    k = scaled // total
    twice_remainder = 2 * (scaled - k * total)
    tie_up = jnp.asarray(TIE_ROUNDS_UP)[jnp.clip(k, 0, 99)]
    up = (twice_remainder > total) | ((twice_remainder == total) & tie_up)
    return k + up.astype(jnp.int32)


def _purities(true_units: jax.Array, false_units: jax.Array, thresholds: jax.Array) -> jax.Array:
    """Purity of containers A-D in hundredths; the threshold for an empty container."""
    total = true_units + false_units
    return jnp.where(total == 0, thresholds, purity_hundredths(true_units, total))


def initial_env_state(scenario: jax.Array) -> EnvState:
    """A freshly reset plant (spec, "State") on scenario index `scenario` of the pool."""
    plant, _ = initial_state(1)
    return EnvState(
        time=jnp.int32(0),
        scenario=jnp.asarray(scenario, jnp.int32),
        plant=jnp.asarray(plant[0].astype(np.int32)),
        press_quality=jnp.zeros(2, jnp.int32),
    )


def observe(state: EnvState, params: EnvParams) -> jax.Array:
    """The 33 float32 values of the observation (spec step 8), equal to the core's `observe`."""
    t, s, plant = state.time, state.scenario, state.plant
    batches = params.batch_values[s]
    accuracy = params.accuracy_values[s]

    def batch(steps_back: int) -> jax.Array:
        return jnp.where(t >= steps_back, batches[jnp.maximum(t - steps_back, 0)], INITIAL_BATCH_VALUE)

    def belt_accuracy(steps_back: int, mode: jax.Array) -> jax.Array:
        row = accuracy[jnp.maximum(t - steps_back, 0), jnp.maximum(mode, 0)]
        return jnp.where(t >= steps_back, row, INITIAL_ACCURACY_VALUE)

    true_units = plant[TRUE : TRUE + N_MATERIALS]
    false_units = plant[FALSE : FALSE + N_MATERIALS]
    terms = _purities(true_units, false_units, params.thresholds) - params.thresholds
    counts = thousandths(jnp.stack([true_units, false_units], axis=1).reshape(-1))
    observation = jnp.concatenate(
        [
            batch(1),
            batch(2),
            belt_accuracy(1, plant[PREVIOUS_MODE]),
            batch(3),
            belt_accuracy(2, plant[MODE_BEFORE]),
            jnp.asarray(PURITY_TERM_VALUES)[terms - PURITY_TERM_MIN],
            counts,
            thousandths(plant[RESIDUE : RESIDUE + 1]),
        ]
    )
    return observation.reshape(OBS_SIZE)


def step_plant(state: EnvState, action: jax.Array, params: EnvParams) -> tuple[EnvState, jax.Array]:
    """Advance one plant by one step (spec, "One step") and return (state, reward float32).

    action: the sensor mode, 0 or 1 (int); a compiled program cannot raise, so a value outside
    {0, 1} is the caller's error (the action space is Discrete(2)). Valid while state.time is
    below the scenarios' T steps.
    """
    t, s, plant = state.time, state.scenario, state.plant
    action = jnp.asarray(action, jnp.int32)

    # 1. Sort: the sorter's accuracy was set by the mode chosen two steps before.
    option = jnp.where(t >= 2, plant[MODE_BEFORE], 0)
    true_units = plant[TRUE : TRUE + N_MATERIALS] + params.sort_true[s, t, option]
    false_units = plant[FALSE : FALSE + N_MATERIALS] + params.sort_false[s, t, option]
    residue = plant[RESIDUE] + params.sort_residue[s, t, option]

    # 2.-4. Shift and mode: the scenario holds the batches and accuracies; the modes move on.
    mode_before = plant[PREVIOUS_MODE]

    # 5. Press timers.
    timers = plant[TIMER : TIMER + 2]
    materials = plant[PRESS_MATERIAL : PRESS_MATERIAL + 2]
    amounts = plant[PRESS_AMOUNT : PRESS_AMOUNT + 2]
    quality = state.press_quality
    running = timers > 0
    timers = jnp.where(running, timers - 1, timers)
    finished = running & (timers == 0)
    materials = jnp.where(finished, -1, materials)
    amounts = jnp.where(finished, 0, amounts)
    quality = jnp.where(finished, 0, quality)

    # 6. Press start: the fullest container (first on ties) into the first idle press.
    volumes = jnp.concatenate([true_units + false_units, residue[None]])
    fullest = jnp.argmax(volumes).astype(jnp.int32)
    fullest_volume = volumes[fullest]
    idle = timers == 0
    starts = (fullest_volume > params.bale_size) & idle & jnp.stack([True, ~idle[0]])
    started = starts.any()
    is_residue = fullest == N_MATERIALS
    material = jnp.minimum(fullest, N_MATERIALS - 1)
    load_quality = jnp.where(is_residue, 0, purity_hundredths(true_units[material], fullest_volume))
    timers = jnp.where(starts, params.press_time, timers)
    materials = jnp.where(starts, fullest, materials)
    amounts = jnp.where(starts, fullest_volume, amounts)
    quality = jnp.where(starts, load_quality, quality)
    emptied = started & (jnp.arange(N_MATERIALS) == fullest)
    true_units = jnp.where(emptied, 0, true_units)
    false_units = jnp.where(emptied, 0, false_units)
    residue = jnp.where(started & is_residue, 0, residue)

    # 7. Reward, in hundredths: a shortfall counts five times.
    purities = _purities(true_units, false_units, params.thresholds)
    distance = purities - params.thresholds
    terms = jnp.where(distance < 0, 5 * distance, distance)
    total = terms.sum()
    bit = (purities[0] * 101 + purities[1]) * 101 + purities[2]
    negative_zero = (params.negative_zero_reward[bit >> 3] >> (bit & 7).astype(jnp.uint8)) & 1
    reward = jnp.where((total == 0) & (negative_zero == 1), -0.0, jnp.asarray(REWARD_VALUES)[total - REWARD_MIN])

    plant = jnp.concatenate(
        [true_units, false_units, residue[None], timers, materials, amounts, action[None], mode_before[None]]
    )
    return EnvState(time=t + 1, scenario=s, plant=plant, press_quality=quality), reward


def reset(key: jax.Array, params: EnvParams) -> tuple[jax.Array, EnvState]:
    """Start an episode on a scenario drawn uniformly from the pool; return (observation, state)."""
    scenario = jax.random.randint(key, (), 0, params.seeds.shape[0], dtype=jnp.int32)
    state = initial_env_state(scenario)
    return observe(state, params), state


def step(
    state: EnvState, action: jax.Array, params: EnvParams
) -> tuple[jax.Array, EnvState, jax.Array, jax.Array, jax.Array]:
    """One step with the Gymnasium environment's episode semantics, without auto-reset.

    Returns (observation, state, reward, terminated, truncated): the horizon
    `params.max_steps_in_episode` is a truncation, or a termination when
    `params.horizon_as_termination`; the plant itself never terminates.
    """
    state, reward = step_plant(state, action, params)
    at_horizon = state.time >= params.max_steps_in_episode
    terminated = at_horizon & params.horizon_as_termination
    truncated = at_horizon & ~params.horizon_as_termination
    return observe(state, params), state, reward, terminated, truncated


class Trajectory(NamedTuple):
    """What `rollout` records for N plants over T steps.

    plants (N, T, STATE_SIZE) int32 and press_quality (N, T, 2) int32: the state after each
    step; observations (N, T + 1, 33) float32: before the first step and after each;
    rewards (N, T) float32; terminated, truncated (N, T) bool.
    """

    plants: jax.Array
    press_quality: jax.Array
    observations: jax.Array
    rewards: jax.Array
    terminated: jax.Array
    truncated: jax.Array


@jax.jit
def rollout(params: EnvParams, scenarios: jax.Array, actions: jax.Array) -> Trajectory:
    """Run plant n from a reset on scenario index scenarios[n] (N,) through actions[n] (N, T),
    T at most the scenarios' steps; no auto-reset (the batched view, like envs.simulate)."""

    def one_plant(scenario: jax.Array, plant_actions: jax.Array) -> Trajectory:
        state = initial_env_state(scenario)

        def one_step(state: EnvState, action: jax.Array):
            observation, state, reward, terminated, truncated = step(state, action, params)
            return state, (state.plant, state.press_quality, observation, reward, terminated, truncated)

        _, (plants, quality, observations, rewards, terminated, truncated) = lax.scan(one_step, state, plant_actions)
        observations = jnp.concatenate([observe(state, params)[None], observations])
        return Trajectory(plants, quality, observations, rewards, terminated, truncated)

    return jax.vmap(one_plant)(scenarios, actions)


def play_every_seed(policy, env_params: EnvParams, horizon: int) -> tuple[jax.Array, jax.Array]:
    """One episode from a reset on each seed of `env_params` with `policy` (an observation
    (OBS_SIZE,) float32 -> an action), vmapped over the seeds: (actions (P, horizon) int32,
    rewards (P, horizon) float32). How the compiled learners evaluate their policies."""

    def episode(scenario):
        def one_step(env_state, _):
            action = policy(observe(env_state, env_params))
            env_state, reward = step_plant(env_state, action, env_params)
            return env_state, (action, reward)

        _, (actions, rewards) = lax.scan(one_step, initial_env_state(scenario), None, length=horizon)
        return actions, rewards

    return jax.vmap(episode)(jnp.arange(env_params.seeds.shape[0], dtype=jnp.int32))
