"""Loading a run of a stable-baselines3 learner (dqn, dqnrb, ppo, ppobc, dqn_sym, dqfd,
ppobc_kl): its `model.zip`, with nothing of the archive unpickled (the serialised values are
given from the plant and the run's config.yaml, the weights read with weights_only); the
reference backend's loader of the SB3_ZIP artifact kind (`registry.ARTIFACT_LOADERS`)."""

from __future__ import annotations

import contextlib
import dataclasses
import io
import json
import os
import zipfile
from pathlib import Path

from envs import SortingPlantEnv
from workloads.artifacts import SB3_MODEL_FILE, AgentLoadError
from workloads.folder_files import read_plain
from workloads.learners import registry
from workloads.learners.shared.loading import DAMAGED
from workloads.run_layout import CONFIG_FILE


def load_sb3_agent(run_dir: Path, learner: str, meta: dict):
    """The stable-baselines3 model of a run (its learner's sb3_algorithm); AgentLoadError when
    it is damaged or foreign."""
    import stable_baselines3

    spec = registry.get(learner)
    algorithm = meta.get("algorithm")
    if algorithm != spec.sb3_algorithm:
        raise AgentLoadError(f"{run_dir}: learner {learner!r} names no loadable algorithm ({algorithm!r})")
    path = run_dir / SB3_MODEL_FILE
    if not path.is_file():
        raise AgentLoadError(f"{run_dir}: no {SB3_MODEL_FILE}; the run directory is incomplete, retrain it")
    if not zipfile.is_zipfile(path):
        raise AgentLoadError(f"{path}: damaged, or not a stable-baselines3 model archive; retrain it")
    try:
        supplied = _sb3_supplied(path, algorithm, run_dir)
        with _weights_only():
            return getattr(stable_baselines3, algorithm).load(path, device="cpu", custom_objects=supplied)
    except AgentLoadError:
        raise
    except DAMAGED as error:
        raise AgentLoadError(
            f"{path}: damaged, or not a model written by evodemo ({type(error).__name__}); retrain it"
        ) from None


# What an evodemo model's archive holds serialised with cloudpickle (stable-baselines3 2.2's DQN
# and PPO), and what this project gives in its place: nothing in a model.zip is unpickled.
_SB3_UNUSED_FOR_PLAY = (
    "_last_obs",
    "_last_original_obs",
    "_last_episode_starts",
    "ep_info_buffer",
    "ep_success_buffer",
    # The demonstration settings of the DQN learners that keep their demonstrations (DemoDQN
    # of workloads.learners.sb3.demo_dqn): how they learned, nothing their greedy play reads.
    "demo_settings",
)


def _sb3_supplied(path: Path, algorithm: str, run_dir: Path) -> dict:
    """custom_objects for stable-baselines3's load: every value the archive's `data` holds
    serialised with cloudpickle, supplied by this project from the plant and the run's own
    settings (its config.yaml), so that no value of the file is deserialised; AgentLoadError
    for a serialised value evodemo never writes, and for weights that are not plain tensors."""
    import stable_baselines3
    import torch
    from stable_baselines3.common.buffers import ReplayBuffer, RolloutBuffer
    from stable_baselines3.common.type_aliases import TrainFreq, TrainFrequencyUnit
    from stable_baselines3.common.utils import constant_fn, get_linear_fn

    with zipfile.ZipFile(path) as archive:
        data = json.loads(archive.read("data"))
        for name in archive.namelist():
            if name.endswith(".pth"):
                torch.load(io.BytesIO(archive.read(name)), map_location="cpu", weights_only=True)
    if not isinstance(data, dict):
        raise TypeError("data is not a JSON object")
    env, settings = SortingPlantEnv(), _sb3_settings(run_dir, algorithm)
    own = {
        "observation_space": env.observation_space,
        "action_space": env.action_space,
        "policy_class": getattr(stable_baselines3, algorithm).policy_aliases["MlpPolicy"],
        "lr_schedule": constant_fn(float(settings.learning_rate)),
        **dict.fromkeys(_SB3_UNUSED_FOR_PLAY),
    }
    if algorithm == "DQN":
        own["replay_buffer_class"] = ReplayBuffer
        own["train_freq"] = TrainFreq(int(settings.train_freq), TrainFrequencyUnit.STEP)
        own["exploration_schedule"] = get_linear_fn(
            settings.exploration_initial_eps, settings.exploration_final_eps, settings.exploration_fraction
        )
    else:
        own["rollout_buffer_class"] = RolloutBuffer
        own["clip_range"] = constant_fn(float(settings.clip_range))
    serialised = sorted(k for k, v in data.items() if isinstance(v, dict) and ":serialized:" in v)
    foreign = [name for name in serialised if name not in own]
    if foreign:
        raise AgentLoadError(
            f"{path}: holds serialised values evodemo does not write ({', '.join(foreign)}); it is foreign, retrain it"
        )
    return {name: own[name] for name in serialised}


def _sb3_settings(run_dir: Path, algorithm: str):
    """The run's DQN or PPO settings from its config.yaml (what decided it), the defaults when
    it holds none."""
    import yaml

    from workloads.learners.sb3.dqn_ppo_settings import DQNSettings, PPOSettings

    kind = DQNSettings if algorithm == "DQN" else PPOSettings
    section = next(name for name, cls in registry.settings_sections().items() if cls is kind)
    path = Path(run_dir) / CONFIG_FILE
    text = read_plain(path, Path(run_dir))
    try:
        plain = yaml.safe_load(text) if text else None
    except yaml.YAMLError as error:
        raise AgentLoadError(f"{path}: not a config evodemo writes ({type(error).__name__}); retrain the run") from None
    found = ((plain or {}).get("train") or {}).get(section) if isinstance(plain, dict) else None
    if not isinstance(found, dict):
        return kind()
    fields = {f.name for f in dataclasses.fields(kind)}
    return kind(**{k: tuple(v) if isinstance(v, list) else v for k, v in found.items() if k in fields})


@contextlib.contextmanager
def _weights_only():
    """torch.load within the block reads tensors and plain data only, whatever its caller
    (stable-baselines3's load) asks for."""
    before = os.environ.get(_FORCE_WEIGHTS_ONLY)
    os.environ[_FORCE_WEIGHTS_ONLY] = "1"
    try:
        yield
    finally:
        if before is None:
            os.environ.pop(_FORCE_WEIGHTS_ONLY, None)
        else:
            os.environ[_FORCE_WEIGHTS_ONLY] = before


_FORCE_WEIGHTS_ONLY = "TORCH_FORCE_WEIGHTS_ONLY_LOAD"
