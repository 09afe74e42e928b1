"""The speed cost of portable numerics (train.numerics: portable, envs/numerics.py) against
native ones: PPO and DQN on the JAX backend and BC on torch, with the paper's settings, seeds
and plant (configs/paper.yaml).

    python benchmarks/bench_numerics.py                    # 100,000 env steps of PPO and DQN, BC's epochs, 3 repeats
    python benchmarks/bench_numerics.py --timesteps 20000  # quicker
    python benchmarks/bench_numerics.py --repeats 5 --note "quiet machine"

What is timed is a whole run of a fixed budget: a fresh process that starts under the numerics
measured (as a Ray worker does), with an empty JAX compilation cache, imports, builds,
compiles, trains, evaluates and saves one run on one core. Its wall seconds and its CPU
seconds (user and system, of the process and its threads, read from the parent's rusage of
its children: a difference of two readings of a counter that only grows) are what it cost.
The runs alternate: repeat i trains native then portable when i is even, portable then
native when odd, so a load that drifts over the benchmark weighs on both alike. Figures, per
learner and numerics: the median of the repeats with their minimum and maximum; and the cost,
portable over native (1.10 is 10 % slower), as the ratio of the medians and as the median,
minimum and maximum of the ratios of the runs trained back to back. The training's own
figures are kept beside them (`train_s`: the trainer's wall seconds less its compile's,
`compile_s`), and each run's artifact fingerprint (the first 16 hex digits of its SHA-256:
the same within one numerics, repeat after repeat, on one machine). The load average before
and after each run is recorded: on a machine shared with other work the wall seconds swing
with it, the CPU seconds far less. BC trains on transitions of random actions on 40 train
seeds (its speed does not depend on what it imitates), for the paper's number of epochs.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time

from _common import PAPER_CONFIG, ROOT, write_results

sys.path.insert(0, str(ROOT))

LEARNERS = ("ppo", "dqn", "bc")
SETTINGS = ("native", "portable")
BC_SEEDS = 40
BC_EPISODE_STEPS = 300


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
    """Train `learner` once in this process (its numerics are its environment's); the
    training's own figures and the fingerprint of the artifact it saved."""
    from dataclasses import replace
    from pathlib import Path

    from envs import numerics
    from orchestrator.config import load_config
    from workloads.learners import registry
    from workloads.learners.shared.training_job import TrainingJob
    from workloads.run_layout import ARTIFACT_FILES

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
    (artifact,) = [Path(out) / name for name in ARTIFACT_FILES if (Path(out) / name).is_file()]
    compile_s = metrics.get("compile_s") or 0.0
    return {
        "numerics": setting,
        "train_s": round(metrics["wall_s"] - compile_s, 2),
        "compile_s": round(compile_s, 2),
        "env_steps": metrics.get("env_steps"),
        "kept_eval_return": metrics.get("kept_eval_return"),
        "fingerprint": hashlib.sha256(artifact.read_bytes()).hexdigest()[:16],
    }


def whole_run(learner: str, setting: str, timesteps: int) -> dict:
    """train_one in a fresh process under `setting`, with an empty compilation cache: its wall
    and CPU seconds as the parent saw them, and the training's figures."""
    from envs import numerics

    with tempfile.TemporaryDirectory(prefix="bench-numerics-") as scratch:
        env = {
            **{key: value for key, value in os.environ.items() if key not in numerics.environment(numerics.PORTABLE)},
            **numerics.environment(setting),
            "JAX_COMPILATION_CACHE_DIR": os.path.join(scratch, "jax-cache"),
            "PYTHONPATH": str(ROOT),
        }
        command = [sys.executable, __file__, "--child", learner, "--timesteps", str(timesteps)]
        load_before = os.getloadavg()[0]
        used_before = resource.getrusage(resource.RUSAGE_CHILDREN)
        started = time.perf_counter()
        done = subprocess.run(
            [*command, "--out", os.path.join(scratch, "run")], env=env, capture_output=True, text=True
        )
        wall_s = time.perf_counter() - started
        used_after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if done.returncode != 0:
        raise SystemExit(f"{learner} under {setting} numerics failed:\n{done.stderr[-3000:]}")
    cpu_s = (used_after.ru_utime - used_before.ru_utime) + (used_after.ru_stime - used_before.ru_stime)
    figures = json.loads(done.stdout.strip().splitlines()[-1])
    load = [round(load_before, 2), round(os.getloadavg()[0], 2)]
    return {"wall_s": round(wall_s, 2), "cpu_s": round(cpu_s, 2), "load_1min": load, **figures}


def spread(values: list[float]) -> dict:
    """The median, minimum and maximum of `values`."""
    return {"median": round(statistics.median(values), 3), "min": round(min(values), 3), "max": round(max(values), 3)}


def summarise(runs: dict[str, list[dict]]) -> dict:
    """Per numerics: the spread of wall and CPU seconds over the repeats; the cost, portable
    over native, as the ratio of the medians and the spread of the back-to-back ratios."""
    found = {}
    for setting in SETTINGS:
        found[setting] = {measure: spread([run[measure] for run in runs[setting]]) for measure in ("wall_s", "cpu_s")}
        found[setting]["fingerprints"] = sorted({run["fingerprint"] for run in runs[setting]})
    for measure in ("wall_s", "cpu_s"):
        ratios = [p[measure] / n[measure] for p, n in zip(runs["portable"], runs["native"], strict=True)]
        found[f"portable_over_native_{measure}"] = {
            "of_medians": round(found["portable"][measure]["median"] / found["native"][measure]["median"], 3),
            "pairs": spread(ratios),
        }
    return found


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--timesteps", type=int, default=100_000, help="env steps of PPO and DQN")
    parser.add_argument("--repeats", type=int, default=3, help="whole runs of each (learner, numerics)")
    parser.add_argument("--only", choices=LEARNERS, help="one learner")
    parser.add_argument("--note", default="", help="what the machine was doing meanwhile, kept in the JSON")
    parser.add_argument("--child", choices=LEARNERS, help=argparse.SUPPRESS)
    parser.add_argument("--out", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        print(json.dumps(train_one(args.child, args.timesteps, args.out)))
        return
    learners = [args.only] if args.only else list(LEARNERS)
    figures = {"timesteps": args.timesteps, "repeats": args.repeats, "note": args.note}
    runs = {learner: {setting: [] for setting in SETTINGS} for learner in learners}
    for repeat in range(args.repeats):
        order = SETTINGS if repeat % 2 == 0 else SETTINGS[::-1]
        for learner in learners:
            for setting in order:
                run = whole_run(learner, setting, args.timesteps)
                print(f"repeat {repeat} {learner} {setting}: {run}", file=sys.stderr, flush=True)
                runs[learner][setting].append(run)
    for learner in learners:
        figures[learner] = {**summarise(runs[learner]), "runs": runs[learner]}
    write_results("numerics", figures)


if __name__ == "__main__":
    main()
