"""Playing an agent on scenarios, and what each episode recorded: one scenario at a time in
the Gymnasium view (`play`, the reference), or many in lockstep (`play_seeds`, what the
benchmark and keep-best use): one batched `predict` and one batched step of the plants per
step, in chunks of seeds so that memory stays flat for any number of them."""

from __future__ import annotations

import time
from collections.abc import Iterable, Iterator
from dataclasses import dataclass

import numpy as np

from envs import HORIZON, SortingPlantEnv, simulate
from envs.core import Trace
from envs.lockstep import SeedLockstep
from envs.params import PlantParams

LOCKSTEP_CHUNK = 1000
"""Seeds played together at most: about 25 MB of stacked scenarios and the agent's batch of
1000 observations, whatever the number of seeds."""


@dataclass(frozen=True)
class Episode:
    """One agent on one scenario: actions (T,) int64, rewards (T,) float64, observations
    (T+1, 33) float32 (None when not asked for), the return (rewards summed in step order)
    and wall time in seconds (in lockstep, its chunk's time shared equally by its seeds)."""

    scenario_seed: int
    actions: np.ndarray
    rewards: np.ndarray
    observations: np.ndarray | None
    episode_return: float
    wall_s: float


def play(agent, scenario_seed: int, steps: int = HORIZON, params: PlantParams | None = None) -> Episode:
    """Drive `agent.predict(obs, deterministic=True)` for `steps` steps on a scenario. An
    agent with `for_seeds` (the benchmark's random agent) plays as `agent.for_seeds([seed])`."""
    if hasattr(agent, "for_seeds"):
        agent = agent.for_seeds([scenario_seed])
    env = SortingPlantEnv(params=params)
    started = time.perf_counter()
    obs, _ = env.reset(seed=scenario_seed)
    observations = [obs]
    actions = np.empty(steps, dtype=np.int64)
    rewards = np.empty(steps)
    total = 0.0
    for t in range(steps):
        action, _ = agent.predict(obs, deterministic=True)
        actions[t] = np.asarray(action).reshape(())
        obs, reward, _, _, _ = env.step(actions[t])
        rewards[t] = reward
        total += reward
        observations.append(obs)
    return Episode(
        scenario_seed=scenario_seed,
        actions=actions,
        rewards=rewards,
        observations=np.array(observations),
        episode_return=total,
        wall_s=time.perf_counter() - started,
    )


def play_seeds(
    agent,
    seeds: Iterable[int],
    steps: int = HORIZON,
    params: PlantParams | None = None,
    *,
    observations: bool = False,
    chunk_size: int = LOCKSTEP_CHUNK,
) -> Iterator[Episode]:
    """One episode of `steps` steps on each of `seeds`, in their order, played in lockstep:
    chunks of at most `chunk_size` seeds, each reset together and stepped with one
    `agent.predict(observations (P, 33), deterministic=True)` and one step of every plant per
    step. An agent with `for_seeds(seeds)` (the benchmark's random agent) is asked for the
    agent of each chunk, whose row p acts for seed p. The actions and rewards are those of
    `play` on each seed wherever the batched predict gives the actions the single one does."""
    if isinstance(chunk_size, bool) or not isinstance(chunk_size, int) or chunk_size < 1:
        raise ValueError(f"chunk_size must be a whole number of at least 1, got {chunk_size!r}")
    chunk: list[int] = []
    for seed in seeds:
        chunk.append(int(seed))
        if len(chunk) == chunk_size:
            yield from _play_chunk(agent, chunk, steps, params, observations)
            chunk = []
    if chunk:
        yield from _play_chunk(agent, chunk, steps, params, observations)


def _play_chunk(agent, seeds: list[int], steps: int, params: PlantParams | None, record: bool) -> list[Episode]:
    started = time.perf_counter()
    chunk_agent = agent.for_seeds(seeds) if hasattr(agent, "for_seeds") else agent
    plants = SeedLockstep(seeds, steps, params)
    obs = plants.observe()
    observations = np.empty((len(seeds), steps + 1, obs.shape[1]), dtype=np.float32) if record else None
    if record:
        observations[:, 0] = obs
    actions = np.empty((len(seeds), steps), dtype=np.int64)
    rewards = np.empty((len(seeds), steps))
    for t in range(steps):
        action, _ = chunk_agent.predict(obs, deterministic=True)
        actions[:, t] = np.asarray(action).reshape(len(seeds))
        obs, rewards[:, t] = plants.step(actions[:, t])
        if record:
            observations[:, t + 1] = obs
    wall_s = (time.perf_counter() - started) / len(seeds)
    return [
        Episode(
            scenario_seed=seed,
            actions=actions[p].copy(),
            rewards=rewards[p].copy(),
            observations=observations[p].copy() if record else None,
            episode_return=float(sum(rewards[p].tolist())),
            wall_s=wall_s,
        )
        for p, seed in enumerate(seeds)
    ]


def replay_trace(
    scenario_seed: int, actions: np.ndarray, params: PlantParams | None = None
) -> tuple[np.ndarray, Trace]:
    """Observations (T+1, 33) and the plant trace of one action sequence, from the core."""
    rollout = simulate(scenario_seed, np.asarray(actions)[None, :], observations=True, trace=True, params=params)
    return rollout.observations[0], rollout.trace
