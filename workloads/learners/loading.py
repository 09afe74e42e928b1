"""Loading a trained learner's run directory as an agent with `predict(obs, deterministic=True)`.

The artifact's loader follows from the learner's registered artifact kind; agent.json is
checked (`workloads.artifacts.read_metadata`) before anything is unpickled.
"""

from __future__ import annotations

import pickle
import zipfile
from pathlib import Path

import numpy as np

from envs import SortingPlantEnv
from workloads.artifacts import BC_POLICY_FILE, SB3_MODEL_FILE, AgentLoadError, read_metadata
from workloads.baselines import check_observations, near_ties
from workloads.learners import registry
from workloads.run_layout import JAX_PARAMS_FILE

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


def load_bc_state(run_dir: Path, learner: str = "bc") -> dict:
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
    from workloads.learners.bc import bc_policy_for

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
        return getattr(stable_baselines3, algorithm).load(path, device="cpu")
    except DAMAGED as error:
        raise AgentLoadError(
            f"{path}: damaged, or not a model written by evodemo ({type(error).__name__}); retrain it"
        ) from None


LOADERS = {registry.SB3_ZIP: _load_sb3, registry.POLICY_STATE: _load_policy_state}


def _load_jax(run_dir: Path, learner: str, meta: dict):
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
    import jax

    from workloads.learners import jax_dqn, jax_ppo

    key = jax.random.PRNGKey(0)
    if meta.get("network") == "actor_critic":
        template = jax_ppo.init_params(key, meta["pi_arch"], meta["vf_arch"])
        return jax_ppo.JaxPolicyAgent(jax_ppo.load_state(path, template))
    if meta.get("network") == "q_network":
        return jax_dqn.JaxQAgent(jax_ppo.load_state(path, jax_dqn.init_params(key, meta["net_arch"])))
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
    backend = meta.get("backend", registry.REFERENCE_BACKEND)
    if backend != registry.REFERENCE_BACKEND:
        if backend not in spec.backends:
            raise AgentLoadError(
                f"{run_dir}: agent.json names backend {backend!r}, which {learner} does not have "
                f"({', '.join(spec.backends)})"
            )
        if meta.get("artifact") != JAX_PARAMS_FILE:
            raise AgentLoadError(
                f"{run_dir}: agent.json names artifact {meta.get('artifact')!r}, expected {JAX_PARAMS_FILE!r}"
            )
        return LoadedAgent(learner, _load_jax(run_dir, learner, meta), run_dir)
    if meta.get("artifact") != _artifact_file(spec.artifact):
        raise AgentLoadError(
            f"{run_dir}: agent.json names artifact {meta.get('artifact')!r}, expected {_artifact_file(spec.artifact)!r}"
        )
    return LoadedAgent(learner, LOADERS[spec.artifact](run_dir, learner, meta), run_dir)


def _artifact_file(kind: str) -> str:
    return SB3_MODEL_FILE if kind == registry.SB3_ZIP else BC_POLICY_FILE
