"""The two training backends on the same machine: stable-baselines3 (the paper's) and the
learners compiled in JAX (workloads/learners/compiled/ppo.py and dqn.py), for PPO and DQN with
the paper's settings, seeds and plant (configs/paper.yaml); and the JAX plant's own speed,
one environment in a scan and 1,024 vmapped.

    python benchmarks/bench_backends.py                    # 100,000 env steps each, a few minutes
    python benchmarks/bench_backends.py --timesteps 20000  # quicker
    python benchmarks/bench_backends.py --warm-cache       # keep JAX's persistent compilation cache
    python benchmarks/bench_backends.py --runs 3           # three seeds of each: their eval returns
    python benchmarks/bench_backends.py --only dqn         # one learner (ppo or dqn)

Both backends run on one core (torch threads 1; envs.jax_runtime bounds XLA to one thread).
The JAX compile time is measured apart from the training: by default in an empty compilation
cache, so it is what a first run pays. Speeds are env steps per second of wall time and of
the process's CPU time (the fastest of the runs; on a shared machine the CPU time is the
steadier figure, since the other processes slow the wall clock); the evaluation returns
(deterministic policy on the eval seeds, the numba core's returns, one per run) are a sanity
check that both learn alike, not the equivalence test of the two (that is over many runs on
the final seeds). DQN (SB3's defaults) acts at random for its first 50,000 steps
(learning_starts) and trains every fourth step after them, so at 100,000 steps half of the
budget is warm-up; the paper's million steps are nearly all training. Its JAX chunk donates
the state, as a training that evaluates between chunks does, so the replay buffer is not
copied.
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


def timed(run):
    """(run(), wall seconds, CPU seconds of this process): on a shared machine the CPU time is
    the steadier figure, the wall time the one a user waits."""
    wall, cpu = time.perf_counter(), time.process_time()
    value = run()
    return value, time.perf_counter() - wall, time.process_time() - cpu


def speeds(env_steps: int, walls: list[float], cpus: list[float]) -> dict:
    """Wall and CPU seconds of the fastest run, and env steps per second of each."""
    wall, cpu = min(walls), min(cpus)
    return {
        "seconds": round(wall, 2),
        "env_steps_per_s": round(env_steps / wall),
        "cpu_seconds": round(cpu, 2),
        "env_steps_per_cpu_s": round(env_steps / cpu),
    }


def paper_setup():
    from orchestrator.config import load_config

    config = load_config([str(PAPER_CONFIG)])
    return config.train, list(config.train_seeds), list(config.eval_seeds), config.plant


def measure_sb3(algorithm: str, settings, train_seeds, eval_seeds, plant, timesteps: int, seeds: list[int]) -> dict:
    import gymnasium as gym
    import stable_baselines3
    import torch

    import envs
    from workloads.learners.shared.keep_best import evaluate

    torch.set_num_threads(1)
    runs = []
    for seed in seeds:
        env = gym.make(envs.ENV_ID, seed_pool=train_seeds, params=plant)
        model = getattr(stable_baselines3, algorithm)(
            "MlpPolicy", env, seed=seed, device="cpu", verbose=0, **settings.sb3_kwargs()
        )
        _, wall, cpu = timed(lambda model=model: model.learn(timesteps))
        runs.append((wall, cpu, float(evaluate(model, eval_seeds, plant).mean())))
    return {
        "env_steps": int(model.num_timesteps),
        **speeds(model.num_timesteps, [run[0] for run in runs], [run[1] for run in runs]),
        "eval_mean_return_per_run": [round(run[2], 3) for run in runs],
    }


def measure_jax(learner: str, settings, train_seeds, eval_seeds, plant, timesteps: int, seeds: list[int]) -> dict:
    """One compiled learner ('ppo': jax_ppo, chunks of updates; 'dqn': jax_dqn, chunks of rounds
    with the buffer donated): its compile time apart, then each seed's whole training."""
    import importlib

    import jax
    import numpy as np

    from workloads.learners.compiled.arrays import core_returns

    module = importlib.import_module(f"workloads.learners.compiled.{learner}")
    trainer = module.make_train(settings, train_seeds, eval_seeds, timesteps, plant)
    chunks, steps_per_chunk = trainer.units, trainer.steps_per_unit
    options = {"donate": True} if learner == "dqn" else {}
    started = time.perf_counter()
    state = jax.block_until_ready(trainer.init_state(seeds[0]))
    # A chunk of zero: its compile (the chunk's length is an argument, so this is the only one).
    jax.block_until_ready(trainer.train_chunk(state, 0, **options))
    compile_seconds = time.perf_counter() - started
    runs = []
    for seed in seeds:
        state = jax.block_until_ready(trainer.init_state(seed))
        (state, metrics), wall, cpu = timed(
            lambda state=state: jax.block_until_ready(trainer.train_chunk(state, chunks, **options))
        )
        actions, _ = trainer.evaluate(state.params)
        eval_return = float(core_returns(eval_seeds, np.asarray(actions), plant).mean())
        runs.append((wall, cpu, eval_return, float(metrics["episode_return_sum"] / metrics["episodes"])))
    env_steps = chunks * steps_per_chunk
    return {
        "env_steps": env_steps,
        **speeds(env_steps, [run[0] for run in runs], [run[1] for run in runs]),
        "compile_seconds": round(compile_seconds, 2),
        "eval_mean_return_per_run": [round(run[2], 3) for run in runs],
        "training_episode_mean_return_per_run": [round(run[3], 3) for run in runs],
    }


def ratios(jax_figures: dict, sb3_figures: dict) -> dict:
    return {
        f"jax_over_sb3_{speed}": round(jax_figures[speed] / sb3_figures[speed], 1)
        for speed in ("env_steps_per_s", "env_steps_per_cpu_s")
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
    parser.add_argument("--only", choices=("ppo", "dqn"), help="time one learner (default: both)")
    args = parser.parse_args()
    if not args.warm_cache:
        os.environ["JAX_COMPILATION_CACHE_DIR"] = tempfile.mkdtemp(prefix="bench-backends-jax-")
    train, train_seeds, eval_seeds, plant = paper_setup()
    ppo, dqn = train.ppo, train.dqn
    figures = {
        "timesteps": args.timesteps,
        "train_seeds": len(train_seeds),
        "eval_seeds": len(eval_seeds),
        "jax_compilation_cache": "warm" if args.warm_cache else "cold (empty directory)",
        "load_average_before": list(os.getloadavg()),
    }
    seeds = list(range(args.runs))
    if args.only in (None, "ppo"):
        figures["ppo_settings"] = {**vars(ppo), "pi_arch": list(ppo.pi_arch), "vf_arch": list(ppo.vf_arch)}
        figures["jax"] = measure_jax("ppo", ppo, train_seeds, eval_seeds, plant, args.timesteps, seeds)
        if not args.skip_sb3:
            figures["sb3"] = measure_sb3("PPO", ppo, train_seeds, eval_seeds, plant, args.timesteps, seeds)
            figures |= ratios(figures["jax"], figures["sb3"])
    if args.only in (None, "dqn"):
        figures["dqn_settings"] = {**vars(dqn), "net_arch": list(dqn.net_arch)}
        row = {"jax": measure_jax("dqn", dqn, train_seeds, eval_seeds, plant, args.timesteps, seeds)}
        if not args.skip_sb3:
            row["sb3"] = measure_sb3("DQN", dqn, train_seeds, eval_seeds, plant, args.timesteps, seeds)
            row |= ratios(row["jax"], row["sb3"])
        figures["dqn"] = row
    figures["jax_plant"] = measure_plant(train_seeds, plant)
    figures["load_average_after"] = list(os.getloadavg())
    write_results("bench_backends", figures)


if __name__ == "__main__":
    main()
