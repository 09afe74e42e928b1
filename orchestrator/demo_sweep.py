"""Demonstration generation fanned out over scenario seeds: one Ray task per chunk of seeds,
each chunk committed to the store as soon as it finishes."""

from __future__ import annotations

import json
import math
import subprocess
import sys
import time
import traceback
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path

import numpy as np
import pyarrow as pa

from envs.params import OBS_SIZE
from orchestrator.config import ExperimentConfig
from orchestrator.ray_session import fan_out, node_id
from orchestrator.seeds import bounded_seeds
from orchestrator.store import EPISODES_SCHEMA, TRANSITIONS_SCHEMA, DemoStore, Part
from workloads.artifacts import package_version
from workloads.demos import Demonstration, demonstrate
from workloads.progress import progress_bar

MAX_CHUNK = 64
TASK_RETRIES = 3


@dataclass
class SweepOutcome:
    """What a sweep did: seeds requested, already stored, written now, accepted, failed."""

    requested: int
    skipped: int
    written: int = 0
    accepted: int = 0
    failed: dict[int, str] = field(default_factory=dict)
    wall_s: float = 0.0


def provenance() -> dict:
    """Package version and git revision (when this runs from a checkout)."""
    version = package_version()
    revision = None
    try:
        result = subprocess.run(
            ["git", "rev-parse", "HEAD"],
            cwd=Path(__file__).resolve().parent,
            capture_output=True,
            text=True,
            timeout=5,
        )
        if result.returncode == 0:
            revision = result.stdout.strip()
    except (OSError, subprocess.SubprocessError):
        pass
    return {"package_version": version, "git_revision": revision}


def _part_from(demos: list[Demonstration], config: ExperimentConfig, settings_id: str, origin: dict) -> Part:
    now = datetime.now(UTC)
    node = node_id()
    columns: dict[str, list] = {name: [] for name in EPISODES_SCHEMA.names}
    transition_tables = []
    for demo in demos:
        history = demo.ga.history
        values = {
            "seed": demo.scenario_seed,
            "settings_id": settings_id,
            "part_id": "",
            "ga_return": demo.ga.best_return,
            "rule_based_return": demo.rule_based_return,
            "random_return": demo.random_return,
            "margin": demo.margin,
            "accepted": demo.accepted,
            "actions": demo.ga.best_actions.tolist(),
            "history_max": history[:, 0].tolist(),
            "history_mean": history[:, 1].tolist(),
            "history_min": history[:, 2].tolist(),
            "ga_evaluations": demo.ga.evaluations,
            "horizon": config.horizon,
            "ga_settings": json.dumps(config.ga.to_dict(), sort_keys=True),
            "plant_params": json.dumps(config.plant.to_dict(), sort_keys=True),
            "package_version": origin["package_version"],
            "git_revision": origin["git_revision"],
            "node_id": node,
            "created_at": now,
            "wall_s": demo.wall_s,
            "ga_wall_s": demo.ga.wall_s,
        }
        for name, value in values.items():
            columns[name].append(value)
        if demo.transitions is not None:
            t = demo.transitions
            n = len(t.step)
            transition_tables.append(
                pa.table(
                    {
                        "seed": np.full(n, demo.scenario_seed, dtype=np.int64),
                        "settings_id": [settings_id] * n,
                        "part_id": [""] * n,
                        "step": t.step,
                        "obs": pa.FixedSizeListArray.from_arrays(t.obs.reshape(-1), OBS_SIZE).cast(
                            pa.list_(pa.float32())
                        ),
                        "action": t.action,
                        "reward": t.reward,
                        "next_obs": pa.FixedSizeListArray.from_arrays(t.next_obs.reshape(-1), OBS_SIZE).cast(
                            pa.list_(pa.float32())
                        ),
                        "terminated": t.terminated,
                        "truncated": t.truncated,
                    },
                    schema=TRANSITIONS_SCHEMA,
                )
            )
    episodes = pa.table(columns, schema=EPISODES_SCHEMA)
    transitions = pa.concat_tables(transition_tables) if transition_tables else TRANSITIONS_SCHEMA.empty_table()
    return Part(episodes, transitions)


def demo_chunk(seeds: list[int], config: ExperimentConfig, settings_id: str, origin: dict) -> tuple[Part, dict]:
    """Demonstrations of a chunk of seeds as a store part, and {seed: error} for seeds that failed."""
    demos, failed = [], {}
    for seed in seeds:
        try:
            demos.append(
                demonstrate(
                    seed,
                    config.ga,
                    horizon=config.horizon,
                    ga_seed=config.demos.ga_seed,
                    random_seed=config.demos.random_seed,
                    min_margin=config.demos.min_margin,
                    params=config.plant,
                )
            )
        except Exception as error:  # one bad seed must not sink the chunk; it is reported
            failed[seed] = f"{type(error).__name__}: {error}"
            traceback.print_exc(file=sys.stderr)
    return _part_from(demos, config, settings_id, origin), failed


def _chunks(seeds: list[int], size: int) -> list[list[int]]:
    return [seeds[i : i + size] for i in range(0, len(seeds), size)]


def chunk_size_for(n_seeds: int, workers: int, requested: int = 0) -> int:
    """Seeds per task: as requested, else about four tasks per worker, at most MAX_CHUNK."""
    if requested:
        return requested
    return max(1, min(MAX_CHUNK, math.ceil(n_seeds / (4 * workers))))


def generate(
    config: ExperimentConfig,
    store: DemoStore,
    seeds=None,
    *,
    address: str | None = None,
    workers: int | None = None,
    use_ray: bool = True,
    progress: bool = True,
) -> SweepOutcome:
    """Generate and store demonstrations for `seeds` (default: the config's demo_seeds),
    skipping seeds already stored under the same settings; InputError for more than MAX_SEEDS
    seeds, before any is generated."""
    started = time.perf_counter()
    settings_id = config.demo_settings_id()
    requested = bounded_seeds(seeds if seeds is not None else config.demo_seeds)
    done = store.stored_seeds(settings_id)
    todo = [s for s in requested if s not in done]
    report = SweepOutcome(requested=len(requested), skipped=len(requested) - len(todo))
    if not todo:
        report.wall_s = time.perf_counter() - started
        return report
    origin = provenance()
    bar = progress_bar(len(todo), "demonstrations", "seeds", enabled=progress)

    def record(chunk: list[int], outcome) -> None:
        if isinstance(outcome, BaseException):
            message = f"{type(outcome).__name__}: {outcome}"
            if use_ray:
                message = f"task failed after {TASK_RETRIES} retries: {message}"
            report.failed.update({seed: message for seed in chunk})
        else:
            part, failed = outcome
            written = store.commit(part)
            accepted = set(part.episodes.filter(part.episodes["accepted"])["seed"].to_pylist())
            report.written += len(written)
            report.accepted += len(accepted & set(written))
            report.failed.update(failed)
        bar.update(len(chunk))
        bar.set_postfix(accepted=report.accepted, failed=len(report.failed))

    try:
        with fan_out(use_ray, address, workers) as pool:
            chunks = _chunks(todo, chunk_size_for(len(todo), pool.workers, config.demos.chunk_size))
            shared = {"config": config, "settings_id": settings_id, "origin": origin}
            for chunk, outcome in pool.run(demo_chunk, chunks, shared, retries=TASK_RETRIES):
                record(chunk, outcome)
    finally:
        bar.close()
    report.wall_s = time.perf_counter() - started
    return report
