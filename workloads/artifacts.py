"""What a learner's run directory holds, and how it is read and written.

A run directory holds `agent.json` (learner, environment id, observation and action spaces,
package version, artifact file) next to the artifact: `model.zip` for stable-baselines3
learners (its serialised values are supplied by the loader, never unpickled:
workloads.learners.shared.loading) or `bc_policy.pt`, a
torch state dict of imitation's FeedForward32Policy (loaded with weights_only). It also holds
`metrics.json`, `config.yaml` (what decided the training), the learning curve, and
`demonstrations.json` for learners that learned from demonstrations. The metadata is checked
before anything is unpickled.

While it trains, a run directory also holds `checkpoint/`, everything a killed training
needs to resume (`workloads.learners.shared.checkpoints.Checkpoints` says what); it is written whole
with `publish_directory` and removed when the run finishes.
"""

from __future__ import annotations

import json
import os
import shutil
from collections.abc import Callable
from importlib import metadata
from pathlib import Path

import gymnasium as gym
import numpy as np

from envs import ENV_ID, SortingPlantEnv
from envs.settings import EvodemoError
from workloads.folder_files import read_plain, write_text_whole

# The layout's names are workloads.run_layout's; these are also read from here by older imports.
from workloads.run_layout import (  # noqa: F401
    AGENT_FILE,
    ARTIFACT_FILES,
    BC_POLICY_FILE,
    CHECKPOINT_DIR,
    METRICS_FILE,
    RESTORED_FILE,
    SB3_MODEL_FILE,
)


class AgentLoadError(EvodemoError, ValueError):
    """An artifact that is missing, damaged, of another learner, or made for another environment."""


def package_version() -> str:
    try:
        return metadata.version("evodemo")
    except metadata.PackageNotFoundError:
        return "unknown"


def space_description(env: gym.Env) -> dict:
    """What read_metadata compares before it unpickles anything."""
    obs, act = env.observation_space, env.action_space
    return {
        "observation_space": {"shape": list(obs.shape), "low": obs.low.tolist(), "high": obs.high.tolist()},
        "action_space": {"n": int(act.n)},
    }


def write_json(path: Path, payload: dict) -> None:
    """Write JSON whole under a new temporary name, then rename (never half a file, never
    through a link: workloads.folder_files.write_whole)."""
    write_text_whole(Path(path), json.dumps(payload, indent=2, default=_json_default) + "\n")


def read_json(path: Path):
    """What the JSON file at `path` holds, or None when there is no such file."""
    path = Path(path)
    return json.loads(path.read_text()) if path.is_file() else None


def publish_directory(target: Path, fill: Callable[[Path], None]) -> None:
    """Write directory `target` whole: `fill(directory)` writes the files into a temporary
    sibling (`.NAME.partial`), which is synced to disk and renamed to `target`. The directory
    it replaces is kept, renamed to `.NAME.previous`, until the new one is in place, so a
    reader (`published_directory`) finds the old or the new directory complete, never half
    of one, whenever the writer is killed."""
    target = Path(target)
    partial, previous = _sibling(target, "partial"), _sibling(target, "previous")
    shutil.rmtree(partial, ignore_errors=True)
    partial.mkdir(parents=True)
    fill(partial)
    _sync_tree(partial)
    if target.exists():
        # `target` is complete, so an older `previous` is no longer needed as a fallback.
        shutil.rmtree(previous, ignore_errors=True)
        target.rename(previous)
    partial.rename(target)
    _sync_directory(target.parent)
    shutil.rmtree(previous, ignore_errors=True)


def published_directory(target: Path) -> Path | None:
    """The complete directory `publish_directory` last wrote as `target`: `target` itself, or
    the one it replaces when the writer was killed between its two renames; None when there
    is none. A temporary `.NAME.partial` is never returned."""
    target = Path(target)
    for candidate in (target, _sibling(target, "previous")):
        if candidate.is_dir():
            return candidate
    return None


def remove_published(target: Path) -> None:
    """Remove `target` and the siblings `publish_directory` makes for it."""
    target = Path(target)
    for candidate in (target, _sibling(target, "previous"), _sibling(target, "partial")):
        shutil.rmtree(candidate, ignore_errors=True)


def _sibling(target: Path, role: str) -> Path:
    return target.with_name(f".{target.name}.{role}")


def _sync_tree(directory: Path) -> None:
    """fsync every file below `directory`, then the directories, so a rename publishes data on disk."""
    for root, _, files in os.walk(directory):
        for name in files:
            with open(Path(root) / name, "rb+") as handle:
                os.fsync(handle.fileno())
        _sync_directory(Path(root))


def _sync_directory(directory: Path) -> None:
    try:
        handle = os.open(directory, os.O_RDONLY)
    except OSError:  # some platforms cannot open a directory; the rename is still atomic
        return
    try:
        os.fsync(handle)
    except OSError:
        pass
    finally:
        os.close(handle)


def _json_default(value):
    if isinstance(value, (np.integer, np.floating)):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, Path):
        return str(value)
    raise TypeError(f"cannot write {type(value).__name__} as JSON")


def format_seeds(seeds) -> str:
    """Compact text of a seed collection: '1-5,9,12-13'."""
    ordered = sorted(set(int(s) for s in seeds))
    pieces, start = [], None
    for i, seed in enumerate(ordered):
        if start is None:
            start = seed
        if i + 1 == len(ordered) or ordered[i + 1] != seed + 1:
            pieces.append(str(start) if start == seed else f"{start}-{seed}")
            start = None
    return ",".join(pieces)


def write_agent_metadata(run_dir: Path, learner: str, env, artifact: str, plant, extra: dict | None = None) -> None:
    """agent.json of a trained learner."""
    write_json(
        run_dir / AGENT_FILE,
        {
            "learner": learner,
            "env_id": ENV_ID,
            "artifact": artifact,
            "package_version": package_version(),
            "plant": plant.to_dict(),
            **space_description(env),
            **(extra or {}),
        },
    )


def read_metadata(run_dir: Path, expected_learner: str | None = None) -> dict:
    """agent.json of a run directory, checked against this environment and package."""
    path = Path(run_dir) / AGENT_FILE
    text = read_plain(path, Path(run_dir))
    if text is None:
        raise AgentLoadError(f"{run_dir}: no {AGENT_FILE}; this is not a trained learner's run directory")
    restored = restored_record(Path(run_dir))
    if restored is not None:
        raise AgentLoadError(
            f"{run_dir}: restored from the results folder {restored.get('from')!r} without its weights; "
            "remove this run's folder and run the study again to train it"
        )
    try:
        meta = json.loads(text)
    except ValueError:
        raise AgentLoadError(f"{path}: not valid JSON") from None
    if not isinstance(meta, dict):
        raise AgentLoadError(f"{path}: not an evodemo agent description (expected a JSON object)")
    learner = meta.get("learner")
    if expected_learner is not None and learner != expected_learner:
        raise AgentLoadError(f"{run_dir}: the artifact is of learner {learner!r}, expected {expected_learner!r}")
    if meta.get("env_id") != ENV_ID:
        raise AgentLoadError(f"{run_dir}: the artifact was trained on {meta.get('env_id')!r}, not {ENV_ID}")
    expected_spaces = space_description(SortingPlantEnv())
    for key in ("observation_space", "action_space"):
        if meta.get(key) != expected_spaces[key]:
            raise AgentLoadError(f"{run_dir}: the artifact's {key} differs from {ENV_ID}'s; it cannot drive this plant")
    version = str(meta.get("package_version", ""))
    if version.split(".")[:2] != package_version().split(".")[:2]:
        raise AgentLoadError(
            f"{run_dir}: written by evodemo {version or 'unknown'}, this is {package_version()}; "
            "retrain it, or load it with the version that wrote it"
        )
    return meta


def restored_record(run_dir: Path) -> dict | None:
    """What a training run restored from a results folder records (RESTORED_FILE: where from,
    the fingerprint of its weights), None for a run that holds weights or was never restored."""
    run_dir = Path(run_dir)
    if not (run_dir / RESTORED_FILE).is_file() or any((run_dir / name).is_file() for name in ARTIFACT_FILES):
        return None
    record = read_json(run_dir / RESTORED_FILE)
    return record if isinstance(record, dict) else None


def restored_fingerprint(run_dir: Path) -> str | None:
    """The fingerprint a restored training run's benchmark rows carry (restored_record)."""
    record = restored_record(run_dir)
    return None if record is None else record.get("fingerprint")


def learner_of(run_dir: Path) -> str | None:
    """The learner named by a run directory's agent.json, or None when it has none."""
    path = Path(run_dir) / AGENT_FILE
    text = read_plain(path, Path(run_dir))
    if text is None:
        return None
    try:
        meta = json.loads(text)
    except ValueError:
        raise AgentLoadError(f"{path}: not valid JSON") from None
    learner = meta.get("learner") if isinstance(meta, dict) else None
    if not isinstance(learner, str):
        raise AgentLoadError(f"{path}: names no learner")
    return learner
