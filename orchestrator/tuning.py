"""Hyperparameter studies: search spaces as data, Optuna's TPE through Ray Tune, ASHA early
stopping for learners, resumable studies, and the best settings written back as a config."""

from __future__ import annotations

import dataclasses
import json
import math
import os
import sys
import time
import typing
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import yaml

from envs import numerics
from envs.settings import InputError, SettingError
from orchestrator.config import ExperimentConfig
from orchestrator.errors import UserError
from orchestrator.run_dir import RunDir, TrainingRun
from orchestrator.run_lease import hold_lease
from orchestrator.store.files import CREDENTIALS_HINT, has_credentials
from orchestrator.train_runs import job_from_config
from orchestrator.tuning_record import learning_seconds, timed_trials
from workloads.evaluation import figures
from workloads.evaluation.run_statistics import compare_runs_paired
from workloads.learners import registry
from workloads.learners.shared.train_settings import run_seed
from workloads.run_layout import (
    BEST_SETTINGS_FILE,
    HELD_OUT_FILE,
    SELECTION_DIR,
    SELECTION_FILE,
    SUMMARY_FILE,
    TRIALS_FILE,
    TUNING_STORAGE_DIR,
    TUNING_STUDY_NAME,
    run_path,
)
from workloads.search.ga import GAConfig, check_ga_budget, run_ga
from workloads.search.objectives import apply_params, ga_config_within_budget, ga_objective

DISTRIBUTIONS = ("uniform", "loguniform", "int", "int_log", "categorical")


def targets() -> list[str]:
    """What `evodemo tune` can study: the GA, and every learner registered as tunable."""
    return ["ga", *registry.tuning_targets()]


def needs_demonstrations(target: str) -> bool:
    """The target reads the demonstration store (directly, or through its BC start)."""
    return target != "ga" and registry.get(target).depends_on_demonstrations


def _section(target: str) -> tuple[str, ...]:
    """Where a target's best settings go in a config."""
    return ("ga",) if target == "ga" else ("train", registry.get(target).section)


def _tunable(target: str) -> list[str]:
    if target == "ga":
        return [f.name for f in dataclasses.fields(GAConfig)]
    return registry.get(target).tunable_parameters()


@dataclass(frozen=True)
class Parameter:
    """One searched parameter: a distribution with bounds (or choices for 'categorical')."""

    name: str
    distribution: str
    low: float | None = None
    high: float | None = None
    choices: tuple | None = None

    @property
    def encoded(self) -> bool:
        """A categorical of non-scalar choices (network widths): searched as the index of a
        choice, since Optuna's categoricals hold only scalars; `value` turns it back."""
        return self.distribution == "categorical" and any(isinstance(c, (list, dict)) for c in self.choices)

    def value(self, sampled):
        """The setting a sampled value stands for (the choice at an index, for `encoded`)."""
        return self.choices[int(sampled)] if self.encoded else _plain(sampled)

    def ends(self) -> dict[str, object]:
        """{'low': .., 'high': ..} (whole numbers for int distributions), or {'choices[i]': ..}."""
        if self.distribution == "categorical":
            return {f"choices[{i}]": choice for i, choice in enumerate(self.choices)}
        whole = self.distribution in ("int", "int_log")
        return {end: int(value) if whole else value for end, value in (("low", self.low), ("high", self.high))}

    def to_tune(self):
        from ray import tune

        if self.distribution == "uniform":
            return tune.uniform(self.low, self.high)
        if self.distribution == "loguniform":
            return tune.loguniform(self.low, self.high)
        if self.distribution == "int":
            return tune.randint(int(self.low), int(self.high) + 1)
        if self.distribution == "int_log":
            return tune.lograndint(int(self.low), int(self.high) + 1)
        return tune.choice(list(range(len(self.choices))) if self.encoded else list(self.choices))


def decode(parameters: list[Parameter], sampled: dict) -> dict:
    """The settings a trial's sampled values stand for, one entry per parameter."""
    return {p.name: p.value(sampled[p.name]) for p in parameters if p.name in sampled}


def parse_space(target: str, space: dict, where: str = "tune.space") -> list[Parameter]:
    """The parameters of a space for `target`; UserError naming the field on bad input."""
    if target not in targets():
        raise UserError(f"unknown tuning target {target!r}; choose from {', '.join(targets())}")
    if not space:
        raise UserError(f"{where}: the search space is empty; declare at least one parameter")
    known = _tunable(target)
    parameters = []
    for name, spec in space.items():
        field_where = f"{where}.{name}"
        if name not in known:
            raise UserError(f"{field_where}: not a parameter of {target} (tunable: {', '.join(known)})")
        if not isinstance(spec, dict) or "distribution" not in spec:
            raise UserError(f"{field_where}: expected a mapping with a distribution ({', '.join(DISTRIBUTIONS)})")
        unknown = set(spec) - {"distribution", "low", "high", "choices"}
        if unknown:
            raise UserError(f"{field_where}: unknown key(s) {sorted(unknown)}; use distribution, low, high, choices")
        kind = spec["distribution"]
        if kind not in DISTRIBUTIONS:
            raise UserError(f"{field_where}.distribution: {kind!r} is not one of {', '.join(DISTRIBUTIONS)}")
        if kind == "categorical":
            choices = spec.get("choices")
            if not isinstance(choices, list) or not choices:
                raise UserError(f"{field_where}.choices: a categorical parameter needs a non-empty list of choices")
            parameters.append(Parameter(name, kind, choices=tuple(choices)))
            continue
        low, high = spec.get("low"), spec.get("high")
        numbers = all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in (low, high))
        if not numbers or not low < high:
            raise UserError(f"{field_where}: needs numbers low < high, got low={low!r} high={high!r}")
        if kind in ("int", "int_log") and not (float(low).is_integer() and float(high).is_integer()):
            raise UserError(f"{field_where}: an {kind} parameter needs whole-number bounds, got {low} and {high}")
        if kind in ("loguniform", "int_log") and low <= 0:
            raise UserError(f"{field_where}: a {kind} parameter needs low > 0, got {low}")
        parameters.append(Parameter(name, kind, float(low), float(high)))
    return parameters


def trial_settings(config: ExperimentConfig, target: str, params: dict):
    """The train settings a trial of a learner target trains with: the config's, `params` in the
    target's section, the study's budget and evaluation interval, no checkpoints."""
    spec = registry.get(target)
    train = config.train_for(target)
    return replace(
        train.with_section(spec.section, apply_params(train.section(spec.section), params)),
        timesteps=config.tune.timesteps,
        eval_freq=config.tune.eval_freq,
        # A trial stopped early would leave its checkpoint behind (a DQN's is its whole replay buffer).
        checkpoint_every=0,
    )


def _takes(hint, value) -> bool:
    """`value` (from YAML) is of the type a settings field of type `hint` holds."""
    if hint is int:
        return isinstance(value, int) and not isinstance(value, bool)
    if hint is float:
        return isinstance(value, (int, float)) and not isinstance(value, bool)
    if hint is bool:
        return isinstance(value, bool)
    return True


def check_space_limits(target: str, config: ExperimentConfig, parameters: list[Parameter], where: str) -> None:
    """UserError naming the parameter and the end of its range (or the choice) that its
    settings class refuses, e.g. a buffer_size above its limit, a whole number searched on a
    continuous scale, or a choice of the wrong type, checked against the config's other settings
    and, for a learner, against the study's budget (tune.timesteps): no study starts whose
    trials must fail, learn nothing or exhaust the machine."""
    settings_class = GAConfig if target == "ga" else registry.get(target).settings_class
    hints = typing.get_type_hints(settings_class)
    searched = {p.name for p in parameters}
    for parameter in parameters:
        hint = hints.get(parameter.name)
        if hint is int and parameter.distribution in ("uniform", "loguniform"):
            raise UserError(
                f"{where}.{parameter.name}.distribution: {parameter.name} is a whole number; search it with "
                f"int, int_log or categorical, not {parameter.distribution}"
            )
        for end, value in parameter.ends().items():
            if not _takes(hint, value):
                raise UserError(
                    f"{where}.{parameter.name}.{end}: {value!r} is refused: {parameter.name} takes a value of type "
                    f"{getattr(hint, '__name__', hint)}"
                )
            try:
                if target == "ga":
                    ga = ga_config_within_budget(config.ga, {parameter.name: value}, config.tune.evaluations_per_seed)
                    check_ga_budget(ga, config.horizon)
                else:
                    registry.get(target).check_trainable(
                        trial_settings(config, target, {parameter.name: value}), config.tune.timesteps
                    )
            except (SettingError, InputError) as error:
                # The parameter's limits, and its clashes with fields every trial keeps (a clash
                # with another searched field may not happen in a trial, where that one is sampled too).
                others = searched - {parameter.name}
                if parameter.name in str(error) and not any(other in str(error) for other in others):
                    raise UserError(f"{where}.{parameter.name}.{end}: {value!r} is refused: {error}") from None
    if target != "ga":
        try:  # what every trial shares: the budget against the settings no trial samples
            registry.get(target).check_trainable(trial_settings(config, target, {}), config.tune.timesteps)
        except SettingError as error:
            if not any(name in str(error) for name in searched):
                raise UserError(
                    f"{error.field}: {error.reason} (every trial of the {target} study, whose budget is "
                    f"tune.timesteps {config.tune.timesteps} and tune.eval_freq {config.tune.eval_freq})"
                ) from None


def check_study_demonstrations(target: str, config: ExperimentConfig, transitions: int) -> None:
    """UserError naming the fields and the numbers when the study's trials, or the BC policy they
    start from, cannot train on `transitions` demonstration transitions."""
    start = registry.get(registry.BC)
    if registry.get(target).starts_from_bc:
        try:
            start.check_trainable(config.train_for(registry.BC), transitions=transitions)
        except SettingError as error:
            raise UserError(f"{error.field}: {error.reason} (the BC policy the {target} study starts from)") from None
    spec = registry.get(target)
    if not spec.reads_demonstrations:
        return
    parameters = parse_space(target, config.tune.space)
    searched = {parameter.name for parameter in parameters}
    ends = [({}, "")] + [
        ({parameter.name: value}, f"tune.space.{parameter.name}.{end}: {value!r} is refused: ")
        for parameter in parameters
        for end, value in parameter.ends().items()
    ]
    for params, where in ends:
        try:
            spec.check_trainable(trial_settings(config, target, params), config.tune.timesteps, transitions)
        except SettingError as error:
            # As in check_space_limits: a clash with a searched field other than this one may not happen.
            if not any(name in str(error) for name in searched - set(params)):
                raise UserError(f"{where}{error.field}: {error.reason} (the {target} study)") from None


def _fragment(target: str, values: dict) -> dict:
    """A config fragment that puts `values` where the target's settings live."""
    fragment: dict = values
    for key in reversed(_section(target)):
        fragment = {key: fragment}
    return fragment


def _plain(value):
    if isinstance(value, (np.integer,)):
        return int(value)
    if isinstance(value, (np.floating,)):
        return float(value)
    return value


def _ga_trial(params: dict, config: ExperimentConfig) -> None:
    from ray import tune

    started = time.perf_counter()
    outcome = ga_objective(
        params,
        config.tuning_seeds,
        base=config.ga,
        evaluations_per_seed=config.tune.evaluations_per_seed,
        horizon=config.horizon,
        ga_seed=config.demos.ga_seed,
        plant=config.plant,
    )
    tune.report({**outcome, "trial_wall_s": time.perf_counter() - started, "timesteps": 1})


def trial_job(config: ExperimentConfig, run_dir: Path, settings, run: int, **fields):
    """The training job of a trial's (or a selection's) run `run`: the study's train seeds,
    evaluated and kept-best on the tuning seeds, so that no score of a study was measured on
    the eval seeds the study's own runs keep their best on, nor on the final seeds."""
    return replace(
        job_from_config(config, run_dir, settings, run=run, timesteps=config.tune.timesteps, **fields),
        eval_seeds=config.tuning_seeds,
    )


def trial_directory(context) -> Path:
    """The directory of the trial running here (a Ray Tune context's), where its runs write:
    the one Ray Tune gives a trial's first process, whose files reach the study's folder. Not
    `get_trial_dir()`: for a trial run in the worker of a trial before it (reuse_actors), Ray
    2.61 answers that with the worker's own working directory, which the study never sees."""
    return Path(context.get_storage().trial_driver_staging_path)


class _TrainerClock:
    """A trial's trainer seconds (`train_s`: its runs', the one training now so far) and its
    programs' (`compile_s`: its runs', the one training now once its adapter reported them)."""

    def __init__(self) -> None:
        self.train_s = self.compile_s = self.run_compile_s = 0.0
        self.started: float | None = None

    def start(self) -> None:
        self.started, self.run_compile_s = time.perf_counter(), 0.0

    def compiled(self, seconds: float) -> None:
        self.run_compile_s = seconds

    def stop(self, compile_s: float) -> None:
        self.train_s += time.perf_counter() - self.started
        self.compile_s += compile_s
        self.started, self.run_compile_s = None, 0.0

    def so_far(self) -> dict:
        running = time.perf_counter() - self.started if self.started is not None else 0.0
        return {"train_s": self.train_s + running, "compile_s": self.compile_s + self.run_compile_s}


def _learner_trial(
    params: dict, target: str, config: ExperimentConfig, parameters: list[Parameter], demonstrations, bc_runs
) -> None:
    """One trial: `tune.runs_per_trial` runs of the target with these settings, scored by the
    mean of their kept models' returns on the tuning seeds. With one run, every evaluation is
    reported (ASHA compares trials at equal steps); with several, the running mean after each
    run, at `timesteps` = runs done x the budget (ASHA compares trials at equal numbers of runs).
    Every report says how long the trainer has taken (`train_s`, its programs' compilation
    `compile_s` among it) and what came before it in the trial (`setup_s`: the BC runs pulled),
    so a trial ASHA stops has its timings too; the last also the XLA flags its process trained
    under (`xla_flags`, in Ray Tune's result.json: the trial's artifacts stay on its node, its
    results reach the study's folder)."""
    from ray import tune

    started = time.perf_counter()
    trial_dir = trial_directory(tune.get_context())
    # This node's copies of the BC runs (on object storage, pulled into its cache).
    bc_runs = [run.pull() for run in bc_runs] if bc_runs else bc_runs
    spec = registry.get(target)
    runs = config.tune.runs_per_trial
    budget = config.tune.timesteps
    settings = trial_settings(config, target, decode(parameters, params))

    clock = _TrainerClock()

    def report(update: dict) -> None:
        if update.get("compile_s") is not None:
            clock.compiled(float(update["compile_s"]))
        if runs == 1 and update.get("eval_return") is not None and not update.get("done"):
            tune.report(
                {
                    "score": update["eval_return"],
                    "timesteps": int(update["timesteps"]),
                    "trial_wall_s": time.perf_counter() - started,
                    "setup_s": setup_s,
                    **clock.so_far(),
                }
            )

    scores, seeds = [], []
    setup_s = time.perf_counter() - started
    for k in range(runs):
        job = trial_job(
            config,
            run_path(trial_dir, target, k) if runs > 1 else trial_dir / target,
            settings,
            k,
            demonstrations=demonstrations,
            bc_policy=bc_runs[k] if bc_runs else None,
            progress=report,
        )
        clock.start()
        metrics = spec.trainer(spec.backend_for(job.settings.backend))(job)
        clock.stop(metrics.get("compile_s", 0.0))
        scores.append(metrics["kept_eval_return"])
        seeds.append(job.settings.seed)
        last = k == runs - 1
        tune.report(
            {
                "score": float(np.mean(scores)),
                "timesteps": runs * budget + 1 if last else (k + 1) * budget,
                "trial_wall_s": time.perf_counter() - started,
                "runs_scored": len(scores),
                "run_seeds": list(seeds),
                **clock.so_far(),
                "setup_s": setup_s,
                "xla_flags": os.environ.get("XLA_FLAGS", ""),
            }
        )


def study_bc_runs(config: ExperimentConfig, out_dir: RunDir, demonstrations) -> list[TrainingRun]:
    """The BC policies the trials of a study start from (run k of a trial from BC run k, and of
    a re-trained best trial too), trained once into out_dir/bc/run-<k>/ for all trials (each
    trial pulls them)."""
    count = max(config.tune.runs_per_trial, config.tune.select_runs + 1 if config.tune.select_top else 0)
    runs = [out_dir.run(registry.BC, k) for k in range(count)]
    for k, run in enumerate(runs):
        if run.finished():
            continue
        print(f"training the BC policy trials start from, once -> {run.directory}", file=sys.stderr, flush=True)
        job = job_from_config(config, run.pull(), config.train_for(registry.BC), run=k, demonstrations=demonstrations)
        registry.get(registry.BC).train(replace(job, checkpoint_published=run.checkpoint_published))
        run.push_finished()
    return runs


def _selection_run(
    target: str, config: ExperimentConfig, run: TrainingRun, params: dict, k: int, demonstrations, bc_run
) -> tuple[float, float]:
    """Run k of a best trial's settings trained again (or read, when it finished before): its
    kept model's return on the tuning seeds, and its training's seconds."""
    if not run.finished():
        spec = registry.get(target)
        job = trial_job(
            config,
            run.pull(),
            trial_settings(config, target, params),
            k,
            demonstrations=demonstrations,
            bc_policy=bc_run.pull() if bc_run is not None else None,
        )
        spec.trainer(spec.backend_for(job.settings.backend))(job)
        run.push_finished()
    metrics = run.metrics()
    return float(metrics["kept_eval_return"]), selection_seconds(metrics)


def selection_seconds(metrics: dict | None) -> float:
    """A re-training run's seconds (its metrics.json's wall_s; NaN where it has none)."""
    return float(metrics["wall_s"]) if metrics and metrics.get("wall_s") is not None else math.nan


def select_best(
    target: str, config: ExperimentConfig, place: RunDir, rows: list[dict], demonstrations, bc_runs
) -> list[dict]:
    """Train the best tune.select_top trials that ran the whole budget again, select_runs new
    seeds each (runs 1.. of the study's seed), as Ray tasks at most tune.concurrency at once;
    runs finished before are read, not trained. Rows (trial_id, run, seed, score, wall_s) of
    selection.parquet, the trials' own runs (run 0, whose seconds are in trials.parquet: NaN
    here) among them."""
    import ray
    from tqdm import tqdm

    whole = [r for r in rows if r["status"] == "finished" and not math.isnan(r["score"])]
    best = sorted(whole, key=lambda r: -r["score"])[: config.tune.select_top]
    plan = [(row, k) for row in best for k in range(1, config.tune.select_runs + 1)]
    task = ray.remote(num_cpus=1, max_retries=1)(_selection_run)
    shared = ray.put(demonstrations)
    pending, scores = {}, {}
    with tqdm(total=len(plan), desc=f"re-training the best {len(best)} {target} trials", unit="run") as bar:
        while plan or pending:
            while plan and len(pending) < config.tune.concurrency:
                row, k = plan.pop(0)
                run = place.child(SELECTION_DIR, row["trial_id"]).run(target, k)
                bc_run = bc_runs[k] if bc_runs else None
                ref = task.remote(target, config, run, row["params"], k, shared, bc_run)
                pending[ref] = (row["trial_id"], k)
            done, _ = ray.wait(list(pending), num_returns=1)
            scores[pending.pop(done[0])] = ray.get(done[0])
            bar.update(1)
    seed = config.train.seed
    return [
        {"trial_id": row["trial_id"], "run": 0, "seed": run_seed(seed, 0), "score": row["score"], "wall_s": math.nan}
        for row in best
    ] + [
        {"trial_id": trial, "run": k, "seed": run_seed(seed, k), "score": score, "wall_s": wall_s}
        for (trial, k), (score, wall_s) in sorted(scores.items())
    ]


def selection_outcome(rows: list[dict], selection: list[dict]) -> dict:
    """The re-trained trial with the best mean over its new runs (run 0, the trial itself, not
    counted), and how much the best single trial was flattered: its score minus its new runs'
    mean."""
    new = [r for r in selection if r["run"] > 0]
    means = {t: float(np.mean([r["score"] for r in new if r["trial_id"] == t])) for t in {r["trial_id"] for r in new}}
    chosen = max(means, key=lambda t: (means[t], t))
    single = max((r for r in selection if r["run"] == 0), key=lambda r: r["score"])
    return {
        "trial_id": chosen,
        "mean": means[chosen],
        "runs": sum(r["trial_id"] == chosen for r in new),
        "candidates": len(means),
        "best_single_trial": single["trial_id"],
        "best_single_score": single["score"],
        "best_single_retrained_mean": means[single["trial_id"]],
        "flattering": single["score"] - means[single["trial_id"]],
    }


def run_tuning_study(
    target: str,
    config: ExperimentConfig,
    out_dir: str | Path,
    *,
    trials: int | None = None,
    concurrency: int | None = None,
    resume: bool = False,
    address: str | None = None,
    demonstrations=None,
) -> dict:
    """Run (or resume) a study; write trials.parquet, best.yaml, figures and summary.json.
    UserError for an --out URI that carries credentials (they would be stored on the bucket)."""
    place = RunDir.at(out_dir)
    if has_credentials(place.text):
        # Ray Tune pickles the filesystem it is given into the study's state, credentials and all.
        raise UserError(
            f"--out {place.shown!r}: Ray Tune would store the credentials of this URI in the study on the bucket; "
            f"{CREDENTIALS_HINT}"
        )
    with hold_lease(place, command=f"evodemo tune {target}"):
        return _study_into(
            target,
            config,
            place,
            trials=trials,
            concurrency=concurrency,
            resume=resume,
            address=address,
            demonstrations=demonstrations,
        )


def _study_into(
    target: str,
    config: ExperimentConfig,
    place: RunDir,
    *,
    trials: int | None,
    concurrency: int | None,
    resume: bool,
    address: str | None,
    demonstrations,
) -> dict:
    """run_tuning_study() into `place`, whose lease the caller holds. Ray Tune keeps the study
    in place/ray_tune/ (on object storage each trial's files are synced there); the study's
    outputs are written in this node's copy of `place`, then pushed."""
    from ray import tune

    from orchestrator.ray_session import ray_session

    parameters = parse_space(target, config.tune.space)
    check_space_limits(target, config, parameters, "tune.space")
    out_dir = place.here
    out_dir.mkdir(parents=True, exist_ok=True)
    storage = place.child(TUNING_STORAGE_DIR)
    study = storage.child(TUNING_STUDY_NAME)
    study_location, filesystem = study.tune_location()
    # The BC start does not depend on the target's parameters: trained once for all trials and re-trainings.
    starts_from_bc = target != "ga" and registry.get(target).starts_from_bc
    bc_runs = study_bc_runs(config, place, demonstrations) if starts_from_bc else None
    trainable, scheduler = _trainable(target, config, demonstrations, bc_runs)
    if resume:  # before Ray starts: a study that cannot be restored is said in one line
        _check_state_complete(study)
    with ray_session(address, None, env_vars=_workers_environment(target, config)):
        if resume:
            if not tune.Tuner.can_restore(study_location, **filesystem):
                raise UserError(f"--resume: no study to resume in {study}; start one without --resume")
            tuner = tune.Tuner.restore(
                study_location, trainable=trainable, resume_unfinished=True, resume_errored=True, **filesystem
            )
        else:
            if study.exists():
                raise UserError(f"{study} holds a study already; pass --resume to continue it, or another --out")
            tuner = _new_tuner(trainable, scheduler, parameters, storage, config, trials, concurrency)
        fitting = time.perf_counter()
        results = tuner.fit()
        fit_wall_s = time.perf_counter() - fitting
        _refuse_interrupted(results, trials or config.tune.trials, study)
        rows = trial_rows(target, config, results, parameters)
        names = [p.name for p in parameters]
        selection = None
        if target != "ga" and config.tune.select_top:
            selection = select_best(target, config, place, _with_params(rows, names), demonstrations, bc_runs)
    cost = _fit_cost(rows, fit_wall_s, concurrency or config.tune.concurrency, resume)
    summary = write_outputs(target, config, out_dir, results, rows, names, selection, cost)
    place.push(skip=(TUNING_STORAGE_DIR, registry.BC))
    return summary


def _refuse_interrupted(results, expected: int, study: RunDir) -> None:
    """KeyboardInterrupt when Ray Tune returned from a study it did not finish: on Ctrl-C it
    saves the study's state and returns the trials so far as if done. Nothing is selected or
    written from a part of a study; --resume continues it."""
    ended = results.num_terminated + results.num_errors
    if len(results) >= expected and ended >= len(results):
        return
    raise KeyboardInterrupt(
        f"interrupted: {ended} of {expected} trials ended, nothing selected or written; "
        f"the study's state is saved in {study}: rerun the same command with --resume to continue it"
    )


def _workers_environment(target: str, config: ExperimentConfig) -> dict[str, str] | None:
    """The environment the workers of a learner study start with: that of its train.numerics
    when portable (Ray Tune gives a trial's actor no runtime_env of its own, and the trial's
    process has loaded torch before the trainable runs, so it is the study's job's, which the
    trials and the re-training of the best inherit); None, as always, for native ones and the GA."""
    if target == "ga" or config.train.numerics == numerics.NATIVE:
        return None
    return numerics.environment(config.train.numerics)


def _trainable(target: str, config: ExperimentConfig, demonstrations, bc_runs):
    """The trainable of a study's trials (with one CPU each, run k of a trial starting from
    `bc_runs[k]` when the target starts from BC) and its scheduler (ASHA for a learner, None
    for the GA)."""
    from ray import tune
    from ray.tune.schedulers import ASHAScheduler

    if target == "ga":
        return tune.with_resources(tune.with_parameters(_ga_trial, config=config), {"cpu": 1}), None
    trainable = tune.with_parameters(
        _learner_trial,
        target=target,
        config=config,
        parameters=parse_space(target, config.tune.space),
        demonstrations=demonstrations,
        bc_runs=bc_runs,
    )
    scheduler = ASHAScheduler(
        time_attr="timesteps",
        max_t=config.tune.runs_per_trial * config.tune.timesteps + 1,
        grace_period=config.tune.grace_period,
        reduction_factor=config.tune.reduction_factor,
    )
    return tune.with_resources(trainable, {"cpu": 1}), scheduler


def _new_tuner(trainable, scheduler, parameters, storage: RunDir, config: ExperimentConfig, trials, concurrency):
    """A new study of `parameters` kept in `storage`: TPE (Optuna) with at most `concurrency`
    trials at once (default tune.concurrency), `trials` trials (default tune.trials). With
    tune.reuse_workers a trial runs in the worker process of one before it where Ray Tune can
    reuse it: its imports are done and the compiled programs of the same shapes are in memory."""
    from ray import tune

    return tune.Tuner(
        trainable,
        param_space={p.name: p.to_tune() for p in parameters},
        tune_config=tune.TuneConfig(
            search_alg=study_searcher(config, concurrency),
            scheduler=scheduler,
            num_samples=trials or config.tune.trials,
            metric="score",
            mode="max",
            reuse_actors=config.tune.reuse_workers,
        ),
        run_config=tune.RunConfig(name=TUNING_STUDY_NAME, verbose=1, **storage.tune_run_options()),
    )


def study_searcher(config: ExperimentConfig, concurrency: int | None = None):
    """Optuna's TPE seeded with tune.seed, asked for `concurrency` trials (default
    tune.concurrency) at a time: the next batch is asked only when every trial of the one
    before has finished, so what TPE suggests depends on the seed and the scores, not on which
    trial finished first (the first GA study and its rerun had found other settings). A GA
    study is then determined by its config; a learner study's ASHA still stops trials in the
    order they reach a rung."""
    from ray.tune.search import ConcurrencyLimiter
    from ray.tune.search.optuna import OptunaSearch

    return ConcurrencyLimiter(
        OptunaSearch(metric="score", mode="max", seed=config.tune.seed),
        max_concurrent=concurrency or config.tune.concurrency,
        batch=True,
    )


def _check_state_complete(study: RunDir) -> None:
    """UserError when the newest of Ray Tune's experiment_state-*.json files of a study is not
    whole JSON: Ray writes it in place, so a study killed during that write cannot be restored."""
    names = [name for name in study.files() if "/" not in name]
    states = sorted(name for name in names if name.startswith("experiment_state-") and name.endswith(".json"))
    if not states:
        return
    try:
        if isinstance(json.loads(study.read_bytes(states[-1]) or b"null"), dict):
            return
    except ValueError:
        pass
    raise UserError(
        f"--resume: {study.child(states[-1])} is incomplete (the study was stopped while Ray wrote it), so the study "
        "cannot be restored; start it again with another --out, or remove that directory first"
    )


def trial_rows(target: str, config: ExperimentConfig, results, parameters: list[Parameter]) -> list[dict]:
    """One row a trial, in the order they finished: its settings (param_<name>), score, budget
    reached, status, timings (Ray's wall seconds; the trainer's and the setup before it, for a
    learner), runs and their seeds."""
    rows = []
    for result in results:
        metrics = result.metrics or {}
        values = decode(parameters, result.config or {})
        rows.append(
            {
                "trial_id": metrics.get("trial_id", str(result.path).rsplit("/", 1)[-1]),
                **{f"param_{p.name}": values.get(p.name) for p in parameters},
                "score": float(metrics["score"]) if "score" in metrics else math.nan,
                "timesteps": int(metrics.get("timesteps", 0)),
                "status": "error"
                if result.error
                else ("stopped early" if _stopped_early(result, config, target) else "finished"),
                "wall_s": float(metrics.get("time_total_s", math.nan)),
                "train_s": float(metrics.get("train_s", math.nan)),
                "compile_s": float(metrics.get("compile_s", math.nan)),
                "setup_s": float(metrics.get("setup_s", math.nan)),
                "finished_at": float(metrics.get("timestamp", math.nan)),
                "runs_scored": int(metrics.get("runs_scored", 1 if "score" in metrics else 0)),
                "run_seeds": [int(x) for x in metrics.get("run_seeds", [])],
            }
        )
    rows.sort(key=lambda r: (math.isnan(r["finished_at"]), r["finished_at"]))
    return rows


def _with_params(rows: list[dict], names: list[str]) -> list[dict]:
    return [{**row, "params": {n: row[f"param_{n}"] for n in names}} for row in rows]


def write_outputs(
    target: str,
    config: ExperimentConfig,
    out_dir: Path,
    results,
    rows: list[dict],
    names: list[str],
    selection=None,
    cost: dict | None = None,
) -> dict:
    """trials.parquet, best.yaml, the figures and summary.json of a finished study (and
    selection.parquet when its best trials were trained again: the best mean of those decides)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    pq.write_table(pa.Table.from_pylist(rows), out_dir / TRIALS_FILE)
    scored = [r for r in rows if not math.isnan(r["score"]) and r["status"] != "error"]
    if not scored:
        raise UserError(f"no trial of the {target} study produced a score; see {out_dir / TUNING_STORAGE_DIR}")
    best = max(scored, key=lambda r: r["score"])
    chosen = selection_outcome(rows, selection) if selection else None
    if chosen is not None:
        pq.write_table(pa.Table.from_pylist(selection), out_dir / SELECTION_FILE)
        best = next(r for r in rows if r["trial_id"] == chosen["trial_id"])
    values = {n: best[f"param_{n}"] for n in names}
    if target == "ga":
        tuned = ga_config_within_budget(config.ga, values, config.tune.evaluations_per_seed)
        values = {**values, "generations": tuned.generations}
    if chosen is not None:
        how = f"trial {best['trial_id']}: mean {chosen['mean']:.4f} of {chosen['runs']} new training runs"
    else:
        averaged = f", the mean of {best['runs_scored']} training runs" if target != "ga" else ""
        how = f"score {best['score']:.4f}{averaged}"
    (out_dir / BEST_SETTINGS_FILE).write_text(
        f"# Best {target} settings of this study ({how}).\n"
        + yaml.safe_dump(_fragment(target, values), sort_keys=False)
    )
    _study_figures(target, out_dir, rows, names)
    summary = {
        "target": target,
        "trials": len(rows),
        "best_score": best["score"],
        "best": values,
        "statuses": {s: sum(r["status"] == s for r in rows) for s in {r["status"] for r in rows}},
        "parameter_importance": parameter_importance(rows, names),
        **_costs(rows),
        **(cost or {}),
    }
    if chosen is not None:
        summary["selection"] = chosen
    if target == "ga":
        summary["rule_based_score"] = next(
            (float(r.metrics["rule_based_score"]) for r in results if r.metrics and "rule_based_score" in r.metrics),
            None,
        )
    (out_dir / SUMMARY_FILE).write_text(json.dumps(summary, indent=2) + "\n")
    return summary


def _fit_cost(rows: list[dict], fit_wall_s: float, concurrency: int, resumed: bool) -> dict:
    """The study's wall seconds, and the share of its worker-seconds (concurrency x wall) that
    was not training, Ray's actor starts and the compilations included; for a study resumed,
    only its last leg's wall is known, so no share is given."""
    learning = float(np.nansum([learning_seconds(r) for r in rows]))
    share = None if resumed or not learning else 1 - learning / (concurrency * fit_wall_s)
    return {"fit_wall_s": fit_wall_s, "concurrency": concurrency, "fit_overhead_share": share}


def _costs(rows: list[dict]) -> dict:
    """What the trials cost: Ray's seconds of them all (a trial stopped early among them), the
    trainers' seconds of those that report them (every trial does since a stopped one says its
    timings too; one recorded before did not), and the share of such a trial that was not
    training (its model built, its programs compiled), median and largest (`timed_trials`, as
    the pages read them)."""
    costs = {"trials_wall_s": float(np.nansum([r["wall_s"] for r in rows]))}
    timed, overheads = timed_trials(rows)
    if not timed:
        return costs
    return {
        **costs,
        "trials_train_s": float(sum(r["train_s"] for r in timed)),
        "overhead_share_max": float(max(overheads)) if overheads else math.nan,
        "overhead_share_median": float(np.median(overheads)) if overheads else math.nan,
    }


def _study_figures(target: str, out_dir: Path, rows: list[dict], names: list[str]) -> None:
    figures.save_figure(
        figures.optimisation_history_figure([r["score"] for r in rows], f"{target} study"),
        out_dir / "optimisation_history",
    )
    importances = parameter_importance(rows, names)
    if importances:
        figures.save_figure(
            figures.parameter_importance_figure(importances, f"{target} study"), out_dir / "parameter_importance"
        )


def _stopped_early(result, config: ExperimentConfig, target: str) -> bool:
    if target == "ga" or not result.metrics:
        return False
    return int(result.metrics.get("timesteps", 0)) <= config.tune.runs_per_trial * config.tune.timesteps


def parameter_importance(rows: list[dict], names: list[str]) -> dict[str, float]:
    """fANOVA-style importances from Optuna over the finished trials (empty when too few)."""
    import optuna

    scored = [r for r in rows if not math.isnan(r["score"])]
    if len(scored) < 3 or len(names) < 2:
        return {}
    study = optuna.create_study(direction="maximize")
    for row in scored:
        # A network width (a list) is one of a few choices, as a category.
        params = {n: _category(row[f"param_{n}"]) for n in names}
        distributions = {}
        for n, v in params.items():
            values = [_category(r[f"param_{n}"]) for r in scored]
            if isinstance(v, (bool, str)):
                distributions[n] = optuna.distributions.CategoricalDistribution(sorted(set(values), key=str))
            else:
                low, high = min(values), max(values)
                if low == high:
                    high = low + 1
                distributions[n] = optuna.distributions.FloatDistribution(float(low), float(high))
                params[n] = float(v)
        study.add_trial(optuna.trial.create_trial(params=params, distributions=distributions, value=row["score"]))
    try:
        evaluator = optuna.importance.FanovaImportanceEvaluator(seed=0)
        return {k: float(v) for k, v in optuna.importance.get_param_importances(study, evaluator=evaluator).items()}
    except (RuntimeError, ValueError):
        return {}


def tuned_learner_settings(studies: dict[str, str | Path]) -> tuple[dict, list[str]]:
    """learner_settings of a study whose learners train with what tuning studies chose: each
    learner -> the settings of its study's best.yaml ({learner: {section: values}}), and a line
    per study saying where the settings came from. UserError naming the study that has not
    finished, or that tuned another learner."""
    settings, origins = {}, []
    for learner, place in studies.items():
        study = RunDir.named(place)
        summary_text, best_text = study.read_text(SUMMARY_FILE), study.read_text(BEST_SETTINGS_FILE)
        if summary_text is None or best_text is None:
            raise UserError(f"{study}: no {SUMMARY_FILE} and {BEST_SETTINGS_FILE}; the study has not finished")
        summary = json.loads(summary_text)
        if summary.get("target") != learner:
            raise UserError(f"{study}: a study of {summary.get('target')!r}, not of {learner!r}")
        section = _section(learner)
        fragment = yaml.safe_load(best_text)
        settings[learner] = {section[-1]: fragment[section[0]][section[1]]}
        chosen = summary.get("selection")
        how = (
            f"trial {chosen['trial_id']}, mean {chosen['mean']:.2f} over {chosen['runs']} new runs"
            if chosen
            else f"best trial, score {summary['best_score']:.2f}"
        )
        origins.append(f"{learner}: {place} ({summary['trials']} trials; {how})")
    return settings, origins


def _category(value):
    return str(value) if isinstance(value, (list, tuple, dict)) else value


def compare_ga_on_held_out(config: ExperimentConfig, tuned: dict, seeds, out_dir: str | Path | None = None) -> dict:
    """Tuned GA against the paper's GA at the same evaluation budget on held-out seeds, written to
    OUT_DIR/held_out.json when out_dir is given.

    The claim "tuned GA > paper GA" is tested as the report tests its claims
    (run_statistics.compare_runs_paired at the benchmark's bootstrap settings): each GA is one run,
    so the interval and the p-value come from a bootstrap over the paired seeds, and the verdict
    is one of run_statistics.VERDICTS. Returns seeds, budget, tuned_mean, paper_mean and the
    comparison's fields."""

    budget = config.tune.evaluations_per_seed
    tuned_config = ga_config_within_budget(config.ga, tuned, budget)
    paper_config = ga_config_within_budget(GAConfig(), {}, budget)
    tuned_returns = [
        run_ga(int(s), tuned_config, horizon=config.horizon, params=config.plant).best_return for s in seeds
    ]
    paper_returns = [
        run_ga(int(s), paper_config, horizon=config.horizon, params=config.plant).best_return for s in seeds
    ]
    comparison = compare_runs_paired(
        "tuned GA > paper GA",
        "tuned",
        "paper",
        tuned_returns,
        paper_returns,
        samples=config.benchmark.bootstrap_samples,
        confidence=config.benchmark.confidence,
    )
    outcome = {
        "seeds": len(seeds),
        "budget": budget,
        "tuned_mean": float(np.mean(tuned_returns)),
        "paper_mean": float(np.mean(paper_returns)),
        **dataclasses.asdict(comparison),
    }
    if out_dir is not None:
        place = RunDir.at(out_dir)
        with hold_lease(place, command="evodemo tune ga"):
            place.write_text(HELD_OUT_FILE, json.dumps(outcome, indent=2) + "\n")
    return outcome
