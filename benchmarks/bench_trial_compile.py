"""What a tuning trial pays to compile when the trial before it had other float settings but
the same shapes: metrics.json's `compile_s` (a chunk of no units and one evaluation, the
programs compiled or loaded from JAX's persistent cache) of three short trainings of each of
PPO and DQN on the compiled backend, as Ray Tune's trials run them:

- first: settings A in a fresh process and a fresh (empty) compilation cache: a cold compile;
- same process: settings B (other learning rate, gamma, ... the same shapes) next, in that
  process (a worker that runs a second trial);
- new process: settings C in a second fresh process on the same cache (a trial in a new
  worker: the persistent cache hits only if C's programs are A's).

    python benchmarks/bench_trial_compile.py                          # this tree
    python benchmarks/bench_trial_compile.py --before /tmp/base       # and another tree's, for a comparison

Each tree is run with itself on PYTHONPATH and its own empty cache; budgets are short (compile
time does not depend on the budget). The machine's load (/proc/loadavg) is recorded: compile
seconds grow with it. It writes benchmarks/results/trial_compile.json.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

from _common import ROOT, write_results

PPO_SHAPES = {"n_steps": 2048, "batch_size": 64, "n_epochs": 10}
PPO_FLOATS = [
    {"learning_rate": 3e-4, "gamma": 0.99, "gae_lambda": 0.95, "clip_range": 0.2, "ent_coef": 0.01},
    {"learning_rate": 1e-3, "gamma": 0.97, "gae_lambda": 0.9, "clip_range": 0.3, "ent_coef": 0.05, "vf_coef": 0.8},
    {"learning_rate": 4e-3, "gamma": 0.9, "gae_lambda": 0.98, "clip_range": 0.1, "ent_coef": 0.0, "max_grad_norm": 1},
]
DQN_SHAPES = {"buffer_size": 100_000, "batch_size": 32, "train_freq": 4, "gradient_steps": 1}
DQN_FLOATS = [
    {"learning_rate": 1e-4, "gamma": 0.99, "learning_starts": 1_000, "target_update_interval": 1_000},
    {"learning_rate": 6e-4, "gamma": 0.98, "learning_starts": 500, "exploration_fraction": 0.2},
    {"learning_rate": 2e-3, "gamma": 0.95, "learning_starts": 2_000, "exploration_final_eps": 0.1},
]
BUDGET = {"ppo": 4096, "dqn": 4000}


def loadavg() -> list[float]:
    return [float(x) for x in Path("/proc/loadavg").read_text().split()[:3]]


def trial(learner: str, index: int, out: Path) -> dict:
    """Train settings `index` of `learner` into out/<learner>-<index>: its compile_s and wall_s."""
    from jax_artifact_hashes import training_job_class

    from orchestrator.config import load_config
    from workloads.learners import registry

    TrainingJob = training_job_class()

    config = load_config(["configs/quick.yaml"])
    budget = BUDGET[learner]
    settings = replace(config.train, backend="jax", timesteps=budget, eval_freq=budget // 2, checkpoint_every=0)
    if learner == "ppo":
        settings = replace(settings, ppo=replace(settings.ppo, **PPO_SHAPES, **PPO_FLOATS[index]))
    else:
        settings = replace(settings, dqn=replace(settings.dqn, **DQN_SHAPES, **DQN_FLOATS[index]))
    run_dir = out / f"{learner}-{index}"
    job = TrainingJob(run_dir, settings, config.train_seeds, list(config.eval_seeds)[:5], config.plant)
    registry.get(learner).trainer("jax")(job)
    metrics = json.loads((run_dir / "metrics.json").read_text())
    return {"compile_s": round(metrics["compile_s"], 2), "wall_s": round(metrics["wall_s"], 2)}


def run_trials(tree: Path, cache: Path, out: Path, learner: str, indices: list[int]) -> list[dict]:
    """`trial` of each index, one after another in one fresh process of `tree`'s code."""
    env = {**os.environ, "PYTHONPATH": str(tree), "JAX_COMPILATION_CACHE_DIR": str(cache)}
    code = (
        f"import json, sys; sys.path.insert(0, {str(ROOT / 'benchmarks')!r}); import bench_trial_compile as b; "
        f"from pathlib import Path; print(json.dumps([b.trial({learner!r}, i, Path({str(out)!r})) for i in {indices}]))"
    )
    started = time.perf_counter()
    done = subprocess.run([sys.executable, "-c", code], env=env, cwd=tree, capture_output=True, text=True)
    if done.returncode != 0:
        raise SystemExit(f"trials of {tree} failed:\n{done.stderr[-3000:]}")
    results = json.loads(done.stdout.strip().splitlines()[-1])
    results[0]["process_s"] = round(time.perf_counter() - started, 2)
    return results


def measure(tree: Path) -> dict:
    figures = {"tree": str(tree), "commit": _commit(tree)}
    with tempfile.TemporaryDirectory(prefix="trial-compile-") as scratch:
        for learner in ("ppo", "dqn"):
            cache, out = Path(scratch) / f"cache-{learner}", Path(scratch) / "runs"
            load = loadavg()
            first, same_process = run_trials(tree, cache, out, learner, [0, 1])
            (new_process,) = run_trials(tree, cache, out, learner, [2])
            figures[learner] = {
                "first (cold cache)": first,
                "same process, other floats": same_process,
                "new process, other floats": new_process,
                "loadavg": [load, loadavg()],
            }
    return figures


def _commit(tree: Path) -> str:
    done = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=tree, capture_output=True, text=True)
    return done.stdout.strip()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--before", type=Path, help="another tree (a worktree of an earlier commit) to measure first")
    args = parser.parse_args()
    figures = {"settings": {"ppo": [PPO_SHAPES, PPO_FLOATS], "dqn": [DQN_SHAPES, DQN_FLOATS], "budgets": BUDGET}}
    if args.before:
        figures["before"] = measure(args.before.resolve())
    figures["after"] = measure(ROOT)
    write_results("trial_compile", figures)


if __name__ == "__main__":
    main()
