"""Evaluation on the eval seeds during training, keeping the best model, and the paper's
last step (the final and the best model compared, the better one kept)."""

from __future__ import annotations

import copy
from collections.abc import Callable, Sequence

import numpy as np

from envs import HORIZON
from envs.params import PlantParams
from workloads.artifacts import (
    BC_POLICY_FILE,
    write_agent_metadata,
)
from workloads.evaluation.episodes import play_seeds
from workloads.folder_files import save_whole
from workloads.learners.shared.training_job import LearningCurve, TrainingJob

# The public API (docs/reference/api-*.md renders it from the docstrings).
__all__ = [
    "KeepBest",
    "evaluate",
    "restore_state",
    "save_policy_file",
    "save_policy_state",
    "state_snapshot",
]


def evaluate(agent, seeds: Sequence[int], plant: PlantParams | None = None) -> np.ndarray:
    """Returns of `agent` (deterministic actions) on one 100-step episode per seed, the
    seeds played in lockstep (`workloads.evaluation.episodes.play_seeds`)."""
    return np.array([episode.episode_return for episode in play_seeds(agent, seeds, HORIZON, plant)])


class KeepBest:
    """Evaluation on the eval seeds during training, keeping the best model, and the paper's
    last step: the final and the best model compared on the final evaluation episodes, the
    better one kept.

    `snapshot()` returns something `restore(snapshot)` turns back into an agent (a saved
    best_model.zip and its loader, or a copied state dict and a policy to load it into).
    """

    def __init__(self, job: TrainingJob, learner: str, snapshot: Callable[[], object]) -> None:
        self.job, self.learner, self._snapshot = job, learner, snapshot
        self.curve = LearningCurve()
        self.best_mean = -np.inf
        self.best = None

    def evaluate(self, agent, steps: int, progress_steps: int | None = None) -> float:
        """One evaluation at `steps`, recorded on the curve; a new best is snapshotted."""
        return self.record(steps, evaluate(agent, self.job.eval_seeds, self.job.plant), progress_steps)

    def record(self, steps: int, returns: np.ndarray, progress_steps: int | None = None) -> float:
        """An evaluation at `steps` whose returns on the eval seeds were computed elsewhere (a
        compiled learner plays them inside its program), recorded as `evaluate` records one."""
        row = self.curve.add(steps, returns)
        if row["eval_mean"] > self.best_mean:
            self.best_mean, self.best = row["eval_mean"], self._snapshot()
        self.job.report(
            self.learner, timesteps=steps if progress_steps is None else progress_steps, eval_return=row["eval_mean"]
        )
        return row["eval_mean"]

    def keep_better(self, final_agent, restore: Callable[[object], object]) -> tuple[object, dict]:
        """The better of the final agent and the best snapshot on the final evaluation
        episodes (the final one on ties), and the record metrics.json keeps of the choice."""
        seeds = list(self.job.eval_seeds)[: self.job.settings.final_eval_episodes]
        final_return = float(np.mean(evaluate(final_agent, seeds, self.job.plant)))
        kept, kept_agent, kept_return, best_return = "final", final_agent, final_return, None
        if self.best is not None:
            best_agent = restore(self.best)
            best_return = float(np.mean(evaluate(best_agent, seeds, self.job.plant)))
            if best_return > final_return:
                kept, kept_agent, kept_return = "best", best_agent, best_return
        record = {
            "final_eval_return": final_return,
            "best_eval_return": best_return,
            "kept": kept,
            "kept_eval_return": kept_return,
            "final_eval_seeds": seeds,
        }
        return kept_agent, record


def state_snapshot(policy) -> Callable[[], dict]:
    """A KeepBest snapshot of a torch module: a copy of its state dict."""
    return lambda: copy.deepcopy(policy.state_dict())


def restore_state(policy) -> Callable[[dict], object]:
    """KeepBest's restore for state snapshots: the state loaded into a copy of `policy`."""

    def restore(state: dict):
        other = copy.deepcopy(policy)
        other.load_state_dict(state)
        return other

    return restore


POLICY_NETWORK = {"policy": "imitation FeedForward32Policy state dict"}
"""What agent.json says of a torch policy saved as a state dict (`save_policy_state`)."""


def save_policy_state(job: TrainingJob, learner: str, policy, env, kept_policy) -> None:
    """The kept policy's state dict as the run's artifact (loaded into `policy` too), with its agent.json."""
    save_policy_file(policy, kept_policy, job.run_dir / BC_POLICY_FILE)
    write_agent_metadata(job.run_dir, learner, env, BC_POLICY_FILE, job.plant, POLICY_NETWORK)


def save_policy_file(policy, kept_policy, path) -> None:
    """The kept policy's state dict written whole at `path` and loaded into `policy`."""
    import torch

    state = copy.deepcopy(kept_policy.state_dict())
    policy.load_state_dict(state)
    save_whole(path, lambda target: torch.save(state, target))
