"""The settings and registry entries of the DQN learners that keep their demonstrations
(dqn_sym, dqfd), light to import (no torch, no stable-baselines3): their code is in `demo_dqn`,
imported when they train."""

from __future__ import annotations

from dataclasses import dataclass

from envs.settings import SettingError, at_least, at_most
from workloads.learners import registry
from workloads.learners.sb3.dqn_ppo_settings import DQNSettings, check_dqn
from workloads.learners.shared.train_settings import MAX_TIMESTEPS


@dataclass(frozen=True)
class DemoDQNSettings:
    """How the demonstrations enter DQN's updates."""

    demo_share: float = 0.5
    """Share of every batch drawn from the demonstrations (0.5: symmetric sampling)."""
    margin: float = 0.8
    """dqfd: margin of the supervised loss for actions other than the demonstrated one."""
    margin_weight: float = 1.0
    """dqfd: weight of the large-margin loss."""
    n_step: int = 10
    """dqfd: steps of the n-step return."""
    n_step_weight: float = 1.0
    """dqfd: weight of the n-step TD loss."""
    l2: float = 1e-5
    """dqfd: weight decay of the Q-network."""
    pretrain_steps: int = 10_000
    """dqfd: gradient steps on the demonstrations alone before any interaction."""

    def __post_init__(self) -> None:
        if not 0.0 < self.demo_share <= 1.0:
            raise SettingError("demo_share", f"must be in (0, 1], got {self.demo_share}")
        at_least(self, 0, "margin", "margin_weight", "n_step_weight", "l2", "pretrain_steps")
        at_least(self, 1, "n_step")  # no upper limit needed: an n-step return stops at its episode's end
        at_most(self, MAX_TIMESTEPS, "pretrain_steps")


for _name, _summary in (
    ("dqn_sym", "DQN with symmetric sampling from a kept demonstration buffer (beyond the paper)"),
    ("dqfd", "Deep Q-learning from Demonstrations (beyond the paper)"),
):
    registry.register(
        registry.LearnerSpec(
            name=_name,
            train=f"workloads.learners.sb3.demo_dqn:train_{_name}",
            summary=_summary,
            settings=(("demo_dqn", DemoDQNSettings), ("dqn", DQNSettings)),
            artifact=registry.SB3_ZIP,
            sb3_algorithm="DQN",
            reads_demonstrations=True,
            extends="dqnrb",
            check=check_dqn,
        )
    )
