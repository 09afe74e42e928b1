"""Loading a trained learner's artifact as an agent with `predict(obs, deterministic=True)`.

A run directory holds `agent.json` (learner, environment id, observation and action spaces,
package version, artifact file) next to the artifact: `model.zip` for stable-baselines3
learners (it contains pickled objects: load only artifacts you trust), `bc_policy.pt` for
BC and bcpi (a torch state dict of imitation's FeedForward32Policy, loaded with weights_only). The
metadata is checked before anything is unpickled.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from envs import ENV_ID, SortingPlantEnv
from workloads.baselines import check_observations

AGENT_FILE = "agent.json"
SB3_MODEL_FILE = "model.zip"
BC_POLICY_FILE = "bc_policy.pt"
SB3_ALGORITHMS = ("DQN", "PPO")
# Learners whose artifact is a state dict of imitation's FeedForward32Policy.
POLICY_STATE_LEARNERS = ("bc", "bcpi")


class AgentLoadError(ValueError):
    """An artifact that is missing, of another learner, or made for another environment."""


def read_metadata(run_dir: Path, expected_learner: str | None = None) -> dict:
    """agent.json of a run directory, checked against this environment and package."""
    from workloads.training import package_version, space_description

    path = Path(run_dir) / AGENT_FILE
    if not path.is_file():
        raise AgentLoadError(f"{run_dir}: no {AGENT_FILE}; this is not a trained learner's run directory")
    try:
        meta = json.loads(path.read_text())
    except ValueError:
        raise AgentLoadError(f"{path}: not valid JSON") from None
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


class LoadedAgent:
    """A trained policy driven like the baselines: predict(obs, deterministic=True) -> (action, state)."""

    def __init__(self, name: str, policy, run_dir: Path) -> None:
        self.name = name
        self.run_dir = run_dir
        self._policy = policy

    def predict(self, obs, state=None, episode_start=None, deterministic: bool = True):
        batch, single = check_observations(obs, f"{self.name} agent")
        actions, state = self._policy.predict(batch.astype(np.float32), deterministic=deterministic)
        actions = np.asarray(actions).reshape(-1).astype(np.int64)
        return (actions[0] if single else actions), state


def load_bc_state(run_dir: Path, learner: str = "bc") -> dict:
    """The policy state dict from a run directory of `learner` (bc, or bcpi, which keeps BC's
    network); the metadata is checked first."""
    import torch

    read_metadata(run_dir, learner)
    return torch.load(Path(run_dir) / BC_POLICY_FILE, map_location="cpu", weights_only=True)


def load_agent(run_dir, expected_learner: str | None = None) -> LoadedAgent:
    """Load any learner's run directory as an agent; AgentLoadError on a mismatch."""
    run_dir = Path(run_dir)
    meta = read_metadata(run_dir, expected_learner)
    learner = meta["learner"]
    if learner in POLICY_STATE_LEARNERS:
        from workloads.learners import bc_policy_for

        policy = bc_policy_for(SortingPlantEnv(), seed=0)
        policy.load_state_dict(load_bc_state(run_dir, learner))
        policy.eval()
        return LoadedAgent(learner, policy, run_dir)
    algorithm = meta.get("algorithm")
    if algorithm not in SB3_ALGORITHMS:
        raise AgentLoadError(f"{run_dir}: learner {learner!r} names no loadable algorithm ({algorithm!r})")
    import stable_baselines3

    model_class = getattr(stable_baselines3, algorithm)
    model = model_class.load(run_dir / meta.get("artifact", SB3_MODEL_FILE), device="cpu")
    return LoadedAgent(learner, model, run_dir)
