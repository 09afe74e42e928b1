"""The plant's compiled kernels, compiled once for every process of a machine.

On a machine whose compile cache (envs.compile_cache) is cold, each Ray worker that runs the
plant first compiles its kernels, about 20 s of CPU each, all at once. `start_compiling()`
compiles them in a child process instead, while Ray starts; workers that start after it load
them from the cache. A warm cache makes it a second of loading.
"""

from __future__ import annotations

import subprocess
import sys

SEED = 10108
"""Any scenario seed: the kernels are compiled for the types of their arguments, not their values."""


def compile_kernels() -> None:
    """Run each workload's compiled path once, on a tiny problem of the real types: a GA
    demonstration (the GA, the rule-based and random policies, the replay), an episode of the
    Gymnasium environment, lockstep play (the benchmark's) and an exhaustive search."""
    import envs
    from workloads.baselines import RuleBasedPolicy
    from workloads.demos import demonstrate
    from workloads.evaluation.episodes import play_seeds
    from workloads.search.exhaustive import best_sequence
    from workloads.search.ga import GAConfig

    demonstrate(SEED, GAConfig(population_size=4, generations=1), horizon=4, min_margin=0.0)
    env = envs.SortingPlantEnv()
    env.reset(seed=SEED)
    env.step(0)
    list(play_seeds(RuleBasedPolicy(), [SEED], 2))
    best_sequence(SEED, 3, progress=False)


def start_compiling() -> subprocess.Popen:
    """`compile_kernels()` in a child process, beside the caller; wait() for it before
    starting the work that needs the kernels. Its failure is harmless (each process then
    compiles what it needs itself), so its output is discarded."""
    return subprocess.Popen(
        [sys.executable, "-c", "from workloads.compiled import compile_kernels; compile_kernels()"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
