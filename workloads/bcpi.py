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
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import torch

from envs.core import OBS_SIZE, advance, initial_state, scenario_for
from envs.params import PlantParams

Actor = Callable[[np.ndarray], np.ndarray]
"""Deterministic sensor modes (n,) int for observations (n, 33) float32."""


def plant_steps_per_episode(horizon: int, branches: int | None = None) -> int:
    """Most plant steps one episode can cost with `branches` branch points (default: every
    step): the episode itself plus the branch from step t, which runs horizon - t steps;
    the earliest branch points are the dearest."""
    branches = horizon if branches is None else branches
    return horizon + sum(horizon - t for t in range(branches))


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
        raise ValueError(f"branch steps must lie in 0..{horizon - 1}, got {steps[0]}..{steps[-1]}")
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
