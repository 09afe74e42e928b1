"""ppobc_kl's settings and registry entry, light to import (no torch, no stable-baselines3): its
code is in `ppo_kl`, imported when it trains."""

from __future__ import annotations

from dataclasses import dataclass

from envs.settings import SettingError, at_least, probability
from workloads.learners import registry
from workloads.learners.sb3.dqn_ppo_settings import PPOSettings, check_ppo


@dataclass(frozen=True)
class PPOKLSettings:
    """ppobc_kl: the KL penalty towards the BC policy (its PPO knobs are those of `ppo`)."""

    kl_coef: float = 0.5
    """Initial weight of KL(pi || pi_BC) in PPO's loss."""
    kl_decay_fraction: float = 0.25
    """Share of the budget over which the weight falls linearly to 0."""

    def __post_init__(self) -> None:
        at_least(self, 0, "kl_coef")
        probability(self, "kl_decay_fraction")


def check_ppobc_kl(train, budget: int, transitions: int | None = None) -> None:
    """PPO's checks, and an entropy coefficient above 0 to carry the KL penalty."""
    check_ppo(train, budget, transitions)
    if train.ppo_kl.kl_coef > 0 and train.ppo.ent_coef <= 0:
        raise SettingError(
            "train.ppo.ent_coef",
            f"must be above 0 for ppobc_kl, which carries its KL penalty (train.ppo_kl.kl_coef "
            f"{train.ppo_kl.kl_coef}) in the entropy term, got {train.ppo.ent_coef}",
        )


registry.register(
    registry.LearnerSpec(
        name="ppobc_kl",
        train="workloads.learners.sb3.ppo_kl:train_ppobc_kl",
        summary="PPO from BC with a decaying KL leash towards BC (beyond the paper)",
        settings=(("ppo_kl", PPOKLSettings), ("ppo", PPOSettings)),
        artifact=registry.SB3_ZIP,
        sb3_algorithm="PPO",
        starts_from_bc=True,
        extends="ppobc",
        check=check_ppobc_kl,
    )
)
