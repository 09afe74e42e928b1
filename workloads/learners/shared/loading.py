"""Loading a trained learner's run directory as an agent with `predict(obs, deterministic=True)`.

agent.json is checked (`workloads.artifacts.read_metadata`) against the learner's and its
backend's declarations before anything is read; the backend's loader then reads the artifact:
each backend's loader lives in its folder (sb3/loading, torch_only/loading, compiled/loading),
named by the registry ("module:function").
"""

from __future__ import annotations

import pickle
import zipfile
from pathlib import Path

import numpy as np

from workloads.artifacts import BC_POLICY_FILE, AgentLoadError, read_metadata
from workloads.baselines import check_observations, near_ties
from workloads.learners import registry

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


def load_reference_agent(run_dir: Path, learner: str, meta: dict):
    """The agent of a run the reference backend trained: its learner's artifact kind decides
    how it is read (`registry.ARTIFACT_LOADERS`: a stable-baselines3 model.zip in sb3/, a torch
    policy state in torch_only/); AgentLoadError when it is damaged or foreign."""
    kind = registry.get(learner).artifact
    loader = registry.EntryPoint(registry.ARTIFACT_LOADERS[kind], learner, role="loader")
    return loader(run_dir, learner, meta)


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


# Moved to their backends' folders (issue 41); the old names work for one release.
_MOVED = {"load_compiled_agent": "workloads.learners.compiled.loading"}


def __getattr__(name: str):
    if name in _MOVED:
        import importlib
        import warnings

        warnings.warn(
            f"{__name__}.{name} is now {_MOVED[name]}.{name}; import that, the old name goes in the next release",
            DeprecationWarning,
            stacklevel=2,
        )
        return getattr(importlib.import_module(_MOVED[name]), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
