"""What every learner shares: the train settings (shared budget and evaluation, plus one
section per learner family, declared by the registry), the job, the training environment,
one "evaluate on schedule, keep the best, keep the better of final and best" helper, and the
checkpoints that let a killed training resume."""

from __future__ import annotations

import copy
import dataclasses
import hashlib
import json
import pickle
import random
import shutil
import time
import warnings
import zipfile
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import gymnasium as gym
import numpy as np

from envs import ENV_ID, HORIZON
from envs.params import PlantParams
from envs.settings import EvodemoError, InputError, SettingError, at_least, at_most, positive
from workloads.artifacts import (
    BC_POLICY_FILE,
    CHECKPOINT_DIR,
    METRICS_FILE,
    format_seeds,
    publish_directory,
    published_directory,
    remove_published,
    write_agent_metadata,
    write_json,
)
from workloads.evaluation.episodes import play
from workloads.learners import registry

Progress = Callable[[dict], None]
PROGRESS_EVERY = 2_000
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
        return {
            "timesteps": self.timesteps,
            "eval_freq": self.eval_freq,
            "final_eval_episodes": self.final_eval_episodes,
            "seed": self.seed,
            "runs": self.runs,
            "torch_threads": self.torch_threads,
            "checkpoint_every": self.checkpoint_every,
        }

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


class MissingDemonstrationsError(EvodemoError, ValueError):
    """A learner that learns from demonstrations was given none."""


@dataclass(frozen=True)
class TrainingJob:
    """Everything a learner needs besides its own settings."""

    run_dir: Path
    settings: TrainSettings
    train_seeds: Sequence[int]
    eval_seeds: Sequence[int]
    plant: PlantParams = field(default_factory=PlantParams)
    demonstrations: object | None = None
    """workloads.demos.Transitions for the learners that read demonstrations."""
    demo_fingerprint: dict | None = None
    bc_policy: Path | None = None
    """BC artifact directory, for the learners that start from BC."""
    progress: Progress | None = None
    timesteps: int | None = None
    """Overrides settings.timesteps when given."""
    run: int = 0
    """Which independent run of the learner this is (its seed is settings.seed)."""
    checkpoint_published: Callable[..., None] | None = None
    """Called as (directory, names) after a checkpoint is published in run_dir/checkpoint
    (names: the files that changed, None for all), so that a run directory kept on object
    storage gets it at once (orchestrator.run_storage.RemoteRun)."""

    @property
    def budget(self) -> int:
        return self.timesteps if self.timesteps is not None else self.settings.timesteps

    def require_demonstrations(self, learner: str):
        if self.demonstrations is None or len(self.demonstrations) == 0:
            raise MissingDemonstrationsError(
                f"{learner} learns from demonstrations and none were given; generate them first "
                "(evodemo demos generate --config ...)"
            )
        return self.demonstrations

    def require_bc_policy(self, learner: str) -> Path:
        if self.bc_policy is None:
            raise InputError(f"{learner} needs the run directory of a trained bc learner (bc_policy)")
        return Path(self.bc_policy)

    def report(self, learner: str, **fields) -> None:
        if self.progress is not None:
            self.progress({"learner": learner, **fields})


def prepare(job: TrainingJob) -> None:
    import torch

    torch.set_num_threads(job.settings.torch_threads)
    job.run_dir.mkdir(parents=True, exist_ok=True)


def make_training_env(job: TrainingJob) -> gym.Env:
    """SortingPlant-v0 whose reset() draws scenario seeds from the train seeds."""
    return gym.make(ENV_ID, seed_pool=list(job.train_seeds), params=job.plant)


def evaluate(agent, seeds: Sequence[int], plant: PlantParams | None = None) -> np.ndarray:
    """Returns of `agent` (deterministic actions) on one 100-step episode per seed."""
    return np.array([play(agent, seed, HORIZON, plant).episode_return for seed in seeds])


class LearningCurve:
    """Evaluations during training: (timesteps, mean, std, wall seconds)."""

    def __init__(self) -> None:
        self.rows: list[dict] = []
        self.started = time.perf_counter()

    def add(self, timesteps: int, returns: np.ndarray) -> dict:
        row = {
            "timesteps": int(timesteps),
            "eval_mean": float(np.mean(returns)),
            "eval_std": float(np.std(returns)),
            "wall_s": time.perf_counter() - self.started,
        }
        self.rows.append(row)
        return row

    def write(self, run_dir: Path) -> None:
        import pyarrow as pa
        import pyarrow.csv as pacsv
        import pyarrow.parquet as pq

        table = pa.Table.from_pylist(self.rows) if self.rows else pa.table({"timesteps": pa.array([], pa.int64())})
        pq.write_table(table, run_dir / "learning_curve.parquet")
        pacsv.write_csv(table, run_dir / "learning_curve.csv")

    @property
    def best(self) -> dict | None:
        return max(self.rows, key=lambda r: r["eval_mean"]) if self.rows else None


class KeepBest:
    """Evaluation on the eval seeds during training, keeping the best model, and the paper's
    last step: the final and the best model compared on the final evaluation episodes, the
    better one kept.

    `snapshot()` returns something `restore(snapshot)` turns back into an agent (a saved
    best_model.zip and its loader, or a copied state dict and a policy to load it into).
    """

    def __init__(self, job: TrainingJob, learner: str, snapshot: Callable[[], object]) -> None:
        self.job, self.learner, self._snapshot = job, learner, snapshot
        self.curve = LearningCurve()
        self.best_mean = -np.inf
        self.best = None

    def evaluate(self, agent, steps: int, progress_steps: int | None = None) -> float:
        """One evaluation at `steps`, recorded on the curve; a new best is snapshotted."""
        row = self.curve.add(steps, evaluate(agent, self.job.eval_seeds, self.job.plant))
        if row["eval_mean"] > self.best_mean:
            self.best_mean, self.best = row["eval_mean"], self._snapshot()
        self.job.report(
            self.learner, timesteps=steps if progress_steps is None else progress_steps, eval_return=row["eval_mean"]
        )
        return row["eval_mean"]

    def keep_better(self, final_agent, restore: Callable[[object], object]) -> tuple[object, dict]:
        """The better of the final agent and the best snapshot on the final evaluation
        episodes (the final one on ties), and the record metrics.json keeps of the choice."""
        seeds = list(self.job.eval_seeds)[: self.job.settings.final_eval_episodes]
        final_return = float(np.mean(evaluate(final_agent, seeds, self.job.plant)))
        kept, kept_agent, kept_return, best_return = "final", final_agent, final_return, None
        if self.best is not None:
            best_agent = restore(self.best)
            best_return = float(np.mean(evaluate(best_agent, seeds, self.job.plant)))
            if best_return > final_return:
                kept, kept_agent, kept_return = "best", best_agent, best_return
        record = {
            "final_eval_return": final_return,
            "best_eval_return": best_return,
            "kept": kept,
            "kept_eval_return": kept_return,
            "final_eval_seeds": seeds,
        }
        return kept_agent, record


def state_snapshot(policy) -> Callable[[], dict]:
    """A KeepBest snapshot of a torch module: a copy of its state dict."""
    return lambda: copy.deepcopy(policy.state_dict())


def restore_state(policy) -> Callable[[dict], object]:
    """KeepBest's restore for state snapshots: the state loaded into a copy of `policy`."""

    def restore(state: dict):
        other = copy.deepcopy(policy)
        other.load_state_dict(state)
        return other

    return restore


def save_policy_state(job: TrainingJob, learner: str, policy, env, kept_policy) -> None:
    """The kept policy's state dict as the run's artifact (loaded into `policy` too)."""
    import torch

    state = copy.deepcopy(kept_policy.state_dict())
    policy.load_state_dict(state)
    torch.save(state, job.run_dir / BC_POLICY_FILE)
    write_agent_metadata(
        job.run_dir, learner, env, BC_POLICY_FILE, job.plant, {"policy": "imitation FeedForward32Policy state dict"}
    )


def finish(job: TrainingJob, learner: str, curve: LearningCurve, started: float, extra: dict, checkpoints=None) -> dict:
    """Write the learning curve and metrics.json, then remove the run's checkpoint (a finished
    run keeps none); the metrics. `checkpoints` (a `Checkpoints`) says whether and from which
    step the run was resumed."""
    curve.write(job.run_dir)
    best = curve.best
    metrics = {
        "learner": learner,
        "timesteps": job.budget,
        "wall_s": time.perf_counter() - started,
        "best_eval_return_during_training": best["eval_mean"] if best else None,
        "demonstrations": job.demo_fingerprint,
        "resumed_from_step": checkpoints.resumed_from_step if checkpoints is not None else None,
        "resumes": checkpoints.resumes if checkpoints is not None else 0,
        "run": job.run,
        "seed": job.settings.seed,
        # The scenarios it learned from and was selected on: the benchmark refuses these.
        "seeds": {"train": format_seeds(job.train_seeds), "eval": format_seeds(job.eval_seeds)},
        **extra,
    }
    if metrics.get("env_steps") and metrics["wall_s"] > 0:
        metrics["env_steps_per_s"] = metrics["env_steps"] / metrics["wall_s"]
    write_json(job.run_dir / METRICS_FILE, metrics)
    remove_published(job.run_dir / CHECKPOINT_DIR)
    job.report(
        learner, timesteps=metrics["timesteps"] or job.budget, done=True, eval_return=metrics.get("kept_eval_return")
    )
    return metrics


CHECKPOINT_FORMAT = 1
CHECKPOINT_MANIFEST = "checkpoint.json"
CHECKPOINT_STATE = "state.pt"


@dataclass(frozen=True)
class Resumed:
    """The checkpoint a training resumes from."""

    step: int
    """Budget units done when it was written (env steps, plant steps, or epochs for bc)."""
    directory: Path
    """The complete checkpoint directory, for the learner's own files in it."""
    state: dict
    """Its state.pt: the learner's tensors and counters (the generators are restored by
    `Checkpoints.restore_random_state`)."""
    extra: dict
    """What the learner recorded of its setup when it started (for metrics.json)."""


class Checkpoints:
    """The checkpoints of one training run, in RUN_DIR/checkpoint/, and its resumption.

    A checkpoint holds `checkpoint.json` (the step, the training's identity, the learning
    curve and best return so far, how often the run was resumed, the learner's setup record),
    `state.pt` (torch.save of tensors and plain data, read with weights_only: the learner's
    state, the best snapshot of state-dict learners, and the python, numpy and torch global
    generators) and the learner's own files (SB3: model.zip, replay_buffer.pkl,
    best_model.zip). It is published whole (`workloads.artifacts.publish_directory`): a kill
    leaves the previous checkpoint or the new one, never half of one.

    Made when a learner starts. A run that finished (metrics.json present) is being trained
    again: its metrics.json and any checkpoint are removed. Otherwise a complete checkpoint
    made for this same training (learner, budget, every setting it reads but
    checkpoint_every, seeds, plant, demonstrations, BC start) is `resumed`; one made for
    another training is removed with a warning, and the training starts from scratch.
    """

    def __init__(self, job: TrainingJob, learner: str) -> None:
        self.job, self.learner = job, learner
        self.every = job.settings.checkpoint_every
        self.directory = job.run_dir / CHECKPOINT_DIR
        self.identity = training_identity(job, learner)
        self.resumed_from_step: int | None = None
        self.resumes = 0
        self.last_step = 0
        self.started = time.perf_counter()
        """perf_counter() at the start of the run, earlier by the time trained before a resume."""
        self._manifest: dict | None = None
        self.resumed = self._find()

    def _find(self) -> Resumed | None:
        import torch

        if (self.job.run_dir / METRICS_FILE).is_file():
            (self.job.run_dir / METRICS_FILE).unlink()
            remove_published(self.directory)
            return None
        found = published_directory(self.directory)
        if found is None:
            return None
        manifest = _read_manifest(found)
        problem = None
        if manifest is None:
            problem = "unreadable (no complete checkpoint.json)"
        elif manifest.get("format") != CHECKPOINT_FORMAT or manifest.get("learner") != self.learner:
            problem = f"of another learner or format ({manifest.get('learner')!r}, format {manifest.get('format')!r})"
        elif manifest.get("identity") != self.identity:
            problem = "of another training (a setting it reads, its seeds, demonstrations or BC start differ)"
        else:
            try:
                state = torch.load(found / CHECKPOINT_STATE, map_location="cpu", weights_only=True)
            except (OSError, RuntimeError, EOFError, pickle.UnpicklingError, zipfile.BadZipFile) as error:
                problem = f"damaged ({type(error).__name__} reading {CHECKPOINT_STATE})"
        if problem is not None:
            warnings.warn(f"{found}: checkpoint {problem}; training {self.learner} from the start", stacklevel=3)
            remove_published(self.directory)
            return None
        self.resumes = manifest["resumes"] + 1
        self.resumed_from_step = self.last_step = manifest["step"]
        self.started -= manifest["elapsed_s"]
        # Counted in the checkpoint itself, so that a run killed twice before its next
        # checkpoint still counts both resumes.
        write_json(found / CHECKPOINT_MANIFEST, {**manifest, "resumes": self.resumes})
        if self.job.checkpoint_published is not None:
            self.job.checkpoint_published(found, [CHECKPOINT_MANIFEST])
        self._manifest = manifest
        return Resumed(step=manifest["step"], directory=found, state=state, extra=manifest["extra"])

    def due(self, step: int) -> bool:
        """A checkpoint is due at `step`: checkpoint_every is not 0 and a multiple of it was
        passed since the last checkpoint (or the start, or the resumed step)."""
        return self.every > 0 and step // self.every > self.last_step // self.every

    def save(
        self,
        step: int,
        keeper: KeepBest,
        state: dict,
        write_files: Callable[[Path], None] | None = None,
        extra: dict | None = None,
    ) -> None:
        """Publish a checkpoint at `step`: the learner's `state` (tensors, numbers, lists and
        dicts of them), KeepBest's curve and best so far, the global generators, and whatever
        `write_files(directory)` writes; `extra` is the learner's setup record."""
        import torch

        state = {**state, "random": random_state()}
        best = None
        if isinstance(keeper.best, Path):
            best = {"file": keeper.best.name}
        elif keeper.best is not None:
            best = {"state": True}
            state["best"] = keeper.best
        now = time.perf_counter()
        manifest = {
            "format": CHECKPOINT_FORMAT,
            "learner": self.learner,
            "step": int(step),
            "identity": self.identity,
            "resumes": self.resumes,
            "resumed_from_step": self.resumed_from_step,
            "elapsed_s": now - self.started,
            "curve_elapsed_s": now - keeper.curve.started,
            "curve": keeper.curve.rows,
            "best_mean": keeper.best_mean,
            "best": best,
            "extra": extra or {},
        }

        def fill(directory: Path) -> None:
            if best is not None and "file" in best:
                shutil.copyfile(keeper.best, directory / best["file"])
            if write_files is not None:
                write_files(directory)
            torch.save(state, directory / CHECKPOINT_STATE)
            write_json(directory / CHECKPOINT_MANIFEST, manifest)

        publish_directory(self.directory, fill)
        if self.job.checkpoint_published is not None:
            self.job.checkpoint_published(self.directory, None)
        self.last_step = int(step)

    def restore_keeper(self, keeper: KeepBest, progress_steps: int | None = None) -> None:
        """KeepBest as it was at the checkpoint: its curve (wall seconds continuing), best
        return and best snapshot (a snapshot file is copied back where it was); the progress
        callback hears the resumed step."""
        manifest, resumed = self._manifest, self.resumed
        keeper.curve.rows = [dict(row) for row in manifest["curve"]]
        keeper.curve.started = time.perf_counter() - manifest["curve_elapsed_s"]
        keeper.best_mean = float(manifest["best_mean"])
        best = manifest["best"]
        if best is None:
            keeper.best = None
        elif "file" in best:
            target = self.job.run_dir / best["file"]
            shutil.copyfile(resumed.directory / best["file"], target)
            keeper.best = target
        else:
            keeper.best = resumed.state["best"]
        self.job.report(self.learner, timesteps=resumed.step if progress_steps is None else progress_steps)

    def restore_random_state(self) -> None:
        """The python, numpy and torch global generators as they were at the checkpoint (call
        it after building models, which seed them)."""
        set_random_state(self.resumed.state["random"])


def _read_manifest(directory: Path) -> dict | None:
    try:
        manifest = json.loads((directory / CHECKPOINT_MANIFEST).read_text())
    except (OSError, ValueError):
        return None
    if not isinstance(manifest, dict) or not (directory / CHECKPOINT_STATE).is_file():
        return None
    return manifest


# Shared settings that do not change what one run computes: when it checkpoints, and how
# many runs the study has (a run's own seed is settings.seed). Both the checkpoint's identity
# and the "already trained" check of orchestrator.train_runs leave them out.
NOT_DECIDING_A_RUN = ("checkpoint_every", "runs")


def deciding_shared(settings: Mapping[str, object], learner: str) -> dict:
    """`settings` without the shared train settings that do not decide a run of `learner`:
    NOT_DECIDING_A_RUN, and those the learner ignores (none for a learner outside the
    registry). Other keys (a settings section) stay."""
    ignored = registry.get(learner).ignores_shared if learner in registry.names() else ()
    return {k: v for k, v in settings.items() if k not in NOT_DECIDING_A_RUN and k not in ignored}


def training_identity(job: TrainingJob, learner: str) -> str:
    """A digest of everything that decides a training run: a checkpoint resumes only the run
    it was made for."""
    try:
        spec = registry.get(learner)
        sections, budget = spec.sections_read(), spec.budget_of(job.settings, job.timesteps)
    except SettingError:  # a learner outside the registry: every section counts
        sections, budget = tuple(registry.settings_sections()), job.budget
    shared = deciding_shared(job.settings.shared(), learner)
    key = {
        "learner": learner,
        "budget": budget,
        "shared": shared,
        "sections": {name: dataclasses.asdict(job.settings.section(name)) for name in sections},
        "train_seeds": [int(s) for s in job.train_seeds],
        "eval_seeds": [int(s) for s in job.eval_seeds],
        "plant": job.plant.to_dict(),
        "demonstrations": demonstrations_digest(job.demonstrations),
        "bc_policy": _file_digest(Path(job.bc_policy) / BC_POLICY_FILE) if job.bc_policy is not None else None,
    }
    return hashlib.sha256(json.dumps(key, sort_keys=True, default=str).encode()).hexdigest()


def demonstrations_digest(demonstrations) -> dict | None:
    """Count and sha256 of the demonstration transitions (None when there are none)."""
    if demonstrations is None:
        return None
    digest = hashlib.sha256()
    for name in ("obs", "action", "reward", "next_obs", "terminated", "truncated"):
        digest.update(np.ascontiguousarray(getattr(demonstrations, name)).tobytes())
    return {"transitions": len(demonstrations), "sha256": digest.hexdigest()}


def _file_digest(path: Path) -> str | None:
    return hashlib.sha256(path.read_bytes()).hexdigest() if path.is_file() else None


def random_state() -> dict:
    """The python, numpy (legacy) and torch global generators, as data torch.load reads with
    weights_only."""
    import torch

    kind, keys, position, has_gauss, cached = np.random.get_state()
    return {
        "python": random.getstate(),
        "numpy": [kind, keys.tolist(), int(position), int(has_gauss), float(cached)],
        "torch": torch.get_rng_state(),
    }


def set_random_state(state: dict) -> None:
    import torch

    random.setstate(state["python"])
    kind, keys, position, has_gauss, cached = state["numpy"]
    np.random.set_state((kind, np.asarray(keys, dtype=np.uint32), position, has_gauss, cached))
    torch.set_rng_state(state["torch"])
