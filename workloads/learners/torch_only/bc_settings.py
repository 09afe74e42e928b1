"""Behavioural cloning's settings and registry entry, light to import (no torch): its code is
in `bc`, imported when it trains."""

from __future__ import annotations

from dataclasses import dataclass

from envs.settings import SettingError, above_zero, at_most, positive
from workloads.learners import registry
from workloads.learners.shared.train_settings import MAX_BATCH_SIZE, MAX_EPOCHS


@dataclass(frozen=True)
class BCSettings:
    """Behavioural cloning with imitation's BC (its default 32x32 MLP policy)."""

    epochs: int = 100
    """Passes over the demonstration transitions."""
    batch_size: int = 256
    """Transitions per gradient step."""
    learning_rate: float = 1e-3
    """Adam learning rate (imitation's default)."""
    ent_weight: float = 1e-3
    """Weight of the entropy bonus in the BC loss (imitation's default)."""
    l2_weight: float = 0.0
    """Weight of the L2 penalty on the policy's parameters."""

    def __post_init__(self) -> None:
        positive(self, "epochs", "batch_size")
        at_most(self, MAX_EPOCHS, "epochs")
        at_most(self, MAX_BATCH_SIZE, "batch_size")
        above_zero(self, "learning_rate")


def check_bc(train, budget: int, transitions: int | None = None) -> None:
    """SettingError when a batch is larger than the demonstrations BC trains on."""
    if transitions is not None and train.bc.batch_size > transitions:
        raise SettingError(
            "train.bc.batch_size",
            f"must be at most the {transitions} demonstration transitions BC trains on, got {train.bc.batch_size}; "
            "lower it, or generate demonstrations on more seeds",
        )


registry.register(
    registry.LearnerSpec(
        name=registry.BC,
        train="workloads.learners.torch_only.bc:train_bc",
        summary="behavioural cloning on the demonstrations (the paper)",
        settings=(("bc", BCSettings),),
        artifact=registry.POLICY_STATE,
        budget_unit="epoch",
        reads_demonstrations=True,
        paper=True,
        tunable=True,
        budget=lambda train, timesteps: train.bc.epochs,
        ignores_shared=("timesteps", "eval_freq"),
        check=check_bc,
    )
)
