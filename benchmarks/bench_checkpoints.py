"""What a training checkpoint costs: seconds to write one (and to resume from it) and its size
on disk, for PPO, DQN and bcpi at the paper's settings.

    python benchmarks/bench_checkpoints.py      # about a minute, about 1.5 GB of temporary disk

DQN's checkpoint holds its replay buffer, which SB3 pickles at its full capacity whatever its
fill: measured at the paper's buffer_size (1,000,000) filled to the first checkpoint's
200,000 transitions and full, against a buffer of exactly the fill's capacity. bcpi's holds
every labelled state so far: measured at the paper's 1M plant steps and at 10M. The share
of training time is for the default checkpoint_every at the throughputs the settings'
docstring assumes (PPO 1,000 env steps/s, DQN 2,000/s, bcpi 50,000 plant steps/s; bcpi
checkpoints once an iteration, of 515,000 plant steps, at the most).

Goal: a checkpoint every checkpoint_every steps costs under 1% of the training time.
"""

from __future__ import annotations

import shutil
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch
from _common import PAPER_CONFIG, best_of, write_results

from orchestrator.config import load_config
from workloads.artifacts import CHECKPOINT_DIR
from workloads.learners.sb3.dqn_ppo import restore_sb3, save_sb3_checkpoint, sb3_model
from workloads.learners.shared.checkpoints import Checkpoints
from workloads.learners.shared.keep_best import KeepBest
from workloads.learners.shared.training_job import TrainingJob, make_training_env
from workloads.learners.torch_only.bc import bc_policy_for

REPEATS = 3
STEPS_PER_S = {"ppo": 1_000, "dqn": 2_000, "bcpi": 50_000}
LABELLED_PER_PLANT_STEP = 100 / 5150  # a fully branched episode: 100 labelled states for 5,150 plant steps


def disk_bytes(directory: Path) -> int:
    return sum(path.stat().st_size for path in directory.rglob("*") if path.is_file())


def paper_job(run_dir: Path, **train) -> TrainingJob:
    config = load_config([PAPER_CONFIG])
    return TrainingJob(
        run_dir=run_dir,
        settings=replace(config.train, **train),
        train_seeds=config.train_seeds,
        eval_seeds=config.eval_seeds,
        plant=config.plant,
    )


def figures(name: str, job: TrainingJob, write, resume=None, every: int | None = None) -> dict:
    """Best-of-REPEATS seconds of `write()` (one checkpoint) and `resume()`, and the size;
    `every`: budget units between checkpoints (default train.checkpoint_every)."""
    seconds = best_of(REPEATS, write)
    size = disk_bytes(job.run_dir / CHECKPOINT_DIR)
    every = every or job.settings.checkpoint_every
    row = {
        "write_s": round(seconds, 3),
        "disk_mb": round(size / 1e6, 2),
        "peak_disk_mb": round(2 * size / 1e6, 2),  # the previous checkpoint is kept until the new one is complete
        "share_of_training": round(seconds / (every / STEPS_PER_S[name.split("_")[0]]), 5),
    }
    if resume is not None:
        row["resume_s"] = round(best_of(REPEATS, resume), 3)
    return row


def sb3_figures(name: str, root: Path, algorithm: str, fill: int = 0, **dqn) -> dict:
    run_dir = root / name
    job = paper_job(run_dir)
    if dqn:
        job = replace(job, settings=job.settings.with_section("dqn", replace(job.settings.dqn, **dqn)))
    run_dir.mkdir(parents=True)
    model = sb3_model(job, algorithm)
    model.learn(2_048 if algorithm == "PPO" else 1)  # a PPO update, so the optimiser has its state
    if fill:
        buffer = model.replay_buffer
        rng = np.random.default_rng(0)
        buffer.observations[:fill] = rng.random(buffer.observations[:fill].shape, dtype=np.float32)
        buffer.next_observations[:fill] = buffer.observations[:fill]
        buffer.pos, buffer.full = fill % buffer.buffer_size, fill == buffer.buffer_size
    checkpoints = Checkpoints(job, algorithm.lower())
    keeper = KeepBest(job, algorithm.lower(), lambda: None)
    model.save(run_dir / "best_model.zip")
    keeper.best, keeper.best_mean = run_dir / "best_model.zip", 0.0

    def write() -> None:
        save_sb3_checkpoint(checkpoints, keeper, model, [], {})

    def resume() -> None:
        restore_sb3(sb3_model(job, algorithm), Checkpoints(job, algorithm.lower()).resumed, [])

    row = figures(name, job, write, resume)
    shutil.rmtree(run_dir)
    return row


def bcpi_figures(name: str, root: Path, plant_steps: int) -> dict:
    run_dir = root / name
    run_dir.mkdir(parents=True)
    job = paper_job(run_dir)
    policy = bc_policy_for(make_training_env(job), 0)
    optimizer = torch.optim.Adam(policy.parameters())
    policy.get_distribution(torch.zeros(1, 33)).distribution.logits.sum().backward()
    optimizer.step()
    states = int(plant_steps * LABELLED_PER_PLANT_STEP)
    rng = np.random.default_rng(0)
    iterations = [{"simulator_steps": i, "loss": 0.5, "eval_mean": None} for i in range(states // 10_000 + 1)]
    state = {
        "policy": policy.state_dict(),
        "optimizer": optimizer.state_dict(),
        "generator": torch.Generator().get_state(),
        "seed_rng": rng.bit_generator.state,
        "observations": torch.from_numpy(rng.random((states, 33), dtype=np.float32)),
        "labels": torch.from_numpy(rng.integers(0, 2, states)),
        "weights": torch.from_numpy(rng.random(states)),
        "iterations": iterations,
        "used": plant_steps,
        "evaluated": plant_steps,
    }
    checkpoints = Checkpoints(job, "bcpi")
    keeper = KeepBest(job, "bcpi", lambda: None)
    keeper.best, keeper.best_mean = policy.state_dict(), 0.0

    def resume() -> None:
        Checkpoints(job, "bcpi")

    # bcpi checkpoints at iteration boundaries only: an iteration of 100 branched episodes.
    every = max(job.settings.checkpoint_every, job.settings.bcpi.seeds_per_iteration * 5150)
    row = figures("bcpi", job, lambda: checkpoints.save(plant_steps, keeper, state), resume, every)
    row["labelled_states"] = states
    shutil.rmtree(run_dir)
    return row


def main() -> None:
    torch.set_num_threads(1)
    root = Path(tempfile.mkdtemp(prefix="bench-checkpoints-"))
    try:
        results = {
            "checkpoint_every": paper_job(root).settings.checkpoint_every,
            "ppo": sb3_figures("ppo", root, "PPO"),
            "dqn_buffer_1M_fill_200k": sb3_figures("dqn_1M_200k", root, "DQN", fill=200_000),
            "dqn_buffer_1M_full": sb3_figures("dqn_1M_full", root, "DQN", fill=1_000_000),
            "dqn_buffer_200k_fill_200k": sb3_figures("dqn_200k", root, "DQN", fill=200_000, buffer_size=200_000),
            "bcpi_1M_plant_steps": bcpi_figures("bcpi_1M", root, 1_000_000),
            "bcpi_10M_plant_steps": bcpi_figures("bcpi_10M", root, 10_000_000),
        }
    finally:
        shutil.rmtree(root, ignore_errors=True)
    write_results("checkpoints", results)


if __name__ == "__main__":
    started = time.perf_counter()
    main()
    print(f"{time.perf_counter() - started:.0f} s")
