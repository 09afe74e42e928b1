"""The speed cost of portable numerics (train.numerics: portable, envs/numerics.py) against
native ones: PPO and DQN on the JAX backend and BC on torch, with the paper's settings, seeds
and plant (configs/paper.yaml), each trained in a fresh process that starts under the
numerics measured (as a Ray worker does), with an empty JAX compilation cache.

    python benchmarks/bench_numerics.py                    # 100,000 env steps of PPO and DQN, BC's epochs
    python benchmarks/bench_numerics.py --timesteps 20000  # quicker
    python benchmarks/bench_numerics.py --repeats 3        # the fastest of three processes each

Each learner trains one run on one core. Figures: the CPU seconds of the training alone
(`train_cpu_s`: for PPO and DQN, the process's CPU seconds less those of a process that
trains SHORT_TIMESTEPS, which pays the same start and compile), their ratio portable over
native (the cost: 1.10 is 10 % slower), and, as measured, the wall seconds of the training
without the compile (`train_s`), the compile's (`compile_s`) and the process's CPU seconds.
On a machine shared with other work the wall seconds swing with the load; the CPU seconds
far less. BC trains on
transitions of random actions on 40 train seeds (its speed does not depend on what it
imitates), for the paper's number of epochs.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile

from _common import PAPER_CONFIG, ROOT, write_results

sys.path.insert(0, str(ROOT))

LEARNERS = ("ppo", "dqn", "bc")
BC_SEEDS = 40
BC_EPISODE_STEPS = 300
SHORT_TIMESTEPS = 4_096
"""The run whose CPU seconds (start, compile, evaluations) are taken off a JAX learner's."""


def bc_demonstrations(config):
    """Transitions of random actions on the first BC_SEEDS train seeds, one episode each."""
    import numpy as np

    from workloads.demos import Transitions, replay

    rng = np.random.default_rng(0)
    parts = [
        replay(seed, rng.integers(0, 2, BC_EPISODE_STEPS), config.plant)[0]
        for seed in list(config.train_seeds)[:BC_SEEDS]
    ]
    fields = ("step", "obs", "action", "reward", "next_obs", "terminated", "truncated")
    return Transitions(**{name: np.concatenate([getattr(p, name) for p in parts]) for name in fields})


def train_one(learner: str, timesteps: int, out: str) -> dict:
    """Train `learner` once in this process (its numerics are its environment's); its figures."""
    from dataclasses import replace
    from pathlib import Path

    from envs import numerics
    from orchestrator.config import load_config
    from workloads.learners import registry
    from workloads.learners.training_job import TrainingJob

    config = load_config([str(PAPER_CONFIG)])
    backend = "jax" if learner != "bc" else "sb3"
    setting = numerics.process_numerics()
    settings = replace(config.train, backend=backend, timesteps=timesteps, eval_freq=timesteps // 2, numerics=setting)
    job = TrainingJob(
        run_dir=Path(out),
        settings=settings,
        train_seeds=config.train_seeds,
        eval_seeds=config.eval_seeds,
        plant=config.plant,
        demonstrations=bc_demonstrations(config) if learner == "bc" else None,
    )
    spec = registry.get(learner)
    metrics = spec.trainer(spec.backend_for(backend))(job)
    usage = resource.getrusage(resource.RUSAGE_SELF)
    compile_s = metrics.get("compile_s") or 0.0
    return {
        "numerics": setting,
        "train_s": round(metrics["wall_s"] - compile_s, 2),
        "compile_s": round(compile_s, 2),
        "cpu_s": round(usage.ru_utime + usage.ru_stime, 2),
        "env_steps": metrics.get("env_steps"),
        "kept_eval_return": metrics.get("kept_eval_return"),
    }


def measure(learner: str, setting: str, timesteps: int) -> dict:
    """train_one in a fresh process under `setting`, with an empty compilation cache."""
    from envs import numerics

    with tempfile.TemporaryDirectory(prefix="bench-numerics-") as scratch:
        env = {
            **{key: value for key, value in os.environ.items() if key not in numerics.environment(numerics.PORTABLE)},
            **numerics.environment(setting),
            "JAX_COMPILATION_CACHE_DIR": os.path.join(scratch, "jax-cache"),
            "PYTHONPATH": str(ROOT),
        }
        command = [sys.executable, __file__, "--child", learner, "--timesteps", str(timesteps)]
        done = subprocess.run(
            [*command, "--out", os.path.join(scratch, "run")], env=env, capture_output=True, text=True
        )
    if done.returncode != 0:
        raise SystemExit(f"{learner} under {setting} numerics failed:\n{done.stderr[-3000:]}")
    return json.loads(done.stdout.strip().splitlines()[-1])


def training_cpu(learner: str, setting: str, timesteps: int) -> dict:
    """measure(), with `train_cpu_s`: the CPU seconds of the training alone. For a JAX learner,
    those of a run of SHORT_TIMESTEPS (start, compile, one evaluation) are taken off, so that
    the figure is the CPU of the steps between, which a machine shared with other processes
    slows far less than their wall time."""
    run = measure(learner, setting, timesteps)
    if learner == "bc":
        return {**run, "train_cpu_s": run["cpu_s"]}
    short = measure(learner, setting, SHORT_TIMESTEPS)
    steps = run["env_steps"] - short["env_steps"]
    spent = run["cpu_s"] - short["cpu_s"]
    return {**run, "train_cpu_s": round(spent, 2), "env_steps_per_cpu_s": round(steps / spent)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--timesteps", type=int, default=100_000, help="env steps of PPO and DQN")
    parser.add_argument("--repeats", type=int, default=1, help="processes of each (learner, numerics); the fastest")
    parser.add_argument("--only", choices=LEARNERS, help="one learner")
    parser.add_argument("--child", choices=LEARNERS, help=argparse.SUPPRESS)
    parser.add_argument("--out", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        print(json.dumps(train_one(args.child, args.timesteps, args.out)))
        return
    figures = {"timesteps": args.timesteps, "repeats": args.repeats}
    for learner in [args.only] if args.only else LEARNERS:
        found = {}
        for setting in ("native", "portable"):
            found[setting] = min(
                (training_cpu(learner, setting, args.timesteps) for _ in range(args.repeats)),
                key=lambda run: run["train_cpu_s"],
            )
        found["portable_over_native_train_cpu_s"] = round(
            found["portable"]["train_cpu_s"] / found["native"]["train_cpu_s"], 3
        )
        figures[learner] = found
    write_results("numerics", figures)


if __name__ == "__main__":
    main()
