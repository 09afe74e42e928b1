"""K runs of one learner on the compiled backend: K tasks, or one program with the K runs
vmapped? PPO in JAX (workloads/learners/compiled/ppo.py) with the paper's settings, seeds and plant
(configs/paper.yaml), timed four ways on this machine:

- tasks, one core: the K runs one after another in one process (K Ray tasks on one worker);
- tasks, two cores: two processes at once, each training its share of the K runs one after
  another (K Ray tasks on two workers, how `evodemo train --workers 2` runs them);
- vmapped, one core: the K runs in one compiled program (`JaxPPO.train_chunks`), XLA bound
  to one thread as the project runs it;
- vmapped, two cores: the same program with XLA allowed both cores.

    python benchmarks/bench_vmap_runs.py                     # 5 runs of 100,000 env steps
    python benchmarks/bench_vmap_runs.py --runs 4 --timesteps 50000

Each way is timed after its programs are compiled (the compile is printed apart); the figure
is env steps per second of all K runs together. It writes benchmarks/results/vmap_runs.json.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time

from _common import PAPER_CONFIG, ROOT, write_results

sys.path.insert(0, str(ROOT))

TWO_THREADS = "--xla_cpu_multi_thread_eigen=true intra_op_parallelism_threads=2"


def _model(timesteps: int):
    from orchestrator.config import load_config
    from workloads.learners.compiled import ppo as jax_ppo

    config = load_config([str(PAPER_CONFIG)])
    return jax_ppo.make_train(config.train.ppo, config.train_seeds, config.eval_seeds, timesteps, config.plant)


def _measured(seeds: list[int], timesteps: int, train) -> dict:
    """`train(model, seeds, updates)` timed twice: with no updates (the compile) and with the
    whole budget; the env steps of all the runs and both times."""
    model = _model(timesteps)
    started = time.perf_counter()
    train(model, seeds, 0)
    compile_s = time.perf_counter() - started
    started = time.perf_counter()
    train(model, seeds, model.units)
    seconds = time.perf_counter() - started
    env_steps = len(seeds) * model.units * model.steps_per_unit
    return {"env_steps": env_steps, "seconds": seconds, "compile_s": compile_s}


def _one_after_another(model, seeds: list[int], updates: int) -> None:
    for seed in seeds if updates else seeds[:1]:  # the compile needs one run
        state, _ = model.train_chunk(model.init_state(seed), updates)
        state.updates.block_until_ready()


def _vmapped(model, seeds: list[int], updates: int) -> None:
    states, _ = model.train_chunks(model.init_states(seeds), updates)
    states.updates.block_until_ready()


def time_sequential(seeds: list[int], timesteps: int) -> dict:
    """The runs of `seeds` one after another (compile timed on the first)."""
    return _measured(seeds, timesteps, _one_after_another)


def time_vmapped(seeds: list[int], timesteps: int) -> dict:
    """The runs of `seeds` as one vmapped program."""
    return _measured(seeds, timesteps, _vmapped)


def in_child(mode: str, seeds: list[int], timesteps: int, xla_flags: str | None = None) -> subprocess.Popen:
    environment = dict(os.environ)
    if xla_flags is not None:
        environment["XLA_FLAGS"] = xla_flags
    command = [
        sys.executable,
        __file__,
        "--child",
        mode,
        "--seeds",
        ",".join(map(str, seeds)),
        "--timesteps",
        str(timesteps),
    ]
    return subprocess.Popen(command, stdout=subprocess.PIPE, text=True, env=environment, cwd=ROOT)


def result_of(child: subprocess.Popen) -> dict:
    output, _ = child.communicate()
    if child.returncode != 0:
        raise SystemExit(f"a measuring process failed ({child.returncode})")
    return json.loads(output.strip().splitlines()[-1])


def speed(measured: dict) -> float:
    return round(measured["env_steps"] / measured["seconds"])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--runs", type=int, default=5, help="runs of PPO (seeds 0 .. runs-1), 5")
    parser.add_argument("--timesteps", type=int, default=100_000, help="env steps of each run (100,000)")
    parser.add_argument("--child", choices=["sequential", "vmapped"], help=argparse.SUPPRESS)
    parser.add_argument("--seeds", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        seeds = [int(s) for s in args.seeds.split(",")]
        measure = time_sequential if args.child == "sequential" else time_vmapped
        print(json.dumps(measure(seeds, args.timesteps)))
        return

    seeds = list(range(args.runs))
    one_core = result_of(in_child("sequential", seeds, args.timesteps))
    halves = [seeds[0::2], seeds[1::2]]
    started = time.perf_counter()
    children = [in_child("sequential", half, args.timesteps) for half in halves if half]
    parts = [result_of(child) for child in children]
    # Both processes compile, then train; the pair's wall time is the longer of the two.
    two_cores = {"env_steps": sum(p["env_steps"] for p in parts), "seconds": max(p["seconds"] for p in parts)}
    two_cores_wall_s = time.perf_counter() - started
    vmapped_one = result_of(in_child("vmapped", seeds, args.timesteps))
    vmapped_two = result_of(in_child("vmapped", seeds, args.timesteps, TWO_THREADS))
    write_results(
        "vmap_runs",
        {
            "runs": args.runs,
            "timesteps_per_run": args.timesteps,
            "tasks_one_core_env_steps_per_s": speed(one_core),
            "tasks_two_cores_env_steps_per_s": speed(two_cores),
            "tasks_two_cores_wall_s_with_compile": round(two_cores_wall_s, 1),
            "vmapped_one_core_env_steps_per_s": speed(vmapped_one),
            "vmapped_two_cores_env_steps_per_s": speed(vmapped_two),
            "compile_s": {
                "task": round(one_core["compile_s"], 2),
                "vmapped_one_core": round(vmapped_one["compile_s"], 2),
                "vmapped_two_cores": round(vmapped_two["compile_s"], 2),
            },
        },
    )


if __name__ == "__main__":
    main()
