"""Evaluation one seed at a time against lockstep, on the same machine in one run: seeds per
second of `workloads.evaluation.episodes.play` (the Gymnasium view, one `predict` per
observation) and of `play_seeds` (every seed together, one batched `predict` a step), for
the random and rule-based agents, each kind of learner the benchmark loads (BC's torch
policy, stable-baselines3's DQN and PPO, the compiled JAX DQN and PPO) and the GA's
replay-free cost for scale; and the traced memory of lockstep play on 1,000 and 10,000 seeds.

    python benchmarks/bench_eval.py                # the paper's 600 benchmark and final seeds
    python benchmarks/bench_eval.py --seeds 100    # quicker
    python benchmarks/bench_eval.py --models runs/quick/models   # instead: do trained runs flip?

The learners are built untrained with the paper's networks (configs/paper.yaml): what an
evaluation costs depends on the network's shape, not on its weights. Each agent is played
both ways on the same seeds and its episodes compared (`same_episodes`, `seeds_differing`):
a batched forward pass may round differently from a single one and flip an argmax between
two nearly equal action values. With `--models`, every trained run found there is compared
the same way on the seeds instead (written to bench_eval_trained.json). Scenarios are built
before the timing (both ways read the same cached scenarios; `scenarios_s` is what building
them costs a first time). Torch runs on one thread, XLA on one (envs.jax_runtime), as a
benchmark worker on a two-core machine does.
"""

from __future__ import annotations

import argparse
import sys
import time
import tracemalloc

from _common import PAPER_CONFIG, ROOT, write_results

sys.path.insert(0, str(ROOT))


def paper_agents(config) -> dict:
    """Agent name -> agent, each learner kind untrained with the paper's networks."""
    import jax
    import stable_baselines3
    import torch

    from envs import SortingPlantEnv
    from workloads.baselines import RuleBasedPolicy, SeededRandomPolicy
    from workloads.learners.compiled import dqn as jax_dqn
    from workloads.learners.compiled import ppo as jax_ppo
    from workloads.learners.shared.loading import LoadedAgent
    from workloads.learners.torch_only.bc import bc_policy_for

    torch.set_num_threads(1)
    env = SortingPlantEnv(params=config.plant)
    dqn, ppo = config.train.dqn, config.train.ppo
    key = jax.random.PRNGKey(0)
    return {
        "random": SeededRandomPolicy(config.benchmark.random_seed),
        "rule_based": RuleBasedPolicy(),
        "bc (torch policy)": LoadedAgent("bc", bc_policy_for(env, seed=0).eval(), None),
        "dqn (SB3)": LoadedAgent(
            "dqn", stable_baselines3.DQN("MlpPolicy", env, seed=0, device="cpu", **dqn.sb3_kwargs()), None
        ),
        "ppo (SB3)": LoadedAgent(
            "ppo", stable_baselines3.PPO("MlpPolicy", env, seed=0, device="cpu", **ppo.sb3_kwargs()), None
        ),
        "dqn (JAX)": jax_dqn.JaxQAgent(jax_dqn.init_params(key, dqn.net_arch)),
        "ppo (JAX)": jax_ppo.JaxPolicyAgent(jax_ppo.init_params(key, ppo.pi_arch, ppo.vf_arch)),
    }


def trained_agents(models: str) -> dict:
    """Run key ('dqn/run-0') -> the loaded agent of every trained run under `models`."""
    from workloads.evaluation.benchmark import find_learners
    from workloads.learners.shared.loading import load_agent

    return {f"{spec.name}/run-{spec.run}": load_agent(spec.run_dir, spec.name) for spec in find_learners(models)}


def compare(agent, seeds: list[int], plant) -> dict:
    """Seeds per second one seed at a time and in lockstep, and whether the episodes agree."""
    from workloads.evaluation.episodes import play, play_seeds

    started = time.perf_counter()
    list(play_seeds(agent, seeds, 100, plant))  # a first time: a jitted agent compiles for the batch's shape
    first_lockstep_s = time.perf_counter() - started
    play(agent, seeds[0], 100, plant)
    started = time.perf_counter()
    alone = [play(agent, seed, 100, plant) for seed in seeds]
    one_seed_s = time.perf_counter() - started
    started = time.perf_counter()
    lockstep = list(play_seeds(agent, seeds, 100, plant))
    lockstep_s = time.perf_counter() - started
    differing = [
        a.scenario_seed
        for a, b in zip(alone, lockstep, strict=True)
        if a.actions.tolist() != b.actions.tolist() or a.rewards.tolist() != b.rewards.tolist()
    ]
    flipped = sum(int((a.actions != b.actions).sum()) for a, b in zip(alone, lockstep, strict=True))
    return {
        "one_seed_s": round(one_seed_s, 3),
        "lockstep_s": round(lockstep_s, 3),
        "first_lockstep_s": round(first_lockstep_s, 3),
        "one_seed_seeds_per_s": round(len(seeds) / one_seed_s, 1),
        "lockstep_seeds_per_s": round(len(seeds) / lockstep_s, 1),
        "lockstep_over_one_seed": round(one_seed_s / lockstep_s, 1),
        "same_episodes": not differing,
        "seeds_differing": len(differing),
        "actions_differing": flipped,
    }


def lockstep_memory(seeds: int, plant) -> dict:
    """Peak traced memory (MB) of playing the rule-based agent in lockstep on `seeds` fresh
    seeds, the episodes consumed as they come (as the benchmark turns them into rows)."""
    from envs import scenario
    from workloads.baselines import RuleBasedPolicy
    from workloads.evaluation.episodes import LOCKSTEP_CHUNK, play_seeds

    scenario._CACHE.clear()
    tracemalloc.start()
    started = time.perf_counter()
    returns = sum(
        e.episode_return for e in play_seeds(RuleBasedPolicy(), range(2_000_000, 2_000_000 + seeds), 100, plant)
    )
    wall = time.perf_counter() - started
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    scenario._CACHE.clear()
    return {
        "seeds": seeds,
        "chunk": LOCKSTEP_CHUNK,
        "peak_traced_mb": round(peak / 1e6, 1),
        "wall_s": round(wall, 2),
        "mean_return": round(returns / seeds, 3),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seeds", type=int, default=600, help="seeds each agent plays (default 600)")
    parser.add_argument("--models", help="a run directory's models/: compare its trained runs instead")
    parser.add_argument("--no-memory", action="store_true", help="skip the 1,000 and 10,000 seed memory runs")
    args = parser.parse_args()

    from envs.jax_runtime import configure
    from envs.scenario import get_scenario
    from orchestrator.config import load_config

    configure()  # one XLA thread, set before JAX computes
    config = load_config([str(PAPER_CONFIG)])
    seeds = [*config.benchmark_seeds, *config.final_seeds][: args.seeds]
    started = time.perf_counter()
    for seed in seeds:
        get_scenario(seed, config.plant.sorting_noise, 100)
    figures = {"seeds": len(seeds), "scenarios_s": round(time.perf_counter() - started, 3)}
    if args.models:
        trained = {}
        for name, agent in trained_agents(args.models).items():
            trained[name] = compare(agent, seeds, config.plant)
            print(name, trained[name], flush=True)
        figures |= {
            "models": args.models,
            "runs": len(trained),
            "runs_differing": sorted(name for name, row in trained.items() if not row["same_episodes"]),
            "seeds_differing": sum(row["seeds_differing"] for row in trained.values()),
            "actions_differing": sum(row["actions_differing"] for row in trained.values()),
            "lockstep_over_one_seed": {name: row["lockstep_over_one_seed"] for name, row in trained.items()},
        }
        write_results("bench_eval_trained", figures)
        return
    figures["agents"] = {}
    for name, agent in paper_agents(config).items():
        figures["agents"][name] = compare(agent, seeds, config.plant)
        print(name, figures["agents"][name], flush=True)
    if not args.no_memory:
        figures["memory"] = [lockstep_memory(n, config.plant) for n in (1_000, 10_000)]
    write_results("bench_eval", figures)


if __name__ == "__main__":
    main()
