"""Training jobs: every (learner, run) as a Ray task (run k of ppobc after run k of bc),
reading the demonstration store, with a live progress display and one run directory per
(learner, run)."""

from __future__ import annotations

import shlex
import sys
import time
import traceback
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path

from tqdm import tqdm

from envs import numerics
from envs.settings import SettingError
from orchestrator.config import ExperimentConfig, to_plain
from orchestrator.errors import UserError
from orchestrator.ray_session import node_id
from orchestrator.run_dir import RunDir, TrainingRun
from orchestrator.run_lease import hold_lease
from orchestrator.store import DemoStore, StoreError
from orchestrator.store.files import CREDENTIALS_HINT, has_credentials, printable
from workloads.learners import registry
from workloads.learners.shared.train_settings import MAX_RUNS, deciding_settings, run_seed
from workloads.learners.shared.training_job import TrainingJob
from workloads.progress import LOG_INTERVAL_S, on_terminal
from workloads.run_layout import run_key


@dataclass
class TrainingOutcome:
    """Per (learner, run), keyed 'learner/run-k': its metrics, 'skipped' when already trained
    with the same settings, or its error."""

    metrics: dict[str, dict] = field(default_factory=dict)
    skipped: list[str] = field(default_factory=list)
    failed: dict[str, str] = field(default_factory=dict)
    wall_s: float = 0.0


def parse_algos(text: str) -> list[str]:
    """Learner names of an --algo value ('all': the paper's five), in training order."""
    known = registry.names()
    names = registry.paper_learners() if text == "all" else [a.strip() for a in text.split(",") if a.strip()]
    unknown = [a for a in names if a not in known]
    if unknown or not names:
        raise UserError(
            f"--algo: unknown learner {unknown[0] if unknown else text!r}; choose from {', '.join(known)} or all"
        )
    return registry.training_order(names)


def load_demonstrations(config: ExperimentConfig, location: str):
    """The accepted demonstrations of the config's demo seeds and settings, and their fingerprint."""
    shown = printable(location)
    how = f"evodemo demos generate --config <your config> --store {shlex.quote(shown)}"
    if has_credentials(location):
        how += f" ({CREDENTIALS_HINT})"
    try:
        store = DemoStore(location)
    except StoreError:
        raise UserError(f"no demonstration store at {shown!r}; generate demonstrations first: {how}") from None
    settings_id = config.demo_settings_id()
    selection = {"seeds": config.demo_seeds, "min_margin": config.demos.min_margin, "settings_id": settings_id}
    try:
        demonstrations = store.demonstrations(**selection)
    except StoreError:
        stored = set(store.episodes(columns=["settings_id"])["settings_id"].to_pylist())
        detail = f"it holds demonstrations of other settings ({', '.join(sorted(stored))})" if stored else "it is empty"
        raise UserError(
            f"the store {shown!r} has no accepted demonstrations for this config's demo seeds and GA settings "
            f"(settings id {settings_id}); {detail}. Generate them first: {how}"
        ) from None
    fingerprint = store.fingerprint(**selection) | {"settings_id": settings_id}
    return demonstrations, fingerprint


def check_trainable(
    config: ExperimentConfig, learners, timesteps: int | None = None, transitions: int | None = None
) -> None:
    """UserError naming the fields and the numbers when one of `learners` cannot train with the
    config's settings on its budget (`timesteps` overriding train.timesteps), or, for those that
    read them, on `transitions` demonstration transitions when given: said before a run
    directory is written, instead of by a library once the runs have started."""
    for name in learners:
        spec = registry.get(name)
        try:
            spec.check_trainable(config.train_for(name), timesteps, transitions if spec.reads_demonstrations else None)
        except SettingError as error:
            overridden = timesteps is not None and "timesteps" not in spec.ignores_shared
            override = f", budget --timesteps {timesteps}" if overridden else ""
            raise UserError(f"{error.field}: {error.reason} (learner {name}{override})") from None


def _job_config(config: ExperimentConfig, timesteps: int | None, learner: str, run: int = 0) -> dict:
    """What decides a learner's training run: one trained with the same is not trained again,
    and settings it does not read (another learner's, demonstrations it never sees) do not count."""
    # The train settings as deciding_settings says (BC's section too for a learner that
    # starts from BC: a new BC is a new start).
    spec = registry.get(learner)
    plain = config.to_dict()
    decided = {
        "train": to_plain(config.train_for(learner)),
        "train_seeds": plain["train_seeds"],
        "eval_seeds": plain["eval_seeds"],
        "plant": plain["plant"],
        "timesteps_override": timesteps,
        "run": run,
        "run_seed": run_seed(config.train.seed, run),
    }
    if spec.depends_on_demonstrations:
        decided |= {"demo_seeds": plain["demo_seeds"], "demo_settings_id": config.demo_settings_id()}
    return _deciding(decided, learner)


def _deciding(record: dict, learner: str) -> dict:
    """A record of what decided a run of `learner` without what does not (deciding_settings;
    a --timesteps override when it ignores timesteps): how a new record is written and how an
    older one, which may hold them, is read."""
    record = {**record, "train": deciding_settings(record["train"], learner)}
    if "timesteps" in registry.get(learner).ignores_shared and "timesteps_override" in record:
        record["timesteps_override"] = None
    return record


def job_from_config(config: ExperimentConfig, run_dir: Path, settings=None, run: int = 0, **fields) -> TrainingJob:
    """Run `run` of a learner's job on the config's train and eval seeds and plant, with the
    config's train settings (or `settings`) seeded for that run; `fields` are the job's other
    fields (demonstrations, bc_policy...)."""
    settings = settings or config.train
    return TrainingJob(
        run_dir=run_dir,
        settings=replace(settings, seed=run_seed(settings.seed, run)),
        train_seeds=config.train_seeds,
        eval_seeds=config.eval_seeds,
        plant=config.plant,
        run=run,
        **fields,
    )


def _already_trained(run: TrainingRun, job_config: dict, learner: str) -> bool:
    """A finished run trained with `job_config` (its record read as _deciding reads it, so
    one of older code that kept settings the learner ignores matches too)."""
    stored = run.decided_by()
    if stored is None:
        return False
    if isinstance(stored, dict) and isinstance(stored.get("train"), dict):
        stored = _deciding(stored, learner)
    return stored == job_config


def run_learner(
    name: str, job: TrainingJob, job_config: dict, run: TrainingRun, bc_run: TrainingRun | None = None
) -> dict:
    """Train one learner into `run` and write what decided it; the unit a Ray task runs. The
    job trains in this node's copy of the run (on object storage: pulled with its last
    checkpoint, and with the BC run `bc_run` it starts from; each checkpoint uploaded as it is
    made, the finished run pushed back)."""
    spec = registry.get(name)
    backend = spec.backend_for(job.settings.backend)
    # Before the trainer's module loads JAX or torch: they read their numerics when they start.
    numerics.enter(job.settings.numerics)
    job = replace(
        job,
        run_dir=run.pull(),
        bc_policy=bc_run.pull_artifacts() if bc_run is not None else job.bc_policy,
        checkpoint_published=run.checkpoint_published,
        # Which node trained it: on a cluster, runs of one learner spread over the nodes.
        noted={**job.noted, "node_id": node_id()},
    )
    run.record_start(job_config, job.demo_fingerprint)
    metrics = spec.trainer(backend)(job)
    run.push_finished()
    return metrics


class _ProgressBoard:
    """Latest progress of each (learner, run), reported by the training tasks."""

    def __init__(self) -> None:
        self.latest: dict[str, dict] = {}

    def report(self, update: dict) -> None:
        self.latest[update["key"]] = {**self.latest.get(update["key"], {}), **update}

    def snapshot(self) -> dict[str, dict]:
        return dict(self.latest)


class _ShownBoard(_ProgressBoard):
    """A board in this process that redraws the display on every update (runs without Ray)."""

    def __init__(self, display) -> None:
        super().__init__()
        self.display = display

    def report(self, update: dict) -> None:
        super().report(update)
        self.display.update(self.snapshot())


class _RunProgress:
    """A job's progress hook: its updates, tagged with the (learner, run) key, to a board (a
    Ray actor handle, or any object with a report method in this process)."""

    def __init__(self, key: str, board) -> None:
        self.key, self.board = key, board

    def __call__(self, update: dict) -> None:
        report = self.board.report
        (report.remote if hasattr(report, "remote") else report)({**update, "key": self.key})


def _in_flight(display, snapshot: dict[str, dict]):
    """(key, state) of each run of `snapshot` that `display` shows and has not finished; a run
    that reports done is finished on the display first (its own line or its bar's end)."""
    for key, state in snapshot.items():
        if key not in display.budgets or key in display.done:
            continue
        if state.get("done"):
            display.finish(key)
            continue
        yield key, state


class _Display:
    """A bar counting finished runs, and one bar per (learner, run) in flight, in its budget's
    unit, with the latest eval return; a run's bar goes when the run is done."""

    def __init__(self, budgets: dict[str, int], units: dict[str, str], enabled: bool) -> None:
        self.budgets, self.units, self.enabled = budgets, units, enabled
        self.finished = tqdm(
            total=len(budgets), desc="runs done", unit="run", position=0, disable=not enabled, file=sys.stderr
        )
        self.bars: dict[str, tqdm] = {}
        self.free_positions: list[int] = []
        self.done: set[str] = set()

    def _bar(self, key: str, steps: int) -> tqdm:
        # A run first seen part-way (its first report, or resumed from a checkpoint) starts its
        # bar there, so that the rate counts the steps made since, not steps / ~0 s.
        if key not in self.bars:
            position = self.free_positions.pop(0) if self.free_positions else len(self.bars) + 1
            self.bars[key] = tqdm(
                total=self.budgets[key],
                initial=min(self.budgets[key], steps),
                desc=f"{key:>14}",
                unit=self.units[key],
                position=position,
                leave=False,
                disable=not self.enabled,
                file=sys.stderr,
            )
        return self.bars[key]

    def update(self, snapshot: dict[str, dict]) -> None:
        for key, state in _in_flight(self, snapshot):
            steps = int(state.get("timesteps", 0))
            bar = self._bar(key, steps)
            bar.n = min(bar.total, steps)
            if state.get("eval_return") is not None:
                bar.set_postfix(eval_return=f"{state['eval_return']:.2f}", refresh=False)
            bar.refresh()

    def finish(self, key: str) -> None:
        self.done.add(key)
        bar = self.bars.pop(key, None)
        if bar is not None:
            self.free_positions.append(bar.pos)
            bar.close()
        self.finished.update(1)

    def close(self) -> None:
        for bar in self.bars.values():
            bar.close()
        self.finished.close()


class _LogDisplay:
    """The training's progress as plain lines, for a log: one line per finished run, and at
    most one every `interval_s` seconds listing the runs in flight with their latest eval return."""

    def __init__(
        self,
        budgets: dict[str, int],
        units: dict[str, str],
        enabled: bool,
        stream=None,
        interval_s: float = LOG_INTERVAL_S,
        clock=time.monotonic,
    ) -> None:
        self.budgets, self.units, self.enabled = budgets, units, enabled
        self.stream = stream if stream is not None else sys.stderr
        self.interval_s, self.clock = interval_s, clock
        self.started = clock()
        self.last_written = self.started
        self.done: set[str] = set()
        self.latest: dict[str, dict] = {}

    def _write(self, line: str) -> None:
        if self.enabled:
            print(line, file=self.stream, flush=True)

    def update(self, snapshot: dict[str, dict]) -> None:
        for key, state in _in_flight(self, snapshot):
            self.latest[key] = state
        in_flight = [key for key in self.latest if key not in self.done]
        if in_flight and self.clock() - self.last_written >= self.interval_s:
            self.last_written = self.clock()
            self._write(
                f"training: {len(self.done)}/{len(self.budgets)} runs done; " + "; ".join(map(self._state, in_flight))
            )

    def _state(self, key: str) -> str:
        state = self.latest[key]
        text = f"{key} {int(state.get('timesteps', 0))}/{self.budgets[key]} {self.units[key]}s"
        return text if state.get("eval_return") is None else f"{text} (eval return {state['eval_return']:.2f})"

    def finish(self, key: str) -> None:
        self.done.add(key)
        self.latest.pop(key, None)
        elapsed = self.clock() - self.started
        self._write(f"training: {key} done ({len(self.done)}/{len(self.budgets)} runs, {elapsed:.0f} s)")

    def close(self) -> None:
        pass


def _display(budgets: dict[str, int], units: dict[str, str], enabled: bool) -> _Display | _LogDisplay:
    """Live bars on a terminal, plain lines in a log."""
    return (_Display if on_terminal(sys.stderr) else _LogDisplay)(budgets, units, enabled)


def train(
    config: ExperimentConfig,
    algos: list[str],
    out_dir: str | Path,
    store_location: str,
    *,
    timesteps: int | None = None,
    runs: int | None = None,
    runs_of: Mapping[str, int] | None = None,
    address: str | None = None,
    workers: int | None = None,
    use_ray: bool = True,
    progress: bool = True,
) -> TrainingOutcome:
    """Train `runs` (default train.runs; runs_of[learner] for a learner it names) independent
    runs of each of `algos` into out_dir/<learner>/run-<k>/; runs already trained with the same
    settings are skipped, so more runs later train only the new ones. Run k of a learner that
    starts from BC starts from BC run k (and BC gets the runs its dependants need)."""
    started = time.perf_counter()
    check_trainable(config, algos, timesteps)
    if not use_ray:
        _enter_numerics(config.train.numerics)
    out_dir = RunDir.at(out_dir)
    with hold_lease(out_dir, command="evodemo train"):
        return _train_into(
            config,
            algos,
            out_dir,
            store_location,
            started,
            timesteps=timesteps,
            runs=runs,
            runs_of=runs_of,
            address=address,
            workers=workers,
            use_ray=use_ray,
            progress=progress,
        )


def _enter_numerics(setting: str) -> None:
    """This process trains under `setting` (the serial path); UserError naming train.numerics
    when JAX or torch already loaded here under other numerics."""
    try:
        numerics.enter(setting)
    except numerics.NumericsError as error:
        raise UserError(f"train.numerics: {error}") from None


def _train_into(
    config: ExperimentConfig,
    algos: list[str],
    out_dir: RunDir,
    store_location: str,
    started: float,
    *,
    timesteps: int | None,
    runs: int | None,
    runs_of: Mapping[str, int] | None,
    address: str | None,
    workers: int | None,
    use_ray: bool,
    progress: bool,
) -> TrainingOutcome:
    """train() into the models directory `out_dir`, whose lease the caller holds."""
    if timesteps is not None:
        try:  # the override meets the limits of train.timesteps (and of the evaluations it implies)
            replace(config.train, timesteps=timesteps)
        except SettingError as error:
            raise UserError(f"--timesteps: {error}") from None
    pairs = _runs_to_have(config, algos, out_dir, runs, runs_of)
    report = TrainingOutcome()
    job_configs = {(name, k): _job_config(config, timesteps, name, k) for name, k in pairs}
    todo = []
    for name, k in pairs:
        if _already_trained(out_dir.run(name, k), job_configs[(name, k)], name):
            report.skipped.append(run_key(name, k))
        else:
            todo.append((name, k))
    todo = _with_restored_bc(todo, out_dir)
    report.skipped = [key for key in report.skipped if key not in {run_key(*pair) for pair in todo}]
    for name, k in todo:
        job_configs.setdefault((name, k), _job_config(config, timesteps, name, k))
    _forget_restored(todo, out_dir)
    if not todo:
        report.wall_s = time.perf_counter() - started
        return report
    demonstrations, fingerprint = (None, None)
    if any(registry.get(name).depends_on_demonstrations for name, _ in todo):
        demonstrations, fingerprint = load_demonstrations(config, store_location)
        check_trainable(config, sorted({name for name, _ in todo}), timesteps, len(demonstrations))

    def job_for(name: str, k: int, progress_hook) -> TrainingJob:
        spec = registry.get(name)
        # This node's copies; a task on another node trains in its own (run_learner).
        return job_from_config(
            config,
            out_dir.run(name, k).here,
            config.train_for(name),
            run=k,
            demonstrations=demonstrations if spec.reads_demonstrations else None,
            demo_fingerprint=fingerprint if spec.depends_on_demonstrations else None,
            bc_policy=out_dir.run(registry.BC, k).here if spec.starts_from_bc else None,
            progress=progress_hook,
            timesteps=timesteps,
        )

    def places(name: str, k: int) -> tuple[TrainingRun, TrainingRun | None]:
        """The run and the BC run it starts from."""
        return out_dir.run(name, k), out_dir.run(registry.BC, k) if registry.get(name).starts_from_bc else None

    keys = {pair: run_key(*pair) for pair in todo}
    display = _display(
        {keys[(n, k)]: registry.get(n).budget_of(config.train_for(n), timesteps) for n, k in todo},
        {keys[(n, k)]: registry.get(n).budget_unit for n, k in todo},
        progress,
    )
    try:
        if use_ray:
            _train_on_ray(todo, keys, job_for, places, job_configs, report, display, address, workers)
        else:
            _train_here(todo, keys, job_for, places, job_configs, report, display)
    finally:
        display.close()
    report.wall_s = time.perf_counter() - started
    return report


def _runs_to_have(
    config: ExperimentConfig, algos: list[str], out_dir: RunDir, runs: int | None, runs_of: Mapping[str, int] | None
) -> list[tuple[str, int]]:
    """(learner, run) of every run train() must have, in training order: `runs` (default
    train.runs; runs_of[learner] for a learner it names) of each of `algos`, and the BC runs
    that the learners starting from BC need (BC added when any of them is not trained yet)."""
    runs = config.train.runs if runs is None else runs
    if not 1 <= runs <= MAX_RUNS:
        raise UserError(f"--runs must be in 1..{MAX_RUNS}, got {runs}")
    counts = {name: (runs_of or {}).get(name, runs) for name in algos}
    from_bc = [counts[name] for name in algos if registry.get(name).starts_from_bc]
    bc_runs = max(from_bc, default=0)
    if registry.BC not in algos and any(not out_dir.run(registry.BC, k).finished() for k in range(bc_runs)):
        algos, counts = [registry.BC, *algos], {registry.BC: bc_runs, **counts}
    elif registry.BC in counts:
        counts[registry.BC] = max(counts[registry.BC], bc_runs)
    return [(name, k) for name in algos for k in range(counts[name])]


def _with_restored_bc(todo: list[tuple[str, int]], out_dir: RunDir) -> list[tuple[str, int]]:
    """`todo` with, first, BC run k wherever a run of it starts from BC run k and that run was
    restored from a results folder (its records without its weights: trained again, a minute;
    the same seed gives the same weights on the machine that trained it, on another they can
    differ in their last bits, and then the new BC run is a new run of the study)."""
    needed = sorted(
        {k for name, k in todo if registry.get(name).starts_from_bc and out_dir.run(registry.BC, k).restored()}
        - {k for name, k in todo if name == registry.BC}
    )
    return [(registry.BC, k) for k in needed] + todo


def _forget_restored(todo: list[tuple[str, int]], out_dir: RunDir) -> None:
    """Make each restored run of `todo` unfinished, so that it trains, and say so."""
    for name, k in todo:
        if out_dir.run(name, k).restored():
            out_dir.run(name, k).forget_restored()
            print(
                f"{run_key(name, k)} was restored without its weights and trains again (a run to train "
                "starts from it or its settings changed); if its weights differ from the published ones "
                "(another machine's floating point), it is benchmarked again and replaces them",
                file=sys.stderr,
            )


def _train_here(todo, keys, job_for, places, job_configs, report: TrainingOutcome, display) -> None:
    """The runs of `todo` one after another in this process (without Ray)."""
    board = _ShownBoard(display)
    for name, k in todo:
        key = keys[(name, k)]
        try:
            job = job_for(name, k, _RunProgress(key, board))
            report.metrics[key] = run_learner(name, job, job_configs[(name, k)], *places(name, k))
        except Exception as error:  # one run failing must not stop the others
            report.failed[key] = f"{type(error).__name__}: {error}"
            traceback.print_exc(file=sys.stderr)


def _train_on_ray(
    todo, keys, job_for, places, job_configs, report: TrainingOutcome, display: _Display | _LogDisplay, address, workers
) -> None:
    from orchestrator.ray_session import ray_session

    with ray_session(address, workers) as ray:
        from ray.exceptions import RayActorError
        from ray.util.scheduling_strategies import NodeAffinitySchedulingStrategy

        # The board lives on the driver's node: a node lost mid-training takes its runs (Ray
        # retries them elsewhere), never the progress display, and so never the training.
        here = NodeAffinitySchedulingStrategy(ray.get_runtime_context().get_node_id(), soft=False)
        board = ray.remote(num_cpus=0, scheduling_strategy=here)(_ProgressBoard).remote()

        lost: list[str] = []

        def show_progress() -> None:
            if lost:
                return
            try:
                display.update(ray.get(board.snapshot.remote(), timeout=30))
            except (RayActorError, ray.exceptions.GetTimeoutError) as error:  # the display only
                lost.append(type(error).__name__)
                print(f"progress display lost ({lost[0]}); the training goes on", file=sys.stderr)

        task = ray.remote(num_cpus=1, max_retries=1)(_run_after)
        refs = {}
        for name, k in todo:
            after = refs.get((registry.BC, k)) if registry.get(name).starts_from_bc else None
            job = job_for(name, k, _RunProgress(keys[(name, k)], board))
            on_workers = _in_numerics(task, job.settings.numerics)
            refs[(name, k)] = on_workers.remote(name, job, job_configs[(name, k)], after, *places(name, k))
        pending = {ref: keys[pair] for pair, ref in refs.items()}
        while pending:
            done, _ = ray.wait(list(pending), num_returns=1, timeout=1.0)
            show_progress()
            for ref in done:
                key = pending.pop(ref)
                try:
                    report.metrics[key] = ray.get(ref)
                except Exception as error:  # reported; the other runs finish
                    cause = getattr(error, "cause", None) or error
                    report.failed[key] = f"{type(cause).__name__}: {str(cause).splitlines()[-1] if str(cause) else ''}"
        show_progress()


def _in_numerics(task, setting: str):
    """`task` on workers that start under `setting`'s numerics: portable ones get the environment
    that pins the libraries before they load (Ray keeps them apart from other workers); native
    ones run where they always did."""
    if setting == numerics.NATIVE:
        return task
    return task.options(runtime_env={"env_vars": numerics.environment(setting)})


def _run_after(name: str, job: TrainingJob, job_config: dict, dependency, run: TrainingRun, bc_run=None) -> dict:
    """A (learner, run) task; `dependency` (bc's run for ppobc's) is resolved by Ray before it runs."""
    return run_learner(name, job, job_config, run, bc_run)
