"""Experiment configs: YAML files loaded into typed, validated dataclasses.

Several files may be given; later files override earlier ones key by key. Every error
names the file and the field's path (`ga.population_size`) and says what was expected.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from envs.params import PlantParams
from envs.settings import SettingError, at_least, at_most, within
from orchestrator.errors import UserError
from orchestrator.limits import MAX_CONCURRENCY, MAX_HORIZON, MAX_TRIALS
from orchestrator.seeds import MAX_SEED, MAX_SEEDS, format_seeds, parse_seeds
from workloads.learners import registry
from workloads.learners.shared.train_settings import (
    MAX_LEARNER_SEED,
    MAX_RUNS,
    MAX_TIMESTEPS,
    TrainSettings,
    check_evaluations,
)
from workloads.search.ga import MAX_GA_PLANT_STEPS, GAConfig, check_ga_budget

SEED_SETS = ("demo_seeds", "train_seeds", "eval_seeds", "benchmark_seeds", "tuning_seeds", "final_seeds")
MAX_CONFIG_BYTES = 1_000_000
"""Size of one config file at most: a config is a page of settings (seed sets are ranges), and
a YAML parser needs many times a file's size in memory."""
MAX_CONFIG_VALUES = 100_000
"""Values (mapping entries and list items) in one config file at most, counted with its YAML
aliases followed, so that a few lines of nested aliases cannot stand for billions of values."""
MAX_CONFIG_SEEDS = 2 * MAX_SEEDS
"""Seeds of all six seed sets of a config together at most: they are held at once and checked
against each other for overlap."""
MAX_PART_TRANSITIONS = 1_000_000
"""Transitions one demonstration task builds in memory at most (demos.chunk_size x horizon):
about 300 MB of rows before they are written."""
MAX_BENCHMARK_CHUNK = 10_000
"""Seeds per benchmark task at most."""
MAX_BOOTSTRAP_SAMPLES = 1_000_000
"""Resamples of a bootstrap interval at most: the statistics keep one estimate per resample."""
MAX_BOOTSTRAP_DRAWS = 100_000_000
"""Resamples x seeds of one bootstrap at most: some of the report's intervals draw all the
resamples at once (16 bytes a draw, 1.6 GB at this size); the paper's 10,000 x 100 is 1,000,000."""


class Seeds(tuple):
    """A seed set from text like '10108-10347' or '1,5,9-12' (a tuple of ints)."""


@dataclass(frozen=True)
class DemoSettings:
    """How demonstrations are generated and filtered."""

    min_margin: float = 0.15
    """Accept a GA sequence when it beats the rule-based return by at least this share of |RB|."""
    ga_seed: int = 0
    """Seed of the GA's generators (combined with each scenario seed)."""
    random_seed: int = 0
    """Seed of the random baseline's generators (combined with each scenario seed)."""
    store: str = ""
    """Demonstration store (path or pyarrow URI); empty: <run directory>/demos."""
    chunk_size: int = 0
    """Seeds per Ray task; 0 chooses so that each worker gets about four tasks (at most 64 seeds)."""

    def __post_init__(self) -> None:
        at_least(self, 0, "min_margin", "chunk_size", "ga_seed", "random_seed")
        at_most(self, MAX_SEED, "ga_seed", "random_seed")
        at_most(self, MAX_PART_TRANSITIONS, "chunk_size")


@dataclass(frozen=True)
class BenchmarkSettings:
    """The final comparison on held-out seeds and its statistics."""

    short_horizon_steps: int = 15
    """Horizon of the short-horizon study, where the exhaustive optimum is known."""
    short_horizon_seeds: int = 50
    """Seeds of the short-horizon study, taken from the start of benchmark_seeds."""
    bootstrap_samples: int = 10_000
    """Resamples of every bootstrap confidence interval."""
    confidence: float = 0.95
    """Level of the confidence intervals; 1 - confidence is the test's significance level."""
    ga_seed: int = 1
    """Seed of the GA re-run on each benchmark seed (the oracle upper bound)."""
    ga_runs: int = 1
    """GA runs on each benchmark seed, run k searching with seed ga_seed + k: the oracle's own
    spread over its seeds, bootstrapped like a learner's training runs (1: one GA, no run number)."""
    random_seed: int = 0
    """Seed of the random agent's generators (combined with each seed)."""
    chunk_size: int = 0
    """Seeds per Ray task; 0 chooses: 25 for the GA and the exhaustive search, which plan seed
    by seed, and every seed of a run in one task for the agents that play them in lockstep
    (learners, random, rule-based; at most 10,000)."""

    def __post_init__(self) -> None:
        if not 1 <= self.short_horizon_steps <= 22:
            raise SettingError(
                "short_horizon_steps", f"must be in 1..22 (exhaustive search), got {self.short_horizon_steps}"
            )
        at_least(self, 1, "short_horizon_seeds", "ga_runs")
        at_least(self, 0, "chunk_size")
        at_most(self, MAX_BENCHMARK_CHUNK, "chunk_size")
        at_most(self, MAX_RUNS, "ga_runs")
        at_least(self, 100, "bootstrap_samples")
        at_most(self, MAX_BOOTSTRAP_SAMPLES, "bootstrap_samples")
        at_least(self, 0, "ga_seed", "random_seed")
        at_most(self, MAX_SEED, "ga_seed", "random_seed")
        if not 0.5 < self.confidence < 1:
            raise SettingError("confidence", f"must be in (0.5, 1), got {self.confidence}")


@dataclass(frozen=True)
class TuneSettings:
    """A hyperparameter study (evodemo tune): its size, budgets and search space."""

    trials: int = 40
    """Trials of the study."""
    concurrency: int = 2
    """Trials running at once: TPE is asked for this many, and for the next ones when all have finished."""
    seed: int = 0
    """Seed of Optuna's TPE sampler."""
    evaluations_per_seed: int = 2600
    """GA target: fitness evaluations per tuning seed (population x (generations + 1) is capped to it)."""
    timesteps: int = 100_000
    """Learner targets: environment steps per trial."""
    eval_freq: int = 10_000
    """Learner targets: steps between the evaluations reported to Ray Tune."""
    grace_period: int = 20_000
    """ASHA: steps every trial gets before it may be stopped."""
    reduction_factor: int = 3
    """ASHA: one in this many trials goes on at each rung."""
    runs_per_trial: int = 1
    """Learner targets: independent training runs per trial (seeds as in train.runs), scored by
    their mean so that the best trial is not the one whose single seed was lucky."""
    select_top: int = 0
    """Learner targets: after the trials, the best this many of those that trained the whole
    budget are trained again with select_runs new seeds each, and the best mean over those runs
    is the study's choice (the best single trial is flattered by its seed's luck); 0: the best
    trial's own score decides."""
    select_runs: int = 3
    """Learner targets: new training runs of each trial select_top re-trains (runs 1.. of the
    trial's seed, as train.runs numbers them: the trial itself was run 0)."""
    reuse_workers: bool = True
    """Run a trial in the worker process of a trial before it where Ray Tune can (its imports
    done, the compiled programs of the same shapes in memory); false: a new process a trial.
    What it saves is benchmarks/bench_tuning_overhead.py's figure."""
    space: dict[str, typing.Any] = field(default_factory=dict)
    """Parameter -> {distribution: uniform|loguniform|int|int_log|categorical, low, high | choices}."""

    def __post_init__(self) -> None:
        at_least(
            self,
            1,
            "trials",
            "concurrency",
            "evaluations_per_seed",
            "timesteps",
            "eval_freq",
            "grace_period",
            "runs_per_trial",
            "select_runs",
        )
        at_least(self, 0, "select_top")
        at_most(self, MAX_TRIALS, "select_top")
        at_most(self, MAX_RUNS, "select_runs")
        at_least(self, 2, "reduction_factor")
        at_most(self, MAX_TRIALS, "trials")
        at_most(self, MAX_CONCURRENCY, "concurrency")
        at_most(self, MAX_TIMESTEPS, "timesteps")
        at_most(self, MAX_RUNS, "runs_per_trial")
        check_evaluations(self.timesteps, self.eval_freq)
        at_least(self, 0, "seed")
        at_most(self, MAX_LEARNER_SEED, "seed")
        if self.grace_period > self.timesteps * self.runs_per_trial:
            raise SettingError(
                "grace_period",
                f"must be at most timesteps x runs_per_trial ({self.timesteps} x {self.runs_per_trial} steps), got "
                f"{self.grace_period}: a trial ends before ASHA may stop it",
            )


@dataclass(frozen=True)
class ExperimentConfig:
    """One experiment: seed sets, plant, GA, demonstration and training settings."""

    name: str = "experiment"
    """Name of the experiment; the default run directory is runs/<name>."""
    horizon: int = 100
    """Steps per demonstration and per GA sequence."""
    demo_seeds: Seeds = field(default_factory=lambda: Seeds(range(10108, 10348)))
    """Scenario seeds the GA demonstrates on."""
    train_seeds: Seeds = field(default_factory=lambda: Seeds(range(20000, 21000)))
    """Scenario seeds RL training episodes are drawn from."""
    eval_seeds: Seeds = field(default_factory=lambda: Seeds(range(30000, 30010)))
    """Scenario seeds of the evaluations during training."""
    benchmark_seeds: Seeds = field(default_factory=lambda: Seeds(range(1, 101)))
    """Held-out scenario seeds of the final benchmark."""
    tuning_seeds: Seeds = field(default_factory=lambda: Seeds(range(40000, 40020)))
    """Scenario seeds of hyperparameter tuning objectives."""
    final_seeds: Seeds = field(default_factory=lambda: Seeds(range(900_000, 900_500)))
    """The final test set: used by `evodemo benchmark --final` and the report's final table
    only, never to choose anything (benchmark_seeds served as a validation set)."""
    plant: PlantParams = field(default_factory=PlantParams)
    ga: GAConfig = field(default_factory=GAConfig)
    demos: DemoSettings = field(default_factory=DemoSettings)
    train: TrainSettings = field(default_factory=TrainSettings)
    benchmark: BenchmarkSettings = field(default_factory=BenchmarkSettings)
    tune: TuneSettings = field(default_factory=TuneSettings)
    learners: dict[str, int] = field(default_factory=dict)
    """What `evodemo run` trains, benchmarks and reports: learner -> its number of runs (e.g.
    {bc: 5, dqfd: 3}); empty: the paper's five with train.runs each. A learner that starts from
    BC gets as many BC runs as it needs. `evodemo train --algo` ignores it."""
    learner_settings: dict[str, dict[str, typing.Any]] = field(default_factory=dict)
    """Learner -> its own settings sections, the fields given replacing the train section's for
    that learner alone (e.g. {ppobc: {ppo: {learning_rate: 0.001}}}): how one study trains ppo and
    ppobc, or dqn and dqnrb, each with its own tuned settings although they read one section. A
    learner that starts from BC starts from the BC these give bc."""

    def __post_init__(self) -> None:
        """The checks that take two sections: budgets that are products of fields."""
        within(self, "horizon", 1, MAX_HORIZON)
        # The default run directory is runs/<name>: a name with a separator, '..' or nothing
        # would put it elsewhere (runs/ itself, or outside runs/).
        if self.name in ("", ".", "..") or any(c in self.name for c in "/\\\0") or self.name != self.name.strip():
            raise SettingError(
                "name", f"must be a plain directory name (runs/<name> is the default run directory), got {self.name!r}"
            )
        known = registry.names()
        for name, runs in self.learners.items():
            if name not in known:
                raise SettingError(f"learners.{name}", f"is not a learner; known: {', '.join(known)}")
            if isinstance(runs, bool) or not isinstance(runs, int) or not 1 <= runs <= MAX_RUNS:
                raise SettingError(f"learners.{name}", f"must be a number of runs in 1..{MAX_RUNS}, got {runs!r}")
        try:
            check_ga_budget(self.ga, self.horizon)
        except SettingError as error:
            raise SettingError(f"ga.{error.field}", error.reason) from None
        if self.demos.chunk_size * self.horizon > MAX_PART_TRANSITIONS:
            raise SettingError(
                "demos.chunk_size x horizon",
                f"must be at most {MAX_PART_TRANSITIONS} transitions per task, "
                f"got {self.demos.chunk_size} x {self.horizon}",
            )
        if self.tune.evaluations_per_seed * self.horizon > MAX_GA_PLANT_STEPS:
            raise SettingError(
                "tune.evaluations_per_seed x horizon",
                f"must be at most {MAX_GA_PLANT_STEPS} plant steps per tuning seed, "
                f"got {self.tune.evaluations_per_seed} x {self.horizon}",
            )
        sizes = {name: len(getattr(self, name)) for name in SEED_SETS}
        if sum(sizes.values()) > MAX_CONFIG_SEEDS:
            raise SettingError(
                " + ".join(SEED_SETS),
                f"must hold at most {MAX_CONFIG_SEEDS} seeds together, got {sum(sizes.values())}",
            )
        for name in ("benchmark_seeds", "final_seeds"):
            check_bootstrap_draws(self.benchmark.bootstrap_samples, sizes[name], name)
        for learner in self.learner_settings:
            self.train_for(learner)  # every learner's own sections build, or the field is named

    def train_for(self, learner: str) -> TrainSettings:
        """The train settings `learner` trains with: the train section, with learner_settings of
        the BC it starts from (if it does) and then its own. SettingError naming the field
        (learner_settings.<learner>.<section>.<field>) when they do not build."""
        if learner not in registry.names():
            raise SettingError(f"learner_settings.{learner}", f"is not a learner; known: {', '.join(registry.names())}")
        train = self.train
        for name in ([registry.BC] if registry.get(learner).starts_from_bc else []) + [learner]:
            train = _with_learner_sections(train, name, self.learner_settings.get(name, {}))
        return train

    def run_plan(self, runs: int | None = None) -> dict[str, int]:
        """Learner -> runs that `evodemo run` trains, in training order: `learners`, else the
        paper's five with train.runs each; `runs` (--runs) overrides every count."""
        plan = self.learners or {name: self.train.runs for name in registry.paper_learners()}
        return {name: runs if runs is not None else plan[name] for name in registry.training_order(plan)}

    def demo_settings_id(self) -> str:
        """Identity of everything that decides a demonstration row (not which seeds)."""
        key = {
            "horizon": self.horizon,
            "plant": self.plant.to_dict(),
            "ga": self.ga.to_dict(),
            "ga_seed": self.demos.ga_seed,
            "random_seed": self.demos.random_seed,
            "min_margin": self.demos.min_margin,
        }
        return hashlib.sha256(json.dumps(key, sort_keys=True).encode()).hexdigest()[:16]

    def to_dict(self) -> dict:
        """Plain data (seed sets as compact text) that loads back into the same config."""
        return to_plain(self)


def _with_learner_sections(train: TrainSettings, learner: str, sections: dict) -> TrainSettings:
    own = dict(registry.get(learner).settings)
    for section, values in sections.items():
        where = f"learner_settings.{learner}.{section}"
        if section not in own:
            raise SettingError(where, f"is not a settings section of {learner} (its own: {', '.join(own)})")
        try:
            built = build(own[section], merge(to_plain(train.section(section)), values or {}))
        except ValueError as error:
            raise SettingError(where, str(error)) from None
        train = train.with_section(section, built)
    return train


def check_bootstrap_draws(samples: int, n_seeds: int, seeds_name: str) -> None:
    """SettingError when bootstrapping `n_seeds` seeds `samples` times would draw more than
    MAX_BOOTSTRAP_DRAWS values."""
    if samples * n_seeds > MAX_BOOTSTRAP_DRAWS:
        raise SettingError(
            f"benchmark.bootstrap_samples x {seeds_name}",
            f"must be at most {MAX_BOOTSTRAP_DRAWS} draws, got {samples} x {n_seeds} seeds; "
            "lower benchmark.bootstrap_samples",
        )


def to_plain(value):
    """A config value as plain data (seed sets as compact text, sections as dicts, tuples as
    lists) that the config loader reads back into the same value."""
    if isinstance(value, Seeds):
        return format_seeds(value)
    if isinstance(value, TrainSettings):
        return {name: to_plain(v) for name, v in value.items()}
    if dataclasses.is_dataclass(value):
        return {f.name: to_plain(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, tuple):
        return [to_plain(v) for v in value]
    return value


def _type_name(hint) -> str:
    return getattr(hint, "__name__", str(hint))


def _convert(hint, value, where: str):
    """`value` from YAML as type `hint`, or a ValueError naming `where`."""
    origin = typing.get_origin(hint)
    if hint is Seeds:
        return Seeds(parse_seeds(value, where))
    if dataclasses.is_dataclass(hint):
        return build(hint, value, where)
    if origin in (typing.Union, types.UnionType):
        options = [h for h in typing.get_args(hint) if h is not type(None)]
        if value is None and len(options) < len(typing.get_args(hint)):
            return None
        return _convert(options[0], value, where)
    if origin is tuple:
        if not isinstance(value, (list, tuple)):
            raise ValueError(f"{where}: expected a list, got {value!r}")
        args = typing.get_args(hint)
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_convert(args[0], v, f"{where}[{i}]") for i, v in enumerate(value))
        if len(value) != len(args):
            raise ValueError(f"{where}: expected {len(args)} values, got {len(value)}")
        return tuple(_convert(a, v, f"{where}[{i}]") for i, (a, v) in enumerate(zip(args, value, strict=True)))
    if origin is dict:
        if not isinstance(value, dict):
            raise ValueError(f"{where}: expected a mapping, got {value!r}")
        key_type, value_type = typing.get_args(hint)
        return {_convert(key_type, k, where): _convert(value_type, v, f"{where}.{k}") for k, v in value.items()}
    if hint is bool:
        if not isinstance(value, bool):
            raise ValueError(f"{where}: expected true or false, got {value!r}")
        return value
    if hint is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ValueError(f"{where}: expected a whole number, got {value!r}")
        return value
    if hint is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ValueError(f"{where}: expected a number, got {value!r}")
        return float(value)
    if hint is str:
        if not isinstance(value, str):
            raise ValueError(f"{where}: expected text, got {value!r}")
        return value
    if hint is typing.Any:
        return value
    raise TypeError(f"{where}: no loader for type {_type_name(hint)}")


def build(cls, data, where: str = ""):
    """An instance of dataclass `cls` from a mapping; ValueError naming the field on bad input."""
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ValueError(f"{where or 'config'}: expected a mapping of settings, got {data!r}")
    hints = typing.get_type_hints(cls)
    names = [f.name for f in dataclasses.fields(cls)]
    # The train section's learner sections are declared by the learner registry.
    sections = registry.settings_sections() if cls is TrainSettings else {}
    names = [n for n in names if n != "sections"] if sections else names
    unknown = [k for k in data if k not in names and k not in sections]
    if unknown:
        path = f"{where}.{unknown[0]}" if where else str(unknown[0])
        raise ValueError(f"{path}: unknown setting (known here: {', '.join([*names, *sections])})")
    values = {
        name: _convert(hints[name], data[name], f"{where}.{name}" if where else name) for name in data if name in names
    }
    if sections:
        values["sections"] = {
            name: build(sections[name], data[name], f"{where}.{name}" if where else name)
            for name in sections
            if name in data
        }
    try:
        return cls(**values)
    except SettingError as error:
        path = f"{where}.{error.field}" if where else error.field
        raise ValueError(f"{path}: {error.reason}") from None
    except ValueError as error:
        raise ValueError(f"{where or 'config'}: {error}") from None


def merge(base: dict, override: dict) -> dict:
    """Deep merge of two mappings; the override wins key by key."""
    merged = dict(base)
    for key, value in override.items():
        if isinstance(value, dict) and isinstance(merged.get(key), dict):
            merged[key] = merge(merged[key], value)
        else:
            merged[key] = value
    return merged


def read_yaml(path: str | Path) -> dict:
    """The mapping in a YAML file; UserError naming the file if it is missing or malformed."""
    path = Path(path)
    if not path.is_file():
        raise UserError(f"config file {str(path)!r} does not exist (or is not a file)")
    size = path.stat().st_size
    if size > MAX_CONFIG_BYTES:
        raise UserError(
            f"{path}: a config file must be at most {MAX_CONFIG_BYTES} bytes, got {size}; "
            "write seed sets as ranges like '1-100000'"
        )
    try:
        data = yaml.safe_load(path.read_text())
    except (yaml.YAMLError, UnicodeDecodeError) as error:
        mark = getattr(error, "problem_mark", None)
        where = f" at line {mark.line + 1}" if mark else ""
        problem = getattr(error, "problem", None) or getattr(error, "reason", None) or error
        raise UserError(f"{path}: not valid YAML{where}: {problem}") from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise UserError(f"{path}: expected a mapping of settings at the top, got {type(data).__name__}")
    if _count_values(data, MAX_CONFIG_VALUES) > MAX_CONFIG_VALUES:
        raise UserError(
            f"{path}: a config must hold at most {MAX_CONFIG_VALUES} values (YAML aliases counted where they "
            "are used); write seed sets as ranges and repeat fewer settings"
        )
    return data


def _count_values(data, limit: int) -> int:
    """Values in nested mappings and lists, aliases counted each time they are used; stops
    counting once past `limit`, so it takes bounded time whatever the aliases expand to."""
    count, stack = 0, [data]
    while stack and count <= limit:
        value = stack.pop()
        if isinstance(value, dict):
            count += len(value)
            stack.extend(value.values())
        elif isinstance(value, list):
            count += len(value)
            stack.extend(value)
    return count


def load_config(paths) -> ExperimentConfig:
    """Load and merge config files (later ones win) and validate; UserError on bad input."""
    paths = [paths] if isinstance(paths, (str, Path)) else list(paths)
    merged: dict = {}
    for path in paths:
        merged = merge(merged, read_yaml(path))
    source = " + ".join(str(p) for p in paths) or "config"
    try:
        config = build(ExperimentConfig, merged)
    except (ValueError, TypeError) as error:
        raise UserError(f"{source}: {error}") from None
    check_disjoint_seeds(config, source)
    return config


def check_disjoint_seeds(config: ExperimentConfig, source: str = "config") -> None:
    """UserError naming the seed sets that share seeds, and the shared seeds."""
    sets = {name: frozenset(getattr(config, name)) for name in SEED_SETS}
    for i, first in enumerate(SEED_SETS):
        for second in SEED_SETS[i + 1 :]:
            shared = sets[first] & sets[second]
            if shared:
                raise UserError(
                    f"{source}: {first} and {second} overlap in seeds {format_seeds(shared)}; "
                    "seed sets must be disjoint so that no result is measured on seeds it learned from"
                )
