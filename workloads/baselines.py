"""Baseline policies, driven like every agent here: `predict(obs, deterministic=True) -> (action, state)`."""

from __future__ import annotations

import numpy as np

from envs.params import OBS_SIZE
from envs.settings import InputError


def check_observations(obs, who: str) -> tuple[np.ndarray, bool]:
    """Observations as a (n, 33) float array and whether a single one was given.

    Raises ValueError naming the policy for a wrong shape or a non-finite value.
    """
    array = np.asarray(obs, dtype=np.float64)
    single = array.ndim == 1
    batch = array[None, :] if single else array
    if batch.ndim != 2 or batch.shape[1] != OBS_SIZE:
        raise InputError(f"{who}: observation must have shape ({OBS_SIZE},) or (n, {OBS_SIZE}), got {array.shape}")
    if not np.isfinite(batch).all():
        row = int(np.argwhere(~np.isfinite(batch))[0][0])
        raise InputError(f"{who}: observation {row} contains NaN or infinity")
    return batch, single


TIE_TOLERANCE = 1e-4
"""Two action values this close (relative to the larger, at least 1) are a near tie: a forward
pass over a batch rounds differently from one over a single observation, by a few float32
ulps (about 1e-7 relative), enough to flip an argmax between them."""


def near_ties(scores: np.ndarray) -> np.ndarray:
    """Rows of `scores` (n, 2) (Q-values or action probabilities) whose two values are a near
    tie (TIE_TOLERANCE): the rows a learner decides again one observation at a time."""
    scores = np.asarray(scores, dtype=np.float64)
    scale = np.maximum(1.0, np.abs(scores).max(axis=1))
    return np.flatnonzero(np.abs(scores[:, 0] - scores[:, 1]) <= TIE_TOLERANCE * scale)


class RuleBasedPolicy:
    """The plant's rule: sensor mode 0 (boost A and C) when A + C >= B + D in the input batch."""

    name = "rule_based"

    def predict(self, obs, state=None, episode_start=None, deterministic: bool = True):
        batch, single = check_observations(obs, "rule-based policy")
        actions = np.where(batch[:, 0] + batch[:, 2] >= batch[:, 1] + batch[:, 3], 0, 1).astype(np.int64)
        return (actions[0] if single else actions), state


class RandomPolicy:
    """Sensor mode 0 or 1 with equal probability, from its own seeded generator.

    `deterministic` is accepted for the common interface and ignored: this policy is random.
    """

    name = "random"

    def __init__(self, seed: int | list[int] = 0) -> None:
        self.seed = seed
        self._rng = np.random.default_rng(seed)

    def predict(self, obs, state=None, episode_start=None, deterministic: bool = True):
        batch, single = check_observations(obs, "random policy")
        actions = self.next_actions(batch.shape[0])
        return (actions[0] if single else actions), state

    def next_actions(self, n: int) -> np.ndarray:
        """The generator's next n actions (n,) int64, the ones n single predicts would give."""
        return self._rng.integers(0, 2, size=n, dtype=np.int64)


class SeededRandomPolicy:
    """The random agent of the benchmark and the demonstrations: on scenario s it draws from
    its own generator, `RandomPolicy([seed, s])`, so its actions on a seed do not depend on
    which other seeds it plays beside. `for_seeds(seeds)` is the agent of a batch whose row p
    is scenario seeds[p]."""

    name = "random"

    def __init__(self, seed: int = 0) -> None:
        self.seed = seed

    def for_seeds(self, scenario_seeds) -> RandomPolicies:
        """The agent acting for `scenario_seeds`, row p of each batch for seeds[p]."""
        return RandomPolicies([RandomPolicy([self.seed, int(s)]) for s in scenario_seeds])


class RandomPolicies:
    """One RandomPolicy per row of the batch: row p of every batch of observations gets the
    next action of policies[p]. Each generator is drawn a block of steps at a time, which
    yields the same actions as one draw a step (NumPy's bounded integers come off the
    generator's stream in order, whatever the block)."""

    name = "random"
    BLOCK = 128

    def __init__(self, policies: list[RandomPolicy]) -> None:
        self.policies = policies
        self._drawn = np.empty((len(policies), 0), dtype=np.int64)
        self._next = 0

    def predict(self, obs, state=None, episode_start=None, deterministic: bool = True):
        batch, single = check_observations(obs, "random policy")
        if batch.shape[0] != len(self.policies):
            raise InputError(f"random policy: {len(self.policies)} plants, but {batch.shape[0]} observations")
        if self._next == self._drawn.shape[1]:
            self._drawn = np.stack([policy.next_actions(self.BLOCK) for policy in self.policies])
            self._next = 0
        actions = self._drawn[:, self._next]
        self._next += 1
        return (actions[0] if single else actions), state


POLICIES = {"rule-based": RuleBasedPolicy, "random": RandomPolicy}


def make_baseline(name: str, seed: int = 0):
    """A baseline policy by its command-line name ('rule-based' or 'random')."""
    key = name.replace("_", "-")
    if key not in POLICIES:
        raise InputError(f"unknown baseline policy {name!r}; choose one of: {', '.join(POLICIES)}")
    return RandomPolicy(seed) if key == "random" else RuleBasedPolicy()
