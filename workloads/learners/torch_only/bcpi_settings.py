"""bcpi's settings, budget and registry entry, light to import (no torch): its code is in
`bcpi`, imported when it trains."""

from __future__ import annotations

from dataclasses import dataclass

from envs import HORIZON
from envs.settings import SettingError, above_zero, at_least, at_most, positive
from workloads.learners import registry
from workloads.learners.shared.train_settings import MAX_BATCH_SIZE, MAX_EPOCHS, MAX_TIMESTEPS


@dataclass(frozen=True)
class BCPISettings:
    """bcpi: BC, then approximate policy iteration on branched rollouts (beyond the paper)."""

    simulator_steps: int = 0
    """Plant steps bcpi may simulate, branches included; 0 means train.timesteps, the budget
    of the other learners (--timesteps overrides both)."""
    seeds_per_iteration: int = 100
    """Episodes (fresh train seeds) per policy-iteration step."""
    branches_per_episode: int = 0
    """Steps of each episode where a branch takes the other mode (drawn at random); 0 means
    every step."""
    epochs: int = 20
    """Passes over all labelled states after each iteration."""
    batch_size: int = 256
    """States per gradient step."""
    learning_rate: float = 1e-3
    """Adam learning rate of the classifier (BC's default)."""

    def __post_init__(self) -> None:
        at_least(self, 0, "simulator_steps", "branches_per_episode")
        positive(self, "seeds_per_iteration", "epochs", "batch_size")
        # Episodes and branches per iteration are bounded by the budget and the horizon.
        at_most(self, MAX_TIMESTEPS, "simulator_steps")
        at_most(self, MAX_EPOCHS, "epochs")
        at_most(self, MAX_BATCH_SIZE, "batch_size")
        above_zero(self, "learning_rate")


def bcpi_budget(settings, timesteps: int | None = None) -> int:
    """Plant steps bcpi may simulate: the --timesteps override, else bcpi.simulator_steps,
    else train.timesteps."""
    if timesteps is not None:
        return timesteps
    return settings.bcpi.simulator_steps or settings.timesteps


def check_bcpi(train, budget: int, transitions: int | None = None) -> None:
    """SettingError when the budget cannot pay for one branched episode."""
    branches = min(train.bcpi.branches_per_episode or HORIZON, HORIZON)
    episode_cost = plant_steps_per_episode(HORIZON, branches)
    if budget < episode_cost:
        field = "train.bcpi.simulator_steps" if train.bcpi.simulator_steps else "train.timesteps"
        raise SettingError(
            field,
            f"must be at least {episode_cost} simulator steps for bcpi (one episode with {branches} branches), "
            f"got {budget}; raise it, or lower train.bcpi.branches_per_episode",
        )


def plant_steps_per_episode(horizon: int, branches: int | None = None) -> int:
    """Most plant steps one episode can cost with `branches` branch points (default: every
    step): the episode itself plus the branch from step t, which runs horizon - t steps;
    the earliest branch points are the dearest."""
    branches = horizon if branches is None else branches
    return horizon + sum(horizon - t for t in range(branches))


registry.register(
    registry.LearnerSpec(
        name="bcpi",
        train="workloads.learners.torch_only.bcpi:train_bcpi",
        summary="BC, then policy iteration on branched rollouts (beyond the paper)",
        settings=(("bcpi", BCPISettings),),
        artifact=registry.POLICY_STATE,
        budget_unit="plant step",
        starts_from_bc=True,
        tunable=True,
        budget=bcpi_budget,
        extends="bc",
        check=check_bcpi,
    )
)
