"""`bcpi`: behavioural cloning, then approximate policy iteration on branched rollouts
(beyond the paper).

The policy starts from BC's weights. Each iteration plays the current policy (deterministic
actions) on fresh train seeds and, at every step t of every episode (or at a random subset of
its steps, for more episodes per budget), branches a copy of the plant that takes the other
sensor mode at t and follows the policy afterwards. A scenario is frozen, so both copies see
the same world from t on, and the difference of their returns is the exact advantage of the
other mode at that state, under the current policy, on that seed. The policy network is then
fitted as a classifier on every branched state so far: the label is the better mode, the
weight the size of the advantage (a state where both modes return the same teaches nothing).
This is classification-based approximate policy iteration (Lagoudakis and Parr, 2003)
warm-started from the demonstrations, with DAgger-style aggregation of the labelled states.

It needs what the GA needs and the model-free learners do not: a simulator that can take a
plant's state and replay its scenario from there. Its budget counts every simulated plant
step, branches included; an episode with a branch at every step costs T (T + 3) / 2 plant
steps (5,150 for T = 100).

Its settings, budget and registry entry are in `bcpi_settings`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import torch

from envs import HORIZON
from envs.core import OBS_SIZE, advance, initial_state, scenario_for
from envs.params import PlantParams
from envs.settings import InputError, SettingError
from workloads.learners.shared.checkpoints import Resumed
from workloads.learners.shared.lifecycle import PolicyStateAdapter, TrainingRun, train_with
from workloads.learners.shared.loading import load_bc_state
from workloads.learners.shared.training_job import TrainingJob, make_training_env
from workloads.learners.torch_only.bc import bc_policy_for
from workloads.learners.torch_only.bcpi_settings import BCPISettings as BCPISettings
from workloads.learners.torch_only.bcpi_settings import bcpi_budget, plant_steps_per_episode

Actor = Callable[[np.ndarray], np.ndarray]
"""Deterministic sensor modes (n,) int for observations (n, 33) float32."""


@dataclass(frozen=True)
class Branches:
    """One episode of the policy with branches at some of its steps.

    observations (T, 33) float32 and actions (T,) int64 of the policy's own episode;
    branch_steps (k,) int64, increasing; branch_returns (k,) float64: the return of taking
    the other mode at that step and the policy after it; episode_return of the policy;
    plant_steps simulated.
    """

    observations: np.ndarray
    actions: np.ndarray
    branch_steps: np.ndarray
    branch_returns: np.ndarray
    episode_return: float
    plant_steps: int

    @property
    def branched_observations(self) -> np.ndarray:
        """(k, 33): the observations at the branch steps."""
        return self.observations[self.branch_steps]

    @property
    def advantages(self) -> np.ndarray:
        """(k,): what taking the other mode at each branch step gains over the policy's episode."""
        return self.branch_returns - self.episode_return

    @property
    def better_actions(self) -> np.ndarray:
        """(k,): the mode with the higher return at each branch step (the policy's own on ties)."""
        own = self.actions[self.branch_steps]
        return np.where(self.advantages > 0, 1 - own, own)


def branch_rollout(
    act: Actor, scenario_seed: int, horizon: int, params: PlantParams, branch_steps: np.ndarray | None = None
) -> Branches:
    """Play `act` on scenario `scenario_seed` for `horizon` steps, branching at `branch_steps`
    (distinct steps in 0..horizon-1, default every step).

    Plant 0 is the policy's episode; plant i + 1 is copied from plant 0 just before the i-th
    branch step, takes the other mode there, and follows the policy afterwards. The plants
    started so far are advanced together, one batched step at a time.
    """
    steps = np.arange(horizon) if branch_steps is None else np.unique(np.asarray(branch_steps, dtype=np.int64))
    if len(steps) and not 0 <= steps[0] <= steps[-1] < horizon:
        raise InputError(f"branch steps must lie in 0..{horizon - 1}, got {steps[0]}..{steps[-1]}")
    scenario = scenario_for(scenario_seed, params, horizon)
    n_plants = len(steps) + 1
    states, qualities = initial_state(n_plants)
    returns = np.zeros(n_plants)
    step_obs = np.empty((n_plants, 2, OBS_SIZE), dtype=np.float32)
    advance(scenario, 0, np.empty((1, 0), np.int64), states[:1], qualities[:1], returns[:1], step_obs[:1], params)
    current = np.empty((n_plants, OBS_SIZE), dtype=np.float32)
    current[0] = step_obs[0, 0]
    observations = np.empty((horizon, OBS_SIZE), dtype=np.float32)
    actions = np.empty(horizon, dtype=np.int64)
    live, plant_steps = 1, 0
    for t in range(horizon):
        branching = live <= len(steps) and steps[live - 1] == t
        if branching:
            for plant_array in (states, qualities, returns, current):
                plant_array[live] = plant_array[0]
            live += 1
        modes = np.asarray(act(current[:live]), dtype=np.int64).reshape(live)
        observations[t], actions[t] = current[0], modes[0]
        if branching:
            modes[live - 1] = 1 - modes[live - 1]
        advance(scenario, t, modes[:, None], states[:live], qualities[:live], returns[:live], step_obs[:live], params)
        current[:live] = step_obs[:live, 1]
        plant_steps += live
    return Branches(
        observations=observations,
        actions=actions,
        branch_steps=steps,
        branch_returns=returns[1:].copy(),
        episode_return=float(returns[0]),
        plant_steps=plant_steps,
    )


def greedy_actor(policy) -> Actor:
    """The deterministic actions of an SB3 actor-critic policy (imitation's BC policy is one)."""

    def act(observations: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            logits = policy.get_distribution(torch.as_tensor(observations)).distribution.logits
        return logits.argmax(dim=1).numpy()

    return act


def fit_weighted(
    policy,
    optimizer: torch.optim.Optimizer,
    observations: np.ndarray,
    labels: np.ndarray,
    weights: np.ndarray,
    *,
    epochs: int,
    batch_size: int,
    generator: torch.Generator,
) -> float:
    """Weighted cross-entropy of the policy's action distribution against `labels`, `epochs`
    passes in shuffled batches; returns the last pass's weighted mean loss."""
    obs = torch.as_tensor(observations)
    target = torch.as_tensor(labels, dtype=torch.int64)
    weight = torch.as_tensor(weights, dtype=torch.float32)
    last = float("nan")
    for _ in range(epochs):
        order = torch.randperm(len(obs), generator=generator)
        total_loss, total_weight = 0.0, 0.0
        for start in range(0, len(obs), batch_size):
            batch = order[start : start + batch_size]
            batch_weight = weight[batch]
            if float(batch_weight.sum()) == 0.0:
                continue
            logits = policy.get_distribution(obs[batch]).distribution.logits
            losses = torch.nn.functional.cross_entropy(logits, target[batch], reduction="none")
            loss = (batch_weight * losses).sum() / batch_weight.sum()
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
            total_loss += float((batch_weight * losses.detach()).sum())
            total_weight += float(batch_weight.sum())
        last = total_loss / total_weight if total_weight else float("nan")
    return last


def train_bcpi(job: TrainingJob) -> dict:
    """BC's policy improved by approximate policy iteration on branched rollouts (beyond the
    paper). Evaluates the BC start, then after the iteration that crosses each eval_freq
    simulator steps and after the last one, keeping the best."""
    job.require_bc_policy("bcpi")  # before a finished run's metrics.json is removed
    return train_with(job, "bcpi", BCPIAdapter)


class BCPIAdapter(PolicyStateAdapter):
    """bcpi trained by `lifecycle.TrainingRun`: its budget's unit is the simulator step
    (branches included); a checkpoint holds the labelled states so far. TensorBoard gets each
    iteration's weighted loss."""

    def __init__(self, run: TrainingRun) -> None:
        job = run.job
        self.job, self.settings = job, job.settings.bcpi
        self.budget, self.branches, self.episode_cost = _budget_of(job)
        self.env = make_training_env(job)
        self.policy = bc_policy_for(self.env, job.settings.seed)
        self.policy.load_state_dict(load_bc_state(job.require_bc_policy("bcpi")))
        self.optimizer = torch.optim.Adam(self.policy.parameters(), lr=self.settings.learning_rate)
        self.generator = torch.Generator().manual_seed(job.settings.seed)
        self.seed_rng = np.random.default_rng([job.settings.seed, len(job.train_seeds)])
        self.extra = {}
        self.observations, self.labels, self.weights, self.iterations = [], [], [], []
        self.used = self.evaluated = 0

    def restore(self, run: TrainingRun, resumed: Resumed) -> None:
        aggregate = _resume(resumed.state, self.policy, self.optimizer, self.generator, self.seed_rng)
        self.observations, self.labels, self.weights, self.iterations, self.used, self.evaluated = aggregate

    def train(self, run: TrainingRun) -> None:
        budget, episode_cost, job = self.budget, self.episode_cost, self.job
        if run.resumed is None:
            # The BC start is a candidate too: if no iteration beats it, it is what is kept.
            run.evaluate(self.policy, 0)
        # Episodes are planned at their dearest cost, so the budget is never overrun.
        while (episodes := min(self.settings.seeds_per_iteration, (budget - self.used) // episode_cost)) > 0:
            rollouts, loss = self._iterate(episodes)
            eval_mean = None
            last_iteration = (budget - self.used) // episode_cost == 0
            if self.used // job.settings.eval_freq > self.evaluated // job.settings.eval_freq or last_iteration:
                self.evaluated = self.used
                eval_mean = run.evaluate(self.policy, self.used)
            self.iterations.append(_iteration_record(self.used, episodes, rollouts, loss, eval_mean))
            run.scalars(self.used, {"train/loss": loss})
            if run.due(self.used) and not last_iteration:
                run.checkpoint(self.used)

    def _iterate(self, episodes: int) -> tuple[list[Branches], float]:
        """One iteration: `episodes` branched rollouts on train seeds, their states labelled and
        added to the aggregate, the policy fitted on all of it; (the rollouts, the loss)."""
        branches = self.branches
        train_seeds = np.asarray(list(self.job.train_seeds))
        seeds = self.seed_rng.choice(train_seeds, episodes, replace=episodes > len(train_seeds))
        act = greedy_actor(self.policy)
        rollouts = []
        for seed in seeds:
            steps = None if branches == HORIZON else self.seed_rng.choice(HORIZON, branches, replace=False)
            rollouts.append(branch_rollout(act, int(seed), HORIZON, self.job.plant, steps))
        self.used += sum(r.plant_steps for r in rollouts)
        self.observations += [r.branched_observations for r in rollouts]
        self.labels += [r.better_actions for r in rollouts]
        self.weights += [np.abs(r.advantages) for r in rollouts]
        loss = fit_weighted(
            self.policy,
            self.optimizer,
            np.concatenate(self.observations),
            np.concatenate(self.labels),
            np.concatenate(self.weights),
            epochs=self.settings.epochs,
            batch_size=self.settings.batch_size,
            generator=self.generator,
        )
        return rollouts, loss

    def checkpoint_state(self) -> dict:
        aggregate = (self.observations, self.labels, self.weights, self.iterations, self.used, self.evaluated)
        return _checkpoint_state(self.policy, self.optimizer, self.generator, self.seed_rng, *aggregate)

    def metrics(self) -> dict:
        return {
            "timesteps": self.budget,
            "simulator_steps": self.used,
            "bc_run": str(self.job.bc_policy),
            "labelled_states": int(sum(len(x) for x in self.labels)),
            "iterations": self.iterations,
        }


def _budget_of(job: TrainingJob) -> tuple[int, int, int]:
    """(budget in simulator steps, branches per episode, simulator steps of one branched
    episode); SettingError when the budget does not pay for one episode."""
    budget = bcpi_budget(job.settings, job.timesteps)
    branches = min(job.settings.bcpi.branches_per_episode or HORIZON, HORIZON)
    episode_cost = plant_steps_per_episode(HORIZON, branches)
    if budget < episode_cost:
        raise SettingError(
            "timesteps",
            f"bcpi needs at least {episode_cost} simulator steps (one branched episode); the budget is {budget}",
        )
    return budget, branches, episode_cost


def _iteration_record(used: int, episodes: int, rollouts: list[Branches], loss: float, eval_mean) -> dict:
    """What one iteration reports in metrics.json."""
    return {
        "simulator_steps": used,
        "episodes": episodes,
        "rollout_return": float(np.mean([r.episode_return for r in rollouts])),
        "improvable_share": float(np.mean([np.mean(r.advantages > 0) for r in rollouts])),
        "loss": loss,
        "eval_mean": eval_mean,
    }


def _checkpoint_state(
    policy, optimizer, generator, seed_rng, observations, labels, weights, iterations, used: int, evaluated: int
) -> dict:
    """Everything a resumed training needs: the learner's state, its random streams, the
    labelled states so far (each as one tensor) and the iterations' records."""
    return {
        "policy": policy.state_dict(),
        "optimizer": optimizer.state_dict(),
        "generator": generator.get_state(),
        "seed_rng": seed_rng.bit_generator.state,
        "observations": torch.from_numpy(np.concatenate(observations)),
        "labels": torch.from_numpy(np.concatenate(labels)),
        "weights": torch.from_numpy(np.concatenate(weights)),
        "iterations": iterations,
        "used": used,
        "evaluated": evaluated,
    }


def _resume(state: dict, policy, optimizer, generator, seed_rng) -> tuple[list, list, list, list, int, int]:
    """Load a `_checkpoint_state` into the learner and its random streams; (observations,
    labels, weights, iterations, used, evaluated) as the checkpoint left them."""
    policy.load_state_dict(state["policy"])
    optimizer.load_state_dict(state["optimizer"])
    generator.set_state(state["generator"])
    seed_rng.bit_generator.state = state["seed_rng"]
    # The aggregate as one block: np.concatenate of it and the new blocks is the same array.
    observations, labels, weights = ([state[name].numpy()] for name in ("observations", "labels", "weights"))
    return observations, labels, weights, list(state["iterations"]), state["used"], state["evaluated"]
