"""Throughput of the Gymnasium view and of the batched core, on one core.

    python benchmarks/bench_env.py

Goals on the 2-core CI machine: env.step >= 40,000 steps/s; batched core >= 5,000,000
plant-steps/s (a population of 100 sequences of 100 steps in under 2 ms).
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
from _common import best_of, write_results

import envs


def env_steps_per_second(steps: int = 100_000) -> tuple[float, float]:
    """(steps/s with a reset to a new scenario every 100 steps, steps/s of step() alone)."""
    env = gym.make(envs.ENV_ID)
    actions = np.random.default_rng(0).integers(0, 2, steps)
    env.reset(seed=0)
    for a in actions[:1000]:  # compile and warm caches
        env.step(int(a))

    def episodes():
        env.reset()
        for a in actions:
            _, _, _, truncated, _ = env.step(int(a))
            if truncated:
                env.reset()

    with_resets = steps / best_of(3, episodes)
    env.reset(seed=1)
    unwrapped = env.unwrapped

    def step_only():
        unwrapped.reset(seed=1)
        for a in actions[:10_000]:
            unwrapped.step(int(a))

    return with_resets, 10_000 / best_of(3, step_only)


def core_plant_steps_per_second(n: int = 100, horizon: int = 100) -> tuple[float, float]:
    """(plant-steps/s, seconds per population) for simulate on one cached scenario."""
    actions = np.random.default_rng(1).integers(0, 2, (n, horizon))
    envs.simulate(10108, actions)
    repeats = 200
    seconds = best_of(5, lambda: [envs.simulate(10108, actions) for _ in range(repeats)]) / repeats
    return n * horizon / seconds, seconds


def main() -> None:
    with_resets, step_only = env_steps_per_second()
    plant_steps, per_population = core_plant_steps_per_second()
    write_results(
        "bench_env",
        {
            "env_step_steps_per_s_with_resets": round(with_resets),
            "env_step_steps_per_s_without_resets": round(step_only),
            "core_plant_steps_per_s_N100_T100": round(plant_steps),
            "core_ms_per_population_100x100": round(per_population * 1000, 3),
            "goals": {"env_step_steps_per_s": 40_000, "core_plant_steps_per_s": 5_000_000},
        },
    )


if __name__ == "__main__":
    main()
