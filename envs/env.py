"""The Gymnasium view of the core: one plant, stepped one action at a time."""

from __future__ import annotations

from collections.abc import Sequence

import gymnasium as gym
import numpy as np

from envs import core
from envs.bales import Bale, add_press_output
from envs.params import CONTAINERS, N_MATERIALS, OBS_SIZE, PlantParams, make_params
from envs.scenario import get_scenario
from envs.settings import InputError

# Steps of scenario computed ahead at a time; the plant itself runs without end.
SCENARIO_CHUNK = 100
MAX_SCENARIO_SEED = 2**31 - 1


def observation_bounds(params: PlantParams | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Bounds of the 33 observation values for plant parameters `params`.

    The published environment declares [0, 1] for every value. That is exceeded: the
    purity terms p_k - threshold_k are negative whenever a container misses its threshold
    (down to -0.85), so they get [-1, 1]. Container counts are not capped by the published
    bounds either. They are bounded by the plant: with presses busy for P steps, some press
    frees at least every P steps and takes the fullest of five containers (at least a fifth
    of the total) unless none holds more than a bale; at most 100 units arrive per step. So
    the total held stays below 500 P + 5 bale_size + 100 units, which is the upper bound of
    every count (6.1 thousand units for the defaults; simulated episodes stay below 0.6).
    """
    params = params if params is not None else PlantParams()
    low = np.zeros(OBS_SIZE, dtype=np.float32)
    high = np.ones(OBS_SIZE, dtype=np.float32)
    low[20:24] = -1.0
    high[24:33] = (500 * params.press_time + 5 * params.bale_size + 100) / 1000.0
    return low, high


class SortingPlantEnv(gym.Env):
    """The sorting plant as a Gymnasium environment (spec: shared/SPEC-environment.md).

    Observation: 33 float32 values (see `observation_bounds` for why they are wider than
    the published [0, 1]). Action: the sensor mode, 0 (boost A and C) or 1 (boost B and D).
    Without a `seed_pool`, `reset(seed=s)` starts scenario s and `reset()` draws a scenario
    seed from the environment's own generator. With a `seed_pool`, every reset draws the
    scenario from the pool (a seed only seeds that draw), so training never leaves its
    pool. `reset(options={"scenario_seed": s})` starts scenario s in either case;
    `info["scenario_seed"]` says which. The plant never terminates; `SortingPlant-v0` truncates at 100 steps.
    """

    metadata = {"render_modes": []}

    def __init__(
        self,
        sorting_noise: float = 0.05,
        bale_size: int = 200,
        press_time: int = 10,
        thresholds: Sequence[float] = (0.85, 0.80, 0.75, 0.70),
        seed_pool: Sequence[int] | None = None,
        params: PlantParams | None = None,
    ) -> None:
        if params is None:
            params = make_params(
                sorting_noise=sorting_noise,
                bale_size=bale_size,
                press_time=press_time,
                thresholds=tuple(thresholds),
            )
        self.params = params
        self._thresholds = np.asarray(params.thresholds)
        if seed_pool is not None:
            pool = np.asarray(list(seed_pool))
            if pool.size == 0 or not np.issubdtype(pool.dtype, np.integer) or (pool < 0).any():
                raise InputError(f"seed_pool must be a non-empty list of non-negative whole numbers, got {seed_pool!r}")
            seed_pool = [int(s) for s in pool]
        self.seed_pool = seed_pool
        low, high = observation_bounds(params)
        self.observation_space = gym.spaces.Box(low, high, dtype=np.float32)
        self.action_space = gym.spaces.Discrete(2)
        self._scenario = None
        self._state = None
        self._events = np.empty((3, 3))
        self._terms = np.empty((2, N_MATERIALS))

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if options and "scenario_seed" in options:
            scenario_seed = int(options["scenario_seed"])
        elif self.seed_pool is not None:
            # With a pool, a seed seeds the draws from the pool and never names a scenario:
            # a learner seeded 7 must not train on scenario 7, which may be a benchmark seed.
            scenario_seed = self.seed_pool[int(self.np_random.integers(len(self.seed_pool)))]
        elif seed is not None:
            scenario_seed = int(seed)
        else:
            scenario_seed = int(self.np_random.integers(MAX_SCENARIO_SEED))
        self._scenario = get_scenario(scenario_seed, self.params.sorting_noise, SCENARIO_CHUNK)
        states, qualities = core.initial_state(1)
        self._state, self._quality = states[0], qualities[0]
        self._t = 0
        self.bale_log: dict[str, list[Bale]] = {}
        obs = np.empty(OBS_SIZE, dtype=np.float32)
        s = self._scenario
        core.observe(s.batches, s.acc, 0, self._state, self._thresholds, obs)
        info = {
            "scenario_seed": scenario_seed,
            "step": 0,
            "container_volumes": self._volumes(),
            "presses": self._presses(),
        }
        return obs, info

    def step(self, action):
        if self._scenario is None:
            raise RuntimeError("call reset() before step()")
        mode = _sensor_mode(action)
        s = self._scenario
        if self._t >= s.steps:
            s.ensure(self._t + SCENARIO_CHUNK)
        obs = np.empty(OBS_SIZE, dtype=np.float32)
        p = self.params
        reward = core.env_step(
            s.sort_true,
            s.sort_false,
            s.sort_residue,
            s.batches,
            s.acc,
            self._t,
            mode,
            self._state,
            self._quality,
            self._thresholds,
            p.bale_size,
            p.press_time,
            self._events,
            self._terms,
            obs,
        )
        self._t += 1
        bales = []
        events = self._events
        for press in range(2):
            if events[press, 0] != core.NO_EVENT:
                bales += add_press_output(
                    self.bale_log, int(events[press, 0]), int(events[press, 1]), events[press, 2], p.bale_size
                )
        info = {
            "scenario_seed": s.scenario_seed,
            "step": self._t,
            "sensor_mode": mode,
            "purities": self._terms[0].copy(),
            "reward_terms": self._terms[1].copy(),
            "container_volumes": self._volumes(),
            "presses": self._presses(),
            "bales": bales,
        }
        return obs, reward, False, False, info

    def _volumes(self) -> dict[str, int]:
        st = self._state
        volumes = {CONTAINERS[k]: int(st[core.TRUE + k] + st[core.FALSE + k]) for k in range(N_MATERIALS)}
        volumes["E"] = int(st[core.RESIDUE])
        return volumes

    def _presses(self) -> tuple[dict, dict]:
        st = self._state
        presses = []
        for press in range(2):
            material = int(st[core.PRESS_MATERIAL + press])
            presses.append(
                {
                    "timer": int(st[core.TIMER + press]),
                    "material": CONTAINERS[material] if material >= 0 else None,
                    "amount": int(st[core.PRESS_AMOUNT + press]),
                    "quality": float(self._quality[press]),
                }
            )
        return tuple(presses)


def _sensor_mode(action) -> int:
    """The action as 0 or 1; ValueError naming anything else."""
    shown = action.item() if isinstance(action, np.generic) else action
    if isinstance(action, (int, np.integer)) and not isinstance(action, bool):
        value = int(action)
    else:
        array = np.asarray(action)
        if array.size != 1 or not (np.issubdtype(array.dtype, np.integer) or array.dtype == bool):
            raise InputError(f"action must be the sensor mode 0 or 1, got {shown!r}")
        value = int(array.reshape(()))
    if value != 0 and value != 1:
        raise InputError(f"action must be the sensor mode 0 or 1, got {shown!r}")
    return value
