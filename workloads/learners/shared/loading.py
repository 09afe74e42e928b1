"""Loading a trained learner's run directory as an agent with `predict(obs, deterministic=True)`.

The artifact's loader follows from the learner's registered artifact kind; agent.json is
checked (`workloads.artifacts.read_metadata`) before anything is unpickled.
"""

from __future__ import annotations

import contextlib
import dataclasses
import io
import json
import os
import pickle
import zipfile
from pathlib import Path

import numpy as np

from envs import SortingPlantEnv
from workloads.artifacts import AGENT_FILE, BC_POLICY_FILE, SB3_MODEL_FILE, AgentLoadError, read_metadata
from workloads.baselines import check_observations, near_ties
from workloads.folder_files import read_plain
from workloads.learners import registry
from workloads.run_layout import CONFIG_FILE, JAX_PARAMS_FILE

# What the deserialisers raise on a damaged or foreign file. The error is reported by its type
# alone: their own messages can advise loading the file with fewer safety checks.
DAMAGED = (
    zipfile.BadZipFile,
    pickle.UnpicklingError,
    EOFError,
    AssertionError,
    KeyError,
    ValueError,
    TypeError,
    AttributeError,
    ImportError,
    RuntimeError,
)


class LoadedAgent:
    """A trained policy driven like the baselines: predict(obs, deterministic=True) -> (action, state)."""

    def __init__(self, name: str, policy, run_dir: Path) -> None:
        self.name = name
        self.run_dir = run_dir
        self._policy = policy

    def predict(self, obs, state=None, episode_start=None, deterministic: bool = True):
        """Actions of observations (33,) or (n, 33); of a batch, row p is the action
        observation p gets alone: a near tie of the batch's action values (which a batched
        forward pass may round the other way) is decided again on its observation alone."""
        batch, single = check_observations(obs, f"{self.name} agent")
        batch = batch.astype(np.float32)
        actions, state = self._policy.predict(batch, deterministic=deterministic)
        actions = np.asarray(actions).reshape(-1).astype(np.int64)
        if single:
            return actions[0], state
        # A JAX agent (its `scores`) decides its near ties itself.
        if deterministic and not hasattr(self._policy, "scores"):
            for row in near_ties(self._action_values(batch)):
                alone, _ = self._policy.predict(batch[row : row + 1], deterministic=True)
                actions[row] = int(np.asarray(alone).reshape(-1)[0])
        return actions, state

    def _action_values(self, batch: np.ndarray) -> np.ndarray:
        """(n, 2) values whose argmax is the deterministic action: a DQN's Q-values, an
        actor-critic's action probabilities (SB3's PPO, BC's and bcpi's policies)."""
        import torch

        policy = getattr(self._policy, "policy", self._policy)
        with torch.no_grad():
            observations = torch.as_tensor(batch)
            if hasattr(policy, "q_net"):
                return policy.q_net(observations).numpy()
            return policy.get_distribution(observations).distribution.probs.numpy()


def load_bc_state(run_dir: Path, learner: str = registry.BC) -> dict:
    """The policy state dict from a run directory of `learner` (bc, or another learner whose
    artifact is a policy state); the metadata is checked first."""
    import torch

    read_metadata(run_dir, learner)
    path = Path(run_dir) / BC_POLICY_FILE
    try:
        return torch.load(path, map_location="cpu", weights_only=True)
    except FileNotFoundError:
        raise AgentLoadError(f"{run_dir}: no {BC_POLICY_FILE}; the run directory is incomplete, retrain it") from None
    except DAMAGED as error:
        raise AgentLoadError(
            f"{path}: damaged, or not a policy state dict written by evodemo ({type(error).__name__}); retrain it"
        ) from None


def _load_policy_state(run_dir: Path, learner: str, meta: dict):
    from workloads.learners.torch_only.bc import bc_policy_for

    policy = bc_policy_for(SortingPlantEnv(), seed=0)
    state = load_bc_state(run_dir, learner)
    try:
        policy.load_state_dict(state)
    except DAMAGED as error:
        raise AgentLoadError(
            f"{Path(run_dir) / BC_POLICY_FILE}: holds no state dict of this learner's network "
            f"({type(error).__name__}); it is damaged or foreign, retrain it"
        ) from None
    policy.eval()
    return policy


def _load_sb3(run_dir: Path, learner: str, meta: dict):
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

LOADERS = {registry.SB3_ZIP: _load_sb3, registry.POLICY_STATE: _load_policy_state}


def _check_architecture(run_dir: Path, meta: dict) -> None:
    """AgentLoadError naming agent.json when a network it describes is not a list of at most
    MAX_LAYERS whole widths from 1 to MAX_LAYER_WIDTH (the limits of the settings that train one)."""
    from workloads.learners.shared.train_settings import MAX_LAYER_WIDTH, MAX_LAYERS

    for field in ("pi_arch", "vf_arch", "net_arch"):
        if field not in meta:
            continue
        widths = meta[field]
        plain = isinstance(widths, list) and 0 < len(widths) <= MAX_LAYERS
        if not plain or not all(type(w) is int and 1 <= w <= MAX_LAYER_WIDTH for w in widths):
            raise AgentLoadError(
                f"{Path(run_dir) / AGENT_FILE}: {field} is {widths!r}, not a list of at most {MAX_LAYERS} layer widths "
                f"from 1 to {MAX_LAYER_WIDTH}; it is damaged or foreign, retrain the run"
            )


def load_reference_agent(run_dir: Path, learner: str, meta: dict):
    """The agent of a run the reference backend trained: its learner's artifact kind decides
    how it is read (a stable-baselines3 model.zip, or a torch policy state); AgentLoadError
    when it is damaged or foreign."""
    return LOADERS[registry.get(learner).artifact](run_dir, learner, meta)


def load_compiled_agent(run_dir: Path, learner: str, meta: dict):
    """The agent of a run the compiled backend trained (workloads.learners.compiled.backend): its
    kept parameters, of the networks agent.json (`meta`) describes; AgentLoadError when they
    are missing, damaged or of other networks."""
    _check_architecture(run_dir, meta)
    path = run_dir / JAX_PARAMS_FILE
    if not path.is_file():
        raise AgentLoadError(f"{run_dir}: no {JAX_PARAMS_FILE}; the run directory is incomplete, retrain it")
    try:
        return _jax_agent(path, meta)
    except (OSError, *DAMAGED) as error:
        raise AgentLoadError(
            f"{path}: damaged, or not the parameters agent.json describes ({type(error).__name__}); retrain it"
        ) from None


def _jax_agent(path: Path, meta: dict):
    """The agent of a compiled run's parameters at `path`, its networks as agent.json (`meta`)
    says; ValueError when the file holds other networks."""
    from workloads.learners.compiled import dqn as jax_dqn
    from workloads.learners.compiled import ppo as jax_ppo

    for agent_class in (jax_ppo.JaxPolicyAgent, jax_dqn.JaxQAgent):
        if meta.get("network") == agent_class.network:
            return agent_class.from_file(path, meta)
    raise ValueError(f"unknown network {meta.get('network')!r}")


def load_agent(run_dir, expected_learner: str | None = None) -> LoadedAgent:
    """Load any registered learner's run directory as an agent; AgentLoadError on a mismatch."""
    run_dir = Path(run_dir)
    meta = read_metadata(run_dir, expected_learner)
    learner = meta["learner"]
    try:
        spec = registry.get(learner)
    except ValueError:
        raise AgentLoadError(
            f"{run_dir}: learner {learner!r} is not one this version knows ({', '.join(registry.names())})"
        ) from None
    # A run trained before backends existed names none: the reference backend trained it.
    backend = meta.get("backend", registry.REFERENCE_BACKEND)
    if not isinstance(backend, str) or backend not in spec.backends:
        raise AgentLoadError(
            f"{run_dir}: agent.json names backend {backend!r}, which {learner} does not have "
            f"({', '.join(spec.backends)})"
        )
    expected = registry.artifact_file(spec, backend)
    if meta.get("artifact") != expected:
        raise AgentLoadError(f"{run_dir}: agent.json names artifact {meta.get('artifact')!r}, expected {expected!r}")
    return LoadedAgent(learner, registry.backend(backend).load(run_dir, learner, meta), run_dir)


def _artifact_file(kind: str) -> str:
    return registry.ARTIFACT_FILES[kind]
