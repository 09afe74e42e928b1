"""One training run: the job a learner is given (run directory, settings, seeds, plant,
demonstrations, BC start), its training environment, what identifies the training, its
learning curve and the metrics it finishes with."""

from __future__ import annotations

import dataclasses
import hashlib
import json
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import gymnasium as gym
import numpy as np

from envs import ENV_ID, numerics
from envs.params import PlantParams
from envs.settings import EvodemoError, InputError
from workloads.artifacts import format_seeds, remove_published, write_json
from workloads.folder_files import save_whole
from workloads.learners import registry
from workloads.learners.shared.train_settings import TrainSettings, deciding_settings
from workloads.run_layout import BC_POLICY_FILE, CHECKPOINT_DIR, LEARNING_CURVE_CSV, LEARNING_CURVE_FILE, METRICS_FILE

# The public API (docs/reference/api-*.md renders it from the docstrings).
__all__ = [
    "LearningCurve",
    "MissingDemonstrationsError",
    "TrainingJob",
    "finish",
    "make_training_env",
    "prepare",
    "training_identity",
]


Progress = Callable[[dict], None]
PROGRESS_EVERY = 2_000


class MissingDemonstrationsError(EvodemoError, ValueError):
    """A learner that learns from demonstrations was given none."""


@dataclass(frozen=True)
class TrainingJob:
    """Everything a learner needs besides its own settings."""

    run_dir: Path
    settings: TrainSettings
    train_seeds: Sequence[int]
    eval_seeds: Sequence[int]
    plant: PlantParams = field(default_factory=PlantParams)
    demonstrations: object | None = None
    """workloads.demos.Transitions for the learners that read demonstrations."""
    demo_fingerprint: dict | None = None
    bc_policy: Path | None = None
    """BC artifact directory, for the learners that start from BC."""
    progress: Progress | None = None
    timesteps: int | None = None
    """Overrides settings.timesteps when given."""
    run: int = 0
    """Which independent run of the learner this is (its seed is settings.seed)."""
    checkpoint_published: Callable[..., None] | None = None
    """Called as (directory, names) after a checkpoint is published in run_dir/checkpoint
    (names: the files that changed, None for all), so that a run directory kept on object
    storage gets it at once (orchestrator.run_dir.TrainingRun)."""
    noted: Mapping[str, object] = field(default_factory=dict)
    """Facts about where the run trained (the node) that metrics.json records after the results."""

    @property
    def budget(self) -> int:
        return self.timesteps if self.timesteps is not None else self.settings.timesteps

    def backend_of(self, learner: str) -> str:
        """The backend `learner` trains on in this job: train.backend if it has that one, else
        the reference backend (a learner outside the registry: train.backend)."""
        if learner not in registry.names():
            return self.settings.backend
        return registry.get(learner).backend_for(self.settings.backend)

    def require_demonstrations(self, learner: str):
        if self.demonstrations is None or len(self.demonstrations) == 0:
            raise MissingDemonstrationsError(
                f"{learner} learns from demonstrations and none were given; generate them first "
                "(evodemo demos generate --config ...)"
            )
        return self.demonstrations

    def require_bc_policy(self, learner: str) -> Path:
        if self.bc_policy is None:
            raise InputError(f"{learner} needs the run directory of a trained bc learner (bc_policy)")
        return Path(self.bc_policy)

    def report(self, learner: str, **fields) -> None:
        if self.progress is not None:
            self.progress({"learner": learner, **fields})


def prepare(job: TrainingJob) -> None:
    """Ready this process for the job: its numerics (NumericsError when this process's torch
    loaded under others), torch on `job.settings.torch_threads` threads, and the run's directory
    made. A train function calls it first."""
    numerics.enter(job.settings.numerics)
    import torch

    torch.set_num_threads(job.settings.torch_threads)
    job.run_dir.mkdir(parents=True, exist_ok=True)


def make_training_env(job: TrainingJob) -> gym.Env:
    """SortingPlant-v0 whose reset() draws scenario seeds from the train seeds."""
    return gym.make(ENV_ID, seed_pool=list(job.train_seeds), params=job.plant)


class LearningCurve:
    """Evaluations during training: (timesteps, mean, std, wall seconds)."""

    def __init__(self) -> None:
        self.rows: list[dict] = []
        self.started = time.perf_counter()

    def add(self, timesteps: int, returns: np.ndarray) -> dict:
        row = {
            "timesteps": int(timesteps),
            "eval_mean": float(np.mean(returns)),
            "eval_std": float(np.std(returns)),
            "wall_s": time.perf_counter() - self.started,
        }
        self.rows.append(row)
        return row

    def write(self, run_dir: Path) -> None:
        import pyarrow as pa
        import pyarrow.csv as pacsv
        import pyarrow.parquet as pq

        table = pa.Table.from_pylist(self.rows) if self.rows else pa.table({"timesteps": pa.array([], pa.int64())})
        save_whole(run_dir / LEARNING_CURVE_FILE, lambda target: pq.write_table(table, target))
        save_whole(run_dir / LEARNING_CURVE_CSV, lambda target: pacsv.write_csv(table, target))

    @property
    def best(self) -> dict | None:
        return max(self.rows, key=lambda r: r["eval_mean"]) if self.rows else None


def finish(job: TrainingJob, learner: str, curve: LearningCurve, started: float, extra: dict, checkpoints=None) -> dict:
    """Write the learning curve and metrics.json, then remove the run's checkpoint (a finished
    run keeps none); the metrics. `checkpoints` (a `Checkpoints`) says whether and from which
    step the run was resumed."""
    curve.write(job.run_dir)
    best = curve.best
    metrics = {
        "learner": learner,
        "backend": job.backend_of(learner),
        "timesteps": job.budget,
        "wall_s": time.perf_counter() - started,
        "best_eval_return_during_training": best["eval_mean"] if best else None,
        "demonstrations": job.demo_fingerprint,
        "resumed_from_step": checkpoints.resumed_from_step if checkpoints is not None else None,
        "resumes": checkpoints.resumes if checkpoints is not None else 0,
        "run": job.run,
        "seed": job.settings.seed,
        # The scenarios it learned from and was selected on: the benchmark refuses these.
        "seeds": {"train": format_seeds(job.train_seeds), "eval": format_seeds(job.eval_seeds)},
        **extra,
    }
    if metrics.get("env_steps") and metrics["wall_s"] > 0:
        metrics["env_steps_per_s"] = metrics["env_steps"] / metrics["wall_s"]
    metrics.update(job.noted)
    # What its floats depended on: the numerics this process trained under, the CPU, versions.
    metrics["numerics"] = numerics.record()
    write_json(job.run_dir / METRICS_FILE, metrics)
    remove_published(job.run_dir / CHECKPOINT_DIR)
    job.report(
        learner, timesteps=metrics["timesteps"] or job.budget, done=True, eval_return=metrics.get("kept_eval_return")
    )
    return metrics


def training_identity(job: TrainingJob, learner: str) -> str:
    """A digest of everything that decides a training run: a checkpoint resumes only the run
    it was made for."""
    in_registry = learner in registry.names()
    budget = registry.get(learner).budget_of(job.settings, job.timesteps) if in_registry else job.budget
    decided = deciding_settings(dict(job.settings.items()), learner)
    known = registry.settings_sections()
    key = {
        "learner": learner,
        "budget": budget,
        "shared": {key: value for key, value in decided.items() if key not in known},
        "sections": {key: dataclasses.asdict(value) for key, value in decided.items() if key in known},
        "train_seeds": [int(s) for s in job.train_seeds],
        "eval_seeds": [int(s) for s in job.eval_seeds],
        "plant": job.plant.to_dict(),
        "demonstrations": demonstrations_digest(job.demonstrations),
        "bc_policy": _file_digest(Path(job.bc_policy) / BC_POLICY_FILE) if job.bc_policy is not None else None,
    }
    return hashlib.sha256(json.dumps(key, sort_keys=True, default=str).encode()).hexdigest()


def demonstrations_digest(demonstrations) -> dict | None:
    """Count and sha256 of the demonstration transitions (None when there are none)."""
    if demonstrations is None:
        return None
    digest = hashlib.sha256()
    for name in ("obs", "action", "reward", "next_obs", "terminated", "truncated"):
        digest.update(np.ascontiguousarray(getattr(demonstrations, name)).tobytes())
    return {"transitions": len(demonstrations), "sha256": digest.hexdigest()}


def _file_digest(path: Path) -> str | None:
    return hashlib.sha256(path.read_bytes()).hexdigest() if path.is_file() else None
