"""The accepted demonstrations of a store as a Minari dataset (minari 0.5.x, Arrow backend).

One Minari episode per accepted (scenario seed, settings id): observations (T+1, 33) float32
are the stored `obs` rows followed by the last `next_obs`; actions, rewards, terminations and
truncations are the stored columns, value for value. Each episode's Minari `seed` is its
scenario seed, so `env.reset(seed=seed)` on the recovered environment starts the same scenario.

Minari reads its root only from the MINARI_DATASETS_PATH environment variable, so `root` is
applied by setting that variable while the dataset is written (not thread-safe). The dataset
is written under a hidden directory of the root (which Minari's listings skip) and moved to
its final name when complete, so a crash never leaves half a dataset under that name.
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import shutil
import uuid
import warnings
from importlib import metadata
from pathlib import Path

import gymnasium as gym
import numpy as np
import pyarrow as pa
import pyarrow.compute as pc

from envs import ENV_ID, OBS_SIZE
from orchestrator.errors import UserError
from orchestrator.store import DemoStore, StoreError, episode_filter
from orchestrator.store.files import store_identity

ALGORITHM_NAME = "evodemo genetic algorithm (best action sequence per scenario seed)"
EPISODE_COLUMNS = [
    "seed",
    "settings_id",
    "ga_return",
    "rule_based_return",
    "margin",
    "horizon",
    "ga_settings",
    "plant_params",
    "package_version",
    "git_revision",
]
# Minari warns about each of these left unset; leaving them unset is the caller's choice.
_OPTIONAL_FIELDS_WARNING = r"`(author|author_email|code_permalink)` is set to None"


def export_minari(
    store: DemoStore,
    dataset_id: str,
    *,
    seeds=None,
    settings_id: str | None = None,
    min_margin: float | None = None,
    root: str | os.PathLike | None = None,
    overwrite: bool = False,
    author: str | None = None,
    author_email: str | None = None,
    code_permalink: str | None = None,
) -> dict:
    """Write the accepted demonstrations of `store` as the Minari dataset `dataset_id`.

    Selects the accepted episodes, optionally only of `seeds`, of one `settings_id` and of
    margin at least `min_margin`. `root` is the Minari datasets directory (default:
    MINARI_DATASETS_PATH, else ~/.minari/datasets); the dataset goes to ROOT/<dataset_id>.
    Returns {"dataset_id", "path", "episodes", "steps", "settings_id", "seeds"}.

    Raises UserError for an id that is not NAMESPACE/NAME-vN, an existing dataset without
    `overwrite`, a selection with no accepted demonstrations, or a selection spanning several
    settings ids without `settings_id`; StoreError for a store whose transitions do not form
    whole episodes.
    """
    minari = _import_minari()
    namespace = _check_dataset_id(dataset_id)
    datasets_root = _datasets_root(root)
    final_path = datasets_root / dataset_id
    if final_path.exists() and not overwrite:
        raise UserError(
            f"Minari dataset {dataset_id!r} already exists at {final_path}; pass overwrite=True "
            "(--overwrite) to replace it, or give a new version (e.g. -v1)"
        )

    episodes = _selected_episodes(store, seeds, settings_id, min_margin)
    chosen_settings = episodes["settings_id"][0].as_py()
    scenario_seeds = episodes["seed"].to_pylist()
    transitions = store.transitions(seeds=scenario_seeds, settings_id=chosen_settings)
    buffers = _episode_buffers(store, scenario_seeds, transitions)

    dataset_metadata = _dataset_metadata(store, episodes, min_margin)
    description = _description(store, dataset_metadata, len(buffers))
    episode_metadata = _episode_metadata(episodes)
    requirements = _requirements(dataset_metadata["package_versions"])
    env = gym.make(ENV_ID, max_episode_steps=dataset_metadata["horizon"], **dataset_metadata["plant_params"])

    staging_root = datasets_root / f".evodemo-export-{uuid.uuid4().hex}"
    try:
        with _minari_root(staging_root), warnings.catch_warnings():
            warnings.filterwarnings("ignore", message=_OPTIONAL_FIELDS_WARNING, category=UserWarning)
            dataset = minari.create_dataset_from_buffers(
                dataset_id=dataset_id,
                buffer=buffers,
                env=env,
                eval_env=env,
                algorithm_name=ALGORITHM_NAME,
                author=author,
                author_email=author_email,
                code_permalink=code_permalink,
                description=description,
                data_format="arrow",
                requirements=requirements,
            )
            dataset.storage.update_metadata(dataset_metadata)
            dataset.storage.update_episode_metadata(episode_metadata, range(len(buffers)))
        with _minari_root(datasets_root):
            _publish(staging_root / dataset_id, final_path, namespace)
    finally:
        env.close()
        shutil.rmtree(staging_root, ignore_errors=True)
    return {
        "dataset_id": dataset_id,
        "path": str(final_path),
        "episodes": len(buffers),
        "steps": sum(len(b.rewards) for b in buffers),
        "settings_id": chosen_settings,
        "seeds": scenario_seeds,
    }


def _dataset_metadata(store: DemoStore, episodes: pa.Table, min_margin: float | None) -> dict:
    """The dataset's metadata: the settings the selected episodes (of one settings id) share,
    the selection, and where they come from."""
    package_versions = sorted(set(episodes["package_version"].to_pylist()))
    return {
        "env_id": ENV_ID,
        "settings_id": episodes["settings_id"][0].as_py(),
        "ga_settings": json.loads(episodes["ga_settings"][0].as_py()),
        "plant_params": json.loads(episodes["plant_params"][0].as_py()),
        "horizon": int(episodes["horizon"][0].as_py()),
        "min_margin": min_margin,
        "lowest_margin": float(pc.min(episodes["margin"]).as_py()),
        "package_versions": package_versions,
        "git_revisions": sorted({r for r in episodes["git_revision"].to_pylist() if r}),
        "scenario_seeds": episodes["seed"].to_pylist(),
        "source_store": store_identity(store.place.text),
        "exported_by": f"evodemo {_installed_version()}",
    }


def _description(store: DemoStore, dataset_metadata: dict, n_episodes: int) -> str:
    """The dataset's description for Minari, from its metadata."""
    min_margin = dataset_metadata["min_margin"]
    selection = f"margin over rule-based >= {min_margin}" if min_margin is not None else "every accepted seed"
    return (
        f"GA demonstrations on {ENV_ID} exported from the evodemo store {store_identity(store.place.text)}: "
        f"{n_episodes} scenario seeds ({selection}) of settings id {dataset_metadata['settings_id']}, "
        f"horizon {dataset_metadata['horizon']}, GA {json.dumps(dataset_metadata['ga_settings'], sort_keys=True)}. "
        "Each episode's seed is its scenario seed: env.reset(seed=seed) starts the same scenario."
    )


def _episode_metadata(episodes: pa.Table) -> list[dict]:
    """Each episode's own metadata, in the order of `episodes`."""
    return [
        {
            "settings_id": row["settings_id"],
            "ga_return": row["ga_return"],
            "rule_based_return": row["rule_based_return"],
            "margin": row["margin"],
            "package_version": row["package_version"],
        }
        for row in episodes.to_pylist()
    ]


def _requirements(package_versions: list[str]) -> list[str] | None:
    """The evodemo release the demonstrations were made with, when they name exactly one."""
    known_versions = [v for v in package_versions if v != "unknown"]
    return [f"evodemo=={known_versions[0]}"] if len(known_versions) == 1 else None


def _import_minari():
    try:
        import minari
    except ImportError:
        raise UserError(
            "exporting a Minari dataset needs minari with its Arrow backend: pip install 'evodemo[minari]'"
        ) from None
    return minari


def _check_dataset_id(dataset_id: str) -> str | None:
    """The namespace of a valid Minari dataset id (None without one); UserError otherwise."""
    from minari.dataset.minari_dataset import parse_dataset_id

    hint = "give NAMESPACE/NAME-vVERSION, e.g. sortingplant/ga-paper-v0"
    if not isinstance(dataset_id, str) or "//" in dataset_id:
        raise UserError(f"dataset id {dataset_id!r} is not a Minari dataset id; {hint}")
    # Minari 0.5.4 accepts an id without -vN in its pattern, then fails converting the version.
    if not re.search(r"-v\d+$", dataset_id):
        raise UserError(f"dataset id {dataset_id!r} has no version (-vN at the end); {hint}")
    try:
        namespace, _, _ = parse_dataset_id(dataset_id)
    except (ValueError, TypeError):  # TypeError: Minari's parser on an id like 'x/-v0'
        raise UserError(f"dataset id {dataset_id!r} is not a Minari dataset id; {hint}") from None
    return namespace


def _datasets_root(root: str | os.PathLike | None) -> Path:
    if root is None:
        root = os.environ.get("MINARI_DATASETS_PATH") or Path.home() / ".minari" / "datasets"
    path = Path(root).expanduser().resolve()
    if path.exists() and not path.is_dir():
        raise UserError(f"Minari root {str(path)!r} is a file; give a directory")
    path.mkdir(parents=True, exist_ok=True)
    return path


@contextlib.contextmanager
def _minari_root(path: Path):
    """MINARI_DATASETS_PATH set to `path` for the duration, then restored."""
    previous = os.environ.get("MINARI_DATASETS_PATH")
    os.environ["MINARI_DATASETS_PATH"] = str(path)
    try:
        yield
    finally:
        if previous is None:
            del os.environ["MINARI_DATASETS_PATH"]
        else:
            os.environ["MINARI_DATASETS_PATH"] = previous


def _selected_episodes(store: DemoStore, seeds, settings_id: str | None, min_margin: float | None) -> pa.Table:
    """Accepted episode rows of the selection, of one settings id, in seed order."""
    described = []
    if seeds is not None:
        seeds = sorted({int(s) for s in seeds})
        described.append(f"{len(seeds)} requested seeds")
    if min_margin is not None:
        described.append(f"margin >= {min_margin}")
    if settings_id is not None:
        described.append(f"settings id {settings_id}")
    selection = episode_filter(seeds, min_margin, accepted=True, settings_id=settings_id)
    episodes = store.episodes(selection, columns=EPISODE_COLUMNS)
    if episodes.num_rows == 0:
        where = f" for {', '.join(described)}" if described else ""
        raise UserError(
            f"store {store.location!r} has no accepted demonstrations{where}; "
            "generate some (evodemo demos generate) or widen the selection"
        )
    counts = episodes.group_by("settings_id").aggregate([("seed", "count")]).sort_by("settings_id")
    if counts.num_rows > 1:
        listed = ", ".join(
            f"{sid} ({n} seeds)"
            for sid, n in zip(counts["settings_id"].to_pylist(), counts["seed_count"].to_pylist(), strict=True)
        )
        raise UserError(
            f"store {store.location!r} holds accepted demonstrations of {counts.num_rows} settings ids: "
            f"{listed}; choose one with settings_id= (--settings-id)"
        )
    return episodes.sort_by("seed")


def _episode_buffers(store: DemoStore, scenario_seeds: list[int], transitions: pa.Table) -> list:
    """One Minari episode buffer per scenario seed, from transitions in (seed, step) order;
    StoreError naming the seed if its rows are not one whole episode."""
    from minari.data_collector.episode_buffer import EpisodeBuffer

    seed = transitions["seed"].to_numpy()
    step = transitions["step"].to_numpy()
    obs = _observations(transitions["obs"])
    next_obs = _observations(transitions["next_obs"])
    # The action space is Discrete(2), whose dtype (int64) is what Minari stores.
    action = transitions["action"].to_numpy().astype(np.int64)
    reward = transitions["reward"].to_numpy()
    terminated = transitions["terminated"].to_numpy(zero_copy_only=False)
    truncated = transitions["truncated"].to_numpy(zero_copy_only=False)
    buffers = []
    for scenario_seed in scenario_seeds:
        start, end = np.searchsorted(seed, [scenario_seed, scenario_seed + 1])
        where = f"store {store.location!r}, scenario seed {scenario_seed}"
        if start == end:
            raise StoreError(f"{where}: accepted but has no transitions; run 'evodemo demos verify --store ...'")
        if not np.array_equal(step[start:end], np.arange(end - start)):
            raise StoreError(f"{where}: steps are not 0..{end - start - 1} once each; run 'evodemo demos verify'")
        # Minari keeps T+1 observations, so each next_obs must be the obs of the step after it.
        if obs[start + 1 : end].tobytes() != next_obs[start : end - 1].tobytes():
            raise StoreError(f"{where}: the next_obs of a step differs from the obs of the step after it")
        buffers.append(
            EpisodeBuffer(
                seed=int(scenario_seed),
                observations=np.concatenate([obs[start:end], next_obs[end - 1 : end]]),
                actions=action[start:end],
                rewards=reward[start:end],
                terminations=terminated[start:end],
                truncations=truncated[start:end],
            )
        )
    return buffers


def _observations(column: pa.ChunkedArray) -> np.ndarray:
    """A list<float32> column of 33 values a row as a (rows, 33) float32 array."""
    flat = pc.list_flatten(column).to_numpy(zero_copy_only=False)
    return flat.reshape(-1, OBS_SIZE).astype(np.float32, copy=False)


def _publish(staged: Path, final_path: Path, namespace: str | None) -> None:
    """Move a complete dataset to its final name (under the Minari root now in force); an
    existing dataset there is moved aside first and deleted only once the new one is in place."""
    from minari.namespace import create_namespace, list_local_namespaces

    if namespace is not None and namespace not in list_local_namespaces():
        create_namespace(namespace)
    final_path.parent.mkdir(parents=True, exist_ok=True)
    replaced = None
    if final_path.exists():
        replaced = final_path.parent / f".evodemo-replaced-{uuid.uuid4().hex}-{final_path.name}"
        final_path.rename(replaced)
    try:
        staged.rename(final_path)
    except OSError:
        if replaced is not None:
            replaced.rename(final_path)
        raise
    if replaced is not None:
        shutil.rmtree(replaced, ignore_errors=True)


def _installed_version() -> str:
    try:
        return metadata.version("evodemo")
    except metadata.PackageNotFoundError:
        return "unknown"
