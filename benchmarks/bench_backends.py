"""PPO's two training backends on the same machine: stable-baselines3 (the paper's) and PPO
compiled in JAX (workloads/learners/jax_ppo.py), with the paper's PPO settings, seeds and
plant (configs/paper.yaml); and the JAX plant's own speed, one environment in a scan and
1,024 vmapped.

    python benchmarks/bench_backends.py                    # 100,000 env steps each, a few minutes
    python benchmarks/bench_backends.py --timesteps 20000  # quicker
    python benchmarks/bench_backends.py --warm-cache       # keep JAX's persistent compilation cache
    python benchmarks/bench_backends.py --runs 3           # three seeds of each: their eval returns

Both backends run on one core (torch threads 1; envs.jax_runtime bounds XLA to one thread).
The JAX compile time is measured apart from the training: by default in an empty compilation
cache, so it is what a first run pays. Speeds are env steps per second of wall time (the
fastest of the runs); the evaluation returns (deterministic policy on the eval seeds, the
numba core's returns, one per run) are a sanity check that both learn alike, not the
equivalence test of the two (that is over many runs on the final seeds).
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time

from _common import PAPER_CONFIG, ROOT, write_results

sys.path.insert(0, str(ROOT))

PLANT_STEPS = 100_000
"""Steps of the single environment timed in a scan (and per environment in the vmapped run: 1,000)."""
VMAPPED_ENVS = 1024


def paper_setup():
    from orchestrator.config import load_config

    config = load_config([str(PAPER_CONFIG)])
    return config.train.ppo, list(config.train_seeds), list(config.eval_seeds), config.plant


def measure_sb3(settings, train_seeds, eval_seeds, plant, timesteps: int, seeds: list[int]) -> dict:
    import gymnasium as gym
    import torch
    from stable_baselines3 import PPO

    import envs
    from workloads.learners.common import evaluate

    torch.set_num_threads(1)
    runs = []
    for seed in seeds:
        env = gym.make(envs.ENV_ID, seed_pool=train_seeds, params=plant)
        model = PPO("MlpPolicy", env, seed=seed, device="cpu", verbose=0, **settings.sb3_kwargs())
        started = time.perf_counter()
        model.learn(timesteps)
        seconds = time.perf_counter() - started
        runs.append((model.num_timesteps, seconds, float(evaluate(model, eval_seeds, plant).mean())))
    env_steps, seconds = runs[0][0], min(run[1] for run in runs)
    return {
        "env_steps": int(env_steps),
        "seconds": round(seconds, 2),
        "env_steps_per_s": round(env_steps / seconds),
        "eval_mean_return_per_run": [round(run[2], 3) for run in runs],
    }


def measure_jax(settings, train_seeds, eval_seeds, plant, timesteps: int, seeds: list[int]) -> dict:
    import jax
    import numpy as np

    from workloads.learners import jax_ppo

    trainer = jax_ppo.make_train(settings, train_seeds, eval_seeds, timesteps, plant)
    started = time.perf_counter()
    state = jax.block_until_ready(trainer.init_state(seeds[0]))
    # Zero updates: the chunk's compile (its update count is an argument, so this is the only one).
    jax.block_until_ready(trainer.train_chunk(state, 0))
    compile_seconds = time.perf_counter() - started
    runs = []
    for seed in seeds:
        state = jax.block_until_ready(trainer.init_state(seed))
        started = time.perf_counter()
        state, metrics = jax.block_until_ready(trainer.train_chunk(state, trainer.total_updates))
        seconds = time.perf_counter() - started
        actions, _ = trainer.evaluate(state.params)
        eval_return = float(jax_ppo.core_returns(eval_seeds, np.asarray(actions), plant).mean())
        runs.append((seconds, eval_return, float(metrics["episode_return_sum"] / metrics["episodes"])))
    env_steps, seconds = trainer.total_updates * trainer.env_steps_per_update, min(run[0] for run in runs)
    return {
        "env_steps": env_steps,
        "seconds": round(seconds, 2),
        "env_steps_per_s": round(env_steps / seconds),
        "compile_seconds": round(compile_seconds, 2),
        "eval_mean_return_per_run": [round(run[1], 3) for run in runs],
        "training_episode_mean_return_per_run": [round(run[2], 3) for run in runs],
    }


def measure_plant(train_seeds, plant) -> dict:
    """The gymnax plant alone (auto-reset, random sensor modes): one environment in a scan, and
    VMAPPED_ENVS environments vmapped in one scan."""
    import jax
    import jax.numpy as jnp
    from jax import lax

    from envs.jax_env import SortingPlantJax

    env = SortingPlantJax(train_seeds, plant)
    params = env.default_params

    def run(key, steps: int):
        reset_key, run_key = jax.random.split(key)
        _, state = env.reset(reset_key, params)

        def one_step(carry, step_key):
            state, total = carry
            action_key, step_key = jax.random.split(step_key)
            action = jax.random.bernoulli(action_key).astype(jnp.int32)
            _, state, reward, _, _ = env.step(step_key, state, action, params)
            return (state, total + reward), None

        (_, total), _ = lax.scan(one_step, (state, jnp.zeros((), jnp.float32)), jax.random.split(run_key, steps))
        return total

    figures = {}
    for name, n_envs, steps in (("one_env", 1, PLANT_STEPS), ("vmapped_1024", VMAPPED_ENVS, PLANT_STEPS // 100)):
        keys = jax.random.split(jax.random.PRNGKey(0), n_envs)
        program = jax.jit(jax.vmap(lambda key, steps=steps: run(key, steps)))
        started = time.perf_counter()
        jax.block_until_ready(program(keys))
        first = time.perf_counter() - started
        started = time.perf_counter()
        jax.block_until_ready(program(keys))
        seconds = time.perf_counter() - started
        figures[name] = {
            "envs": n_envs,
            "steps_per_env": steps,
            "env_steps_per_s": round(n_envs * steps / seconds),
            "compile_and_first_run_seconds": round(first, 2),
        }
    return figures


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--timesteps", type=int, default=100_000, help="env steps each backend trains (100,000)")
    parser.add_argument("--runs", type=int, default=1, help="training runs of each backend, seeds 0 .. runs-1")
    parser.add_argument("--warm-cache", action="store_true", help="use JAX's persistent compilation cache")
    parser.add_argument("--skip-sb3", action="store_true", help="time the JAX backend and the plant only")
    args = parser.parse_args()
    if not args.warm_cache:
        os.environ["JAX_COMPILATION_CACHE_DIR"] = tempfile.mkdtemp(prefix="bench-backends-jax-")
    settings, train_seeds, eval_seeds, plant = paper_setup()
    figures = {
        "timesteps": args.timesteps,
        "ppo_settings": {**vars(settings), "pi_arch": list(settings.pi_arch), "vf_arch": list(settings.vf_arch)},
        "train_seeds": len(train_seeds),
        "eval_seeds": len(eval_seeds),
        "jax_compilation_cache": "warm" if args.warm_cache else "cold (empty directory)",
        "load_average_before": list(os.getloadavg()),
    }
    seeds = list(range(args.runs))
    figures["jax"] = measure_jax(settings, train_seeds, eval_seeds, plant, args.timesteps, seeds)
    if not args.skip_sb3:
        figures["sb3"] = measure_sb3(settings, train_seeds, eval_seeds, plant, args.timesteps, seeds)
        figures["jax_over_sb3_env_steps_per_s"] = round(
            figures["jax"]["env_steps_per_s"] / figures["sb3"]["env_steps_per_s"], 1
        )
    figures["jax_plant"] = measure_plant(train_seeds, plant)
    figures["load_average_after"] = list(os.getloadavg())
    write_results("bench_backends", figures)


if __name__ == "__main__":
    main()
