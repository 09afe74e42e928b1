"""The shared train settings: budgets, evaluation, the learners' seeds and the limits of
each, one settings section per learner family (declared by the registry), and the one rule
of which settings decide a training run."""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from envs import numerics as numerics_of_process
from envs.settings import SettingError, at_least, at_most, positive
from workloads.learners import registry

MAX_RUNS = 1_000
MAX_TIMESTEPS = 100_000_000
"""Budget of one training run at most (env steps, or plant steps for bcpi): a hundred times the
paper's, about 14 hours of DQN at 2,000 steps a second."""
MAX_EVALUATIONS = 10_000
"""Evaluations of one run at most (timesteps / eval_freq): each runs episodes on every eval seed
and is kept in the run's metrics."""
MAX_EVAL_EPISODES = 10_000
"""Episodes of the final comparison of the kept and the final model at most."""
MAX_TORCH_THREADS = 256
"""Threads one training task may give torch at most; beyond the cores they only contend."""
MAX_LEARNER_SEED = 2**32 - 1
"""The largest learner seed: stable-baselines3 seeds numpy's legacy generator, which takes 32 bits."""
MAX_BATCH_SIZE = 100_000
"""Samples per gradient step at most (13 MB of observations, with their gradients on top)."""
MAX_EPOCHS = 10_000
"""Passes over the data per training (or per rollout) at most."""
MAX_LAYERS = 16
"""Hidden layers of a learner's network at most."""
MAX_LAYER_WIDTH = 4_096
"""Units of one hidden layer at most: a 4,096 x 4,096 layer already holds 16 million weights."""


def run_seed(seed: int, run: int) -> int:
    """The seed of run `run` of a study seeded `seed`: `seed` itself for run 0 (so a one-run
    study is the study it always was), else a 31-bit number drawn from (seed, run)."""
    if run == 0:
        return seed
    return int(np.random.SeedSequence([seed, run]).generate_state(1)[0] & 0x7FFFFFFF)


@dataclass(frozen=True)
class TrainSettings:
    """Budgets, evaluation and the learners' hyperparameters.

    Besides the shared fields below, a config's `train` section holds one section per
    settings class the registered learners declare (`train.bc`, `train.dqn`, ...); a section
    not given takes its class's defaults. `settings.bc` reads a section like a field.
    """

    timesteps: int = 1_000_000
    """Environment steps per RL learner (the paper's budget)."""
    eval_freq: int = 10_000
    """Environment steps between evaluations on the eval seeds (deterministic actions)."""
    final_eval_episodes: int = 10
    """Evaluation episodes on which the final and the best model are compared at the end."""
    seed: int = 0
    """Seed of the study's learners; run k trains with `run_seed(seed, k)` (run 0 with `seed` itself)."""
    runs: int = 1
    """Independent training runs (replicates) of every learner, each with its own seed."""
    torch_threads: int = 1
    """Threads torch may use in one training task."""
    checkpoint_every: int = 200_000
    """Budget units between checkpoints of a training (RUN_DIR/checkpoint/, what a killed run
    resumes from); 0: never. Env steps for the SB3 learners (taken at the first rollout
    boundary past each multiple), plant steps for bcpi (at the first iteration boundary past
    each multiple); bc ignores the number and checkpoints at its evaluation points, every
    tenth of its epochs. 200,000 is a few minutes of work on two cores at the paper's budget
    (PPO about 3 minutes at 1,000 env steps/s, DQN under 2 at 2,000/s), so a kill loses at most
    that, for a checkpoint costing well under a second; bcpi (50,000 plant steps/s) then
    checkpoints after every iteration, which its small state makes cheap. Not part of what
    the training is: changing it neither changes the result nor voids a checkpoint."""
    backend: str = registry.REFERENCE_BACKEND
    """Which backend trains the learners that have it, one the registry declares: 'sb3'
    (stable-baselines3 and the torch code built on it: the reference, what the paper ran) or
    the compiled one (workloads.learners.compiled.backend: the whole training loop, plant included,
    compiled with JAX: dqn, dqnrb, ppo, ppobc, with SB3 2.2's semantics). A learner with only
    one backend (bc, the learners beyond the paper) trains on it whatever this says;
    metrics.json and agent.json name the backend that trained a run."""
    numerics: str = numerics_of_process.NATIVE
    """Which instructions the libraries may use, and so on which machines a run's floats
    repeat: 'native' (the best this CPU has: bit for bit on the machine that trained it, in
    distribution elsewhere; every run trained before the setting existed) or 'portable' (XLA,
    ATen, oneDNN and MKL pinned to AVX2 with FMA and to host-independent choices, set before
    they load, Ray workers included; see docs/reproducibility.md). metrics.json records it
    with the CPU and the libraries' versions."""
    sections: Mapping[str, object] = field(default_factory=dict)
    """Section name -> its settings, for every section a registered learner reads."""

    def __init__(self, sections: Mapping[str, object] | None = None, **values) -> None:
        # Sections may also be given by name, TrainSettings(bc=BCSettings(...)), so that
        # dataclasses.replace(settings, bc=...) works like it does for a field.
        shared = {f.name: f for f in dataclasses.fields(self) if f.name != "sections"}
        for name, spec in shared.items():
            object.__setattr__(self, name, values.pop(name, spec.default))
        object.__setattr__(self, "sections", {**(sections or {}), **values})
        self.__post_init__()

    def __post_init__(self) -> None:
        positive(self, "timesteps", "eval_freq", "final_eval_episodes", "torch_threads", "runs")
        at_most(self, MAX_RUNS, "runs")
        at_most(self, MAX_TIMESTEPS, "timesteps")
        at_most(self, MAX_EVAL_EPISODES, "final_eval_episodes")
        at_most(self, MAX_TORCH_THREADS, "torch_threads")
        at_least(self, 0, "checkpoint_every", "seed")
        at_most(self, MAX_LEARNER_SEED, "seed")
        check_evaluations(self.timesteps, self.eval_freq)
        if self.numerics not in numerics_of_process.NUMERICS:
            raise SettingError(
                "numerics", f"must be one of {', '.join(numerics_of_process.NUMERICS)}, got {self.numerics!r}"
            )
        if self.backend not in registry.backend_names():
            raise SettingError("backend", f"must be one of {', '.join(registry.backend_names())}, got {self.backend!r}")
        known = registry.settings_sections()
        for name, value in self.sections.items():
            if name not in known:
                raise SettingError(
                    name, f"no learner reads a settings section of this name (known: {', '.join(known)})"
                )
            if not isinstance(value, known[name]):
                raise SettingError(name, f"must be {known[name].__name__}, got {type(value).__name__}")
        # Every section present, defaults where none was given: equal settings compare equal.
        object.__setattr__(self, "sections", {name: self.sections.get(name) or cls() for name, cls in known.items()})

    def __getattr__(self, name: str):
        # Only reached when normal lookup fails: a section by name, defaults if not given.
        if name.startswith("_") or name == "sections":
            raise AttributeError(name)
        return self.section(name)

    def section(self, name: str):
        """The settings of section `name` (its class's defaults when the config gives none)."""
        given = self.__dict__.get("sections", {})
        if name in given:
            return given[name]
        known = registry.settings_sections()
        if name not in known:
            raise AttributeError(f"TrainSettings has no field or section {name!r}")
        return known[name]()

    def with_section(self, name: str, value) -> TrainSettings:
        """A copy with section `name` replaced."""
        return TrainSettings(**{**self.shared(), "sections": {**self.sections, name: value}})

    def shared(self) -> dict:
        """The shared fields (budget, evaluation, seed, threads) as a dict."""
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self) if f.name != "sections"}

    def items(self) -> list[tuple[str, object]]:
        """Shared fields, then every section in registry order: what a config writes back."""
        return [*self.shared().items(), *((name, self.section(name)) for name in registry.settings_sections())]


def check_evaluations(timesteps: int, eval_freq: int, field: str = "eval_freq") -> None:
    """SettingError naming `field` when a budget of `timesteps` evaluated every `eval_freq`
    steps would take more than MAX_EVALUATIONS evaluations."""
    if timesteps // eval_freq > MAX_EVALUATIONS:
        least = timesteps // (MAX_EVALUATIONS + 1) + 1
        raise SettingError(
            field,
            f"must be at least {least} for a budget of {timesteps} steps (at most {MAX_EVALUATIONS} "
            f"evaluations a run), got {eval_freq}",
        )


# Shared settings that do not change what one run computes: when it checkpoints, and how
# many runs the study has (a run's own seed is settings.seed). Both the checkpoint's identity
# and the "already trained" check of orchestrator.train_runs leave them out.
NOT_DECIDING_A_RUN = ("checkpoint_every", "runs")


def deciding_settings(train: Mapping[str, object], learner: str) -> dict:
    """What of a run's train settings decides it: the shared settings but NOT_DECIDING_A_RUN
    and those `learner` ignores, and the settings sections it reads (every section, for a
    learner outside the registry). `train` maps shared field names to values and section
    names to sections (dataclasses or their plain dicts). The one rule for both the "already
    trained" check (orchestrator.train_runs) and a checkpoint's identity
    (workloads.learners.shared.training_job.training_identity)."""
    known = registry.settings_sections()
    if learner in registry.names():
        spec = registry.get(learner)
        ignored, read = spec.ignores_shared, set(spec.sections_read())
    else:
        ignored, read = (), set(known)

    backends = registry.get(learner).backends if learner in registry.names() else registry.backend_names()

    def decides(key: str, value) -> bool:
        if key in known:
            return key in read
        if key == "backend":
            # Only a backend the learner trains on, and the reference one not at all: records
            # written before backends existed hold none.
            return value != registry.REFERENCE_BACKEND and value in backends
        if key == "numerics":
            # Portable only: runs recorded before the setting existed were native and hold none.
            return value != numerics_of_process.NATIVE
        return key not in NOT_DECIDING_A_RUN and key not in ignored

    return {
        key: _with_defaults(known[key], value) if key in known else value
        for key, value in train.items()
        if decides(key, value)
    }


def _with_defaults(section: type, value):
    """A section given as plain data with its class's defaults for the fields it lacks: a record
    written before a field existed (max_grad_norm) reads as trained with that field's default,
    which is what the code of its time used."""
    if not isinstance(value, Mapping):
        return value
    defaults = {f.name: f.default for f in dataclasses.fields(section) if f.default is not dataclasses.MISSING}
    plain = {name: list(v) if isinstance(v, tuple) else v for name, v in defaults.items()}
    return {**plain, **value}
