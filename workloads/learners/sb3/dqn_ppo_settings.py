"""The settings and registry entries of the paper's stable-baselines3 learners (dqn, dqnrb, ppo,
ppobc), light to import (no torch, no stable-baselines3): their code is in `dqn_ppo`, imported when
they train."""

from __future__ import annotations

from dataclasses import asdict, dataclass

from envs.settings import SettingError, above_zero, at_least, at_most, layer_sizes, positive, probability
from workloads.learners import registry
from workloads.learners.shared.train_settings import MAX_BATCH_SIZE, MAX_EPOCHS, MAX_LAYER_WIDTH, MAX_LAYERS

MAX_BUFFER_SIZE = 5_000_000
"""Replay capacity at most: SB3 allocates it up front, 33 float32 observations and next
observations a transition, 1.3 GB at this size (the default 1,000,000 is 264 MB) for each
DQN training running at once."""
MAX_GRADIENT_STEPS = 1_000
"""Gradient steps per train_freq environment steps at most."""
MAX_ROLLOUT_STEPS = 1_000_000
"""Environment steps of one PPO rollout at most: SB3 keeps the whole rollout (about 150 bytes
a step) until the update."""


def is_value_key(key: str) -> bool:
    """Whether a parameter of an actor-critic policy belongs to its value network, which BC
    does not train: imitation's BC loss reads only the actions' log-probabilities and entropy
    (its L2 penalty, 0 in the paper and the tuned settings, is all that touches the values)."""
    return key.startswith(("mlp_extractor.value_net.", "value_net."))


@dataclass(frozen=True)
class DQNSettings:
    """stable-baselines3 DQN; the defaults are SB3 2.2's."""

    learning_rate: float = 1e-4
    """Adam's step size (constant over the run)."""
    buffer_size: int = 1_000_000
    """Replay capacity (transitions); demonstrations preloaded by dqnrb count towards it."""
    learning_starts: int = 50_000
    """Environment steps before the first gradient step."""
    batch_size: int = 32
    """Transitions sampled from the replay buffer for each gradient step."""
    gamma: float = 0.99
    """Discount factor of the TD target."""
    train_freq: int = 4
    """Environment steps between gradient steps."""
    gradient_steps: int = 1
    """Gradient steps each time training is due (every train_freq environment steps)."""
    target_update_interval: int = 10_000
    """Environment steps between target-network copies."""
    exploration_fraction: float = 0.1
    """Share of the budget over which epsilon falls from its initial to its final value."""
    exploration_initial_eps: float = 1.0
    """Epsilon of the epsilon-greedy policy at the first step."""
    exploration_final_eps: float = 0.05
    """Epsilon once exploration_fraction of the budget has passed, to the end."""
    max_grad_norm: float = 10.0
    """Global norm the gradients are clipped to (SB3 2.2's default for DQN)."""
    net_arch: tuple[int, ...] = (64, 64)
    """Hidden layers of the Q-network."""
    horizon_as_termination: bool = False
    """The published code's flags (for the DQNRB question, not the paper's setting here): the
    100-step horizon is stored as a termination, so its target does not bootstrap, in the
    online transitions of the DQN learners and in dqnrb's preloaded demonstrations. False: a
    truncation, as Gymnasium and this project's environment define it."""

    def __post_init__(self) -> None:
        positive(self, "buffer_size", "batch_size", "train_freq", "gradient_steps", "target_update_interval")
        at_most(self, MAX_BUFFER_SIZE, "buffer_size")
        at_most(self, MAX_BATCH_SIZE, "batch_size")
        at_most(self, MAX_GRADIENT_STEPS, "gradient_steps")
        layer_sizes(self, "net_arch", MAX_LAYERS, MAX_LAYER_WIDTH)
        above_zero(self, "learning_rate", "max_grad_norm")
        at_least(self, 0, "learning_starts")
        probability(self, "gamma", "exploration_fraction", "exploration_initial_eps", "exploration_final_eps")

    def sb3_kwargs(self) -> dict:
        kwargs = asdict(self)
        kwargs["policy_kwargs"] = {"net_arch": list(kwargs.pop("net_arch"))}
        kwargs.pop("horizon_as_termination")
        return kwargs


@dataclass(frozen=True)
class PPOSettings:
    """stable-baselines3 PPO as the paper ran it: pi=[32, 32], vf=[32, 32], ent_coef 0.01."""

    learning_rate: float = 3e-4
    """Adam's step size (constant over the run)."""
    n_steps: int = 2048
    """Environment steps per rollout."""
    batch_size: int = 64
    """Rollout steps per minibatch (at most n_steps)."""
    n_epochs: int = 10
    """Passes over each rollout, in shuffled minibatches."""
    gamma: float = 0.99
    """Discount factor."""
    gae_lambda: float = 0.95
    """Lambda of generalised advantage estimation."""
    clip_range: float = 0.2
    """How far the probability ratio may move from 1 before the surrogate loss is clipped."""
    ent_coef: float = 0.01
    """Weight of the entropy bonus in the loss (the paper's 0.01; SB3's default is 0)."""
    vf_coef: float = 0.5
    """Weight of the value loss in the loss."""
    max_grad_norm: float = 0.5
    """Global norm the gradients are clipped to (SB3 2.2's default for PPO)."""
    pi_arch: tuple[int, ...] = (32, 32)
    """Hidden layers of the policy network (BC's default policy has the same)."""
    vf_arch: tuple[int, ...] = (32, 32)
    """Hidden layers of the value network."""

    def __post_init__(self) -> None:
        positive(self, "n_epochs")
        # SB3 normalises advantages over each minibatch: one sample has no spread.
        at_least(self, 2, "n_steps", "batch_size")
        at_most(self, MAX_ROLLOUT_STEPS, "n_steps")
        if self.batch_size > self.n_steps:
            raise SettingError(
                "batch_size",
                f"must be at most n_steps ({self.n_steps}), got {self.batch_size}: a minibatch is drawn from one "
                "rollout of n_steps steps",
            )
        at_most(self, MAX_BATCH_SIZE, "batch_size")
        at_most(self, MAX_EPOCHS, "n_epochs")
        layer_sizes(self, "pi_arch", MAX_LAYERS, MAX_LAYER_WIDTH)
        layer_sizes(self, "vf_arch", MAX_LAYERS, MAX_LAYER_WIDTH)
        above_zero(self, "learning_rate", "max_grad_norm")
        probability(self, "gamma", "gae_lambda", "clip_range")
        at_least(self, 0, "ent_coef", "vf_coef")

    def sb3_kwargs(self) -> dict:
        kwargs = asdict(self)
        kwargs["policy_kwargs"] = {"net_arch": {"pi": list(kwargs.pop("pi_arch")), "vf": list(kwargs.pop("vf_arch"))}}
        return kwargs


def check_evaluated(train, budget: int) -> None:
    """SettingError when an SB3 learner's budget ends before its first evaluation (it evaluates
    every eval_freq steps only, so the model kept would be chosen without one)."""
    if train.eval_freq > budget:
        raise SettingError(
            "train.eval_freq",
            f"must be at most the budget of {budget} env steps, got {train.eval_freq}: the learner would never "
            "be evaluated while it trains",
        )


def check_dqn(train, budget: int, transitions: int | None = None) -> None:
    """The DQN family's settings against the budget: evaluated, and learning before it ends."""
    check_evaluated(train, budget)
    if train.dqn.learning_starts >= budget:
        raise SettingError(
            "train.dqn.learning_starts",
            f"must be below the budget of {budget} env steps, got {train.dqn.learning_starts}: DQN would end "
            "before its first gradient step",
        )


def check_dqnrb(train, budget: int, transitions: int | None = None) -> None:
    """check_dqn, and a replay buffer that holds every demonstration transition it preloads."""
    check_dqn(train, budget, transitions)
    if transitions is not None and train.dqn.buffer_size < transitions:
        raise SettingError(
            "train.dqn.buffer_size",
            f"must hold the {transitions} demonstration transitions dqnrb preloads, got {train.dqn.buffer_size}: "
            "the last ones would overwrite the first before learning starts",
        )


def check_ppo(train, budget: int, transitions: int | None = None) -> None:
    """PPO's settings against the budget: evaluated, and one whole rollout within it."""
    check_evaluated(train, budget)
    if train.ppo.n_steps > budget:
        raise SettingError(
            "train.ppo.n_steps",
            f"must be at most the budget of {budget} env steps, got {train.ppo.n_steps}: PPO collects a whole "
            "rollout before it stops, so it would overrun the budget",
        )


registry.register(
    registry.LearnerSpec(
        name="dqn",
        train="workloads.learners.sb3.dqn_ppo:train_dqn",
        summary="DQN from scratch (the paper)",
        settings=(("dqn", DQNSettings),),
        artifact=registry.SB3_ZIP,
        sb3_algorithm="DQN",
        paper=True,
        tunable=True,
        check=check_dqn,
    )
)
registry.register(
    registry.LearnerSpec(
        name="dqnrb",
        train="workloads.learners.sb3.dqn_ppo:train_dqnrb",
        summary="DQN with the demonstrations preloaded into its replay buffer (the paper)",
        settings=(("dqn", DQNSettings),),
        artifact=registry.SB3_ZIP,
        sb3_algorithm="DQN",
        reads_demonstrations=True,
        paper=True,
        tunable=True,
        check=check_dqnrb,
    )
)
registry.register(
    registry.LearnerSpec(
        name="ppo",
        train="workloads.learners.sb3.dqn_ppo:train_ppo",
        summary="PPO from scratch (the paper)",
        settings=(("ppo", PPOSettings),),
        artifact=registry.SB3_ZIP,
        sb3_algorithm="PPO",
        paper=True,
        tunable=True,
        check=check_ppo,
    )
)
registry.register(
    registry.LearnerSpec(
        name="ppobc",
        train="workloads.learners.sb3.dqn_ppo:train_ppobc",
        summary="PPO warm-started from BC (the paper)",
        settings=(("ppo", PPOSettings),),
        artifact=registry.SB3_ZIP,
        sb3_algorithm="PPO",
        starts_from_bc=True,
        paper=True,
        tunable=True,
        untunable=("pi_arch",),
        check=check_ppo,
    )
)
