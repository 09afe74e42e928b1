"""`bcpi`: behavioural cloning, then approximate policy iteration on branched rollouts
(beyond the paper).

The policy starts from BC's weights. Each iteration plays the current policy (deterministic
actions) on fresh train seeds and, at every step t of every episode, branches a copy of the
plant that takes the other sensor mode at t and follows the policy afterwards. A scenario is
frozen, so both copies see the same world from t on, and the difference of their returns is
the exact advantage of the other mode at that state, under the current policy, on that seed.
The policy network is then fitted as a classifier on every state visited so far: the label is
the better mode, the weight the size of the advantage (a state where both modes return the
same teaches nothing). This is classification-based approximate policy iteration (Lagoudakis
and Parr, 2003) warm-started from the demonstrations, with DAgger-style aggregation of the
labelled states.

It needs what the GA needs and the model-free learners do not: a simulator that can take a
plant's state and replay its scenario from there. Its budget counts every simulated plant
step, branches included; an episode with all its branches costs T (T + 3) / 2 plant steps
(5,150 for T = 100).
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


def plant_steps_per_episode(horizon: int) -> int:
    """Plant steps of one episode with a branch at every step: the episode itself plus
    the branch from step t, which runs horizon - t steps."""
    return horizon * (horizon + 3) // 2


@dataclass(frozen=True)
class Branches:
    """One episode of the policy with a branch at each step.

    observations (T, 33) float32 and actions (T,) int64 of the policy's own episode;
    branch_returns (T,) float64: the return of taking the other mode at step t and the
    policy after it; episode_return of the policy; plant_steps simulated.
    """

    observations: np.ndarray
    actions: np.ndarray
    branch_returns: np.ndarray
    episode_return: float
    plant_steps: int

    @property
    def advantages(self) -> np.ndarray:
        """What taking the other mode at each step gains over the policy's own episode."""
        return self.branch_returns - self.episode_return

    @property
    def better_actions(self) -> np.ndarray:
        """The mode with the higher return at each step (the policy's own on ties)."""
        return np.where(self.advantages > 0, 1 - self.actions, self.actions)


def branch_rollout(act: Actor, scenario_seed: int, horizon: int, params: PlantParams) -> Branches:
    """Play `act` on scenario `scenario_seed` for `horizon` steps, branching at every step.

    Plant 0 is the policy's episode; plant t + 1 is copied from plant 0 just before step t,
    takes the other mode there, and follows the policy from step t + 1 on. Before step t the
    plants 0..t + 1 are live, and they are advanced together, one batched step at a time.
    """
    scenario = scenario_for(scenario_seed, params, horizon)
    n_plants = horizon + 1
    states, qualities = initial_state(n_plants)
    returns = np.zeros(n_plants)
    step_obs = np.empty((n_plants, 2, OBS_SIZE), dtype=np.float32)
    advance(scenario, 0, np.empty((1, 0), np.int64), states[:1], qualities[:1], returns[:1], step_obs[:1], params)
    current = np.empty((n_plants, OBS_SIZE), dtype=np.float32)
    current[0] = step_obs[0, 0]
    observations = np.empty((horizon, OBS_SIZE), dtype=np.float32)
    actions = np.empty(horizon, dtype=np.int64)
    plant_steps = 0
    for t in range(horizon):
        live = t + 2
        branch = t + 1
        for plant_array in (states, qualities, returns, current):
            plant_array[branch] = plant_array[0]
        modes = np.asarray(act(current[:live]), dtype=np.int64).reshape(live)
        observations[t], actions[t] = current[0], modes[0]
        modes[branch] = 1 - modes[branch]
        advance(scenario, t, modes[:, None], states[:live], qualities[:live], returns[:live], step_obs[:live], params)
        current[:live] = step_obs[:live, 1]
        plant_steps += live
    return Branches(
        observations=observations,
        actions=actions,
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
