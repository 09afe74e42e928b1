"""The benchmark: every agent, and every run of every learner, on the held-out seeds as Ray
tasks, rows streamed into a results store; the short-horizon study against the exhaustive
optimum; and the final test set, benchmarked only when asked for."""

from __future__ import annotations

import contextlib
import hashlib
import json
import sys
import time
from dataclasses import dataclass, field, replace
from datetime import UTC, datetime
from pathlib import Path
from typing import NamedTuple

import numpy as np
import pyarrow as pa

from envs import HORIZON
from envs.settings import SettingError
from orchestrator.config import MAX_BENCHMARK_CHUNK, ExperimentConfig, check_bootstrap_draws
from orchestrator.errors import UserError
from orchestrator.folder_judgement import JudgedModels, judge_models
from orchestrator.ray_session import FanOut, fan_out
from orchestrator.run_dir import RunDir
from orchestrator.run_lease import hold_lease
from orchestrator.seeds import bounded_seeds, format_seeds, parse_seeds
from orchestrator.store import ResultsStore
from orchestrator.store.files import printable
from workloads.artifacts import AgentLoadError, read_json, restored_record
from workloads.evaluation.benchmark import (
    BASELINES,
    PLANNED,
    AgentSpec,
    benchmark_rows,
    generator_seed,
)
from workloads.learners.shared.loading import load_agent
from workloads.progress import progress_bar
from workloads.run_layout import METRICS_FILE, run_key

RESULTS_SCHEMA = pa.schema(
    [
        ("study", pa.string()),
        ("agent", pa.string()),
        ("run", pa.int32()),
        ("seed", pa.int64()),
        ("return", pa.float64()),
        ("rewards", pa.list_(pa.float64())),
        ("actions", pa.list_(pa.int8())),
        ("horizon", pa.int32()),
        ("wall_s", pa.float64()),
        ("agent_fingerprint", pa.string()),
        ("created_at", pa.timestamp("ms", tz="UTC")),
    ]
)
BENCHMARK, SHORT_HORIZON, FINAL = "benchmark", "short_horizon", "final"
TRAINING_REFERENCE = "training_reference"
"""The results store's table of the rule-based agent on the eval seeds (at the horizon of the
evaluations during training): the return the report's learning curves are measured against."""
REFERENCE_SCHEMA = pa.schema(
    [
        ("agent", pa.string()),
        ("seed", pa.int64()),
        ("return", pa.float64()),
        ("horizon", pa.int32()),
        ("plant", pa.string()),
        ("created_at", pa.timestamp("ms", tz="UTC")),
    ]
)


@dataclass
class BenchmarkOutcome:
    out: str = ""
    rows_written: int = 0
    rows_skipped: int = 0
    failed: dict[str, str] = field(default_factory=dict)
    wall_s: float = 0.0


class Chunk(NamedTuple):
    """One task of the benchmark: an agent of a study on some seeds."""

    study: str
    spec: AgentSpec
    seeds: list[int]
    horizon: int
    source: RunDir | None = None
    """The learner's run directory, wherever it is (None for an agent without one)."""


PLANNED_CHUNK = 25
"""Seeds per task of an agent that plans seed by seed (the GA, the exhaustive search), when
benchmark.chunk_size leaves it to the benchmark: a GA seed costs about 30 ms."""


def chunk_size(spec: AgentSpec, requested: int) -> int:
    """Seeds per task of `spec`: `requested` (benchmark.chunk_size) unless it is 0; then
    PLANNED_CHUNK for the agents that plan, and for those that play in lockstep every seed in
    one task (a run's model is loaded once; Ray fans out over the runs)."""
    if requested:
        return requested
    return PLANNED_CHUNK if spec.name in PLANNED else MAX_BENCHMARK_CHUNK


def _task(chunk: Chunk, config: ExperimentConfig) -> pa.Table:
    """Rows of one agent on a chunk of seeds; a learner's run directory is brought to this
    node first (from object storage into its cache; files it holds unchanged are kept)."""
    study, spec, seeds, horizon, source = chunk
    if source is not None:
        spec = replace(spec, run_dir=str(source.pull()))
    rows = benchmark_rows(
        spec,
        seeds,
        horizon=horizon,
        ga=config.ga,
        ga_seed=config.benchmark.ga_seed,
        random_seed=config.benchmark.random_seed,
        params=config.plant,
    )
    now = datetime.now(UTC)
    return pa.Table.from_pylist([{**row, "study": study, "created_at": now} for row in rows], schema=RESULTS_SCHEMA)


def stored_keys(store: ResultsStore) -> set[tuple]:
    """(study, agent, run, seed, agent fingerprint) of every row the store holds: what the
    benchmark does not play again."""
    table = read_results(store)
    if table is None:
        return set()
    columns = [table[c].to_pylist() for c in ("study", "agent", "run", "seed", "agent_fingerprint")]
    return set(zip(*columns, strict=True))


def read_results(store: ResultsStore, filter=None) -> pa.Table | None:
    """Every stored result row; rows written before runs existed have a null run."""
    return store.read("results", filter, schema=RESULTS_SCHEMA)


def _refuse_overlapping_models(learners: list[AgentSpec], seeds: list[int], study: str) -> None:
    """UserError naming a model that trained or was selected on seeds it would be benchmarked on."""
    asked = set(seeds)
    for spec in learners:
        metrics_path = Path(spec.run_dir) / METRICS_FILE
        recorded = (read_json(metrics_path) or {}).get("seeds", {})
        for role, text in recorded.items():
            shared = asked & set(parse_seeds(text, f"{metrics_path}: seeds.{role}"))
            if shared:
                raise UserError(
                    f"{spec.run_dir} was {'trained' if role == 'train' else 'selected'} on {role} seeds "
                    f"{format_seeds(shared)}, which the {study} would test it on; give seeds it never saw"
                )


def _runs_to_load(learners: list[AgentSpec], config: ExperimentConfig, out_dir: RunDir, study: str, seeds) -> list:
    """The runs of `learners` with seeds of `study` to play into `out_dir` and weights to play
    them with (a restored run has none: said as it is skipped)."""
    done = stored_keys(ResultsStore(out_dir.text)) if out_dir.exists() else set()
    to_load = []
    for spec in learners:
        fingerprint = _fingerprint(spec, config)
        if all((study, spec.name, spec.run, s, fingerprint) in done for s in seeds):
            continue
        if restored_record(Path(spec.run_dir)) is None:
            to_load.append(spec)
    return to_load


def _load_check(run: tuple[AgentSpec, RunDir | None]) -> str | None:
    """Load a run's agent where its benchmark task will play it (its run directory brought to
    this node first): None, or the line of the AgentLoadError naming its damaged artifact."""
    spec, source = run
    run_dir = source.pull() if source is not None else spec.run_dir
    try:
        load_agent(run_dir, spec.name)
    except AgentLoadError as error:
        return str(error)
    return None


def _check_playable(pool: FanOut, specs: list[AgentSpec], sources: dict[tuple, RunDir]) -> None:
    """Load each run of `specs` as its task will, as tasks of `pool` (on Ray, the workers that
    play them next, whose imports of torch, SB3 and JAX they then reuse): UserError naming a
    damaged or foreign artifact (AgentLoadError) before the benchmark writes anything, instead of
    a failed task after the other agents' rows."""
    runs = [(spec, sources.get((spec.name, spec.run))) for spec in specs]
    refusals = {}
    for (spec, _), outcome in pool.run(_load_check, runs, retries=2):
        if isinstance(outcome, BaseException):  # on Ray, its cause: the error the load raised
            raise getattr(outcome, "cause", None) or outcome
        if outcome is not None:
            refusals[(spec.name, spec.run)] = outcome
    if refusals:  # the first in the plan's order, whichever task finished first
        raise UserError(next(refusals[(s.name, s.run)] for s in specs if (s.name, s.run) in refusals))


class _LazyFanOut:
    """One fan_out for the load check and the benchmark's tasks, started when work first needs
    it (a benchmark with everything stored starts no Ray) and closed with `stack`."""

    def __init__(self, stack: contextlib.ExitStack, use_ray: bool, address: str | None, workers: int | None) -> None:
        self._stack, self._use_ray, self._address, self._workers = stack, use_ray, address, workers
        self._pool: FanOut | None = None

    def pool(self, work) -> FanOut:
        """The session's FanOut when `work` is there to fan out (one in this process otherwise)."""
        if self._pool is None and self._use_ray and work:
            self._pool = self._stack.enter_context(fan_out(True, self._address, self._workers))
        return self._pool or FanOut()


def _results_directory(models: RunDir | None, out_dir) -> RunDir:
    """Where results go: `out_dir`, or RUN/benchmark when `models` is RUN/models of a run
    directory; never a parent of another path it was given (UserError asking for --out)."""
    if out_dir is not None:
        return RunDir.at(out_dir)
    run_dir = models.run_directory_of_models() if models is not None else None
    if run_dir is not None:
        return run_dir.benchmark
    given = f"--models {models.shown!r} is not RUN/models of a run directory" if models else "without --models"
    raise UserError(f"{given}: name the results directory with --out")


def check_models_directory(models: RunDir) -> Path:
    """This node's copy of a models directory (of one on object storage, its checkpoints left
    out); UserError when it is not a directory."""
    if not models.is_dir():
        raise UserError(f"--models {models.shown!r} is not a directory of trained learners; run evodemo train first")
    return models.pull(exact=True)


def run_benchmark(
    config: ExperimentConfig,
    models_dir: str | Path | None,
    out_dir: str | Path | None,
    seeds=None,
    *,
    runs: int | None = None,
    final: bool = False,
    address: str | None = None,
    workers: int | None = None,
    use_ray: bool = True,
    progress: bool = True,
    force: bool = False,
) -> BenchmarkOutcome:
    """Benchmark random, rule-based, the GA and every run of every learner in models_dir on
    `seeds` (default: benchmark_seeds), and the short-horizon study; with `final`, on the
    final seeds instead (and no short-horizon study). Rows already stored are skipped;
    `runs` limits the learners to their first `runs` runs. The runs are judged as every reader
    of a folder judges them (orchestrator.folder_judgement.judge_models; `force` as there), and
    each run with seeds to play is loaded first (as Ray tasks, on the workers that then play):
    UserError naming a damaged record or artifact before anything is written."""
    started = time.perf_counter()
    if final and seeds is not None:
        raise UserError("--final benchmarks on the config's final_seeds; do not give --seeds with it")
    seeds = bounded_seeds(config.final_seeds if final else (seeds if seeds is not None else config.benchmark_seeds))
    study = FINAL if final else BENCHMARK
    roles = {"demo": config.demo_seeds, "train": config.train_seeds, "eval": config.eval_seeds}
    if not final:
        roles["final"] = config.final_seeds
    for role, role_seeds in roles.items():
        clash = set(seeds) & set(role_seeds)
        if clash:
            reason = (
                "the final test set is used only with --final"
                if role == "final"
                else "benchmark seeds must be held out"
            )
            raise UserError(f"--seeds: {format_seeds(clash)} are {role} seeds; {reason}")
    try:  # the report bootstraps over these seeds
        check_bootstrap_draws(config.benchmark.bootstrap_samples, len(seeds), "--seeds")
    except SettingError as error:
        raise UserError(f"{error.field}: {error.reason}") from None
    place = RunDir.named(models_dir) if models_dir is not None else None
    models = check_models_directory(place) if place is not None else None
    # The judgement report, compare and export make of these runs: records whole, one folder a run.
    judged = judge_models(place, models, runs, force=force) if place is not None else JudgedModels([])
    learners = judged.learners
    sources = {(s.name, s.run): place.child(*Path(s.run_dir).relative_to(models).parts) for s in learners}
    if models_dir is not None and not learners:
        raise UserError(
            f"--models {printable(models_dir)!r} holds no trained learner (no <learner>/run-<k>/agent.json); "
            "give the models directory that evodemo train wrote"
        )
    _refuse_overlapping_models(learners, seeds, f"{study} ({len(seeds)} seeds)")
    out_dir = _results_directory(place, out_dir)
    with contextlib.ExitStack() as stack:
        session = _LazyFanOut(stack, use_ray, address, workers)
        # Before anything is written: a damaged artifact is one line naming it, not a failed task.
        to_load = _runs_to_load(learners, config, out_dir, study, seeds)
        _check_playable(session.pool(to_load), to_load, sources)
        for line in judged.assumptions:
            print(f"warning: --force: {line}", file=sys.stderr, flush=True)
        with hold_lease(out_dir, command="evodemo benchmark"):
            return _benchmark_into(
                out_dir, config, study, seeds, learners, sources, final, started, session=session, progress=progress
            )


def _benchmark_into(
    out_dir: RunDir,
    config: ExperimentConfig,
    study: str,
    seeds: list[int],
    learners: list[AgentSpec],
    sources: dict[tuple, RunDir],
    final: bool,
    started: float,
    *,
    session: _LazyFanOut,
    progress: bool,
) -> BenchmarkOutcome:
    """run_benchmark() of `learners` (played from `sources` on object storage) into `out_dir`,
    whose lease the caller holds."""
    store = ResultsStore(out_dir.text)
    done = stored_keys(store)
    studies = [(study, [*baseline_specs(config, ("random", "rule_based", "ga")), *learners], seeds, config.horizon)]
    if not final:
        short = baseline_specs(config, BASELINES)
        studies.append(
            (SHORT_HORIZON, short, seeds[: config.benchmark.short_horizon_seeds], config.benchmark.short_horizon_steps)
        )
    work, unplayable = [], {}
    for study_name, specs, study_seeds, horizon in studies:
        for spec in specs:
            fingerprint = _fingerprint(spec, config)
            todo = [s for s in study_seeds if (study_name, spec.name, spec.run, s, fingerprint) not in done]
            restored = restored_record(Path(spec.run_dir)) if spec.run_dir is not None and todo else None
            if restored is not None:  # its rows came with it; without weights it plays no others
                unplayable[f"{study_name}/{run_key(spec.name, spec.run)}"] = (
                    f"restored from {restored.get('from')!r} without its weights and without rows for "
                    f"{len(todo)} of these seeds; remove {spec.run_dir} and run again to train it"
                )
                continue
            size = chunk_size(spec, config.benchmark.chunk_size)
            source = sources.get((spec.name, spec.run)) if spec.run_dir is not None else None
            work += [Chunk(study_name, spec, todo[i : i + size], horizon, source) for i in range(0, len(todo), size)]
    if not final:
        record_training_reference(store, config)
    report = BenchmarkOutcome(out=str(out_dir), rows_skipped=len(done), failed=unplayable)  # str(): credentials masked
    bar = progress_bar(sum(len(chunk.seeds) for chunk in work), "benchmark", "episodes", enabled=progress)

    def record(chunk: Chunk, outcome) -> None:
        spec = chunk.spec
        who = spec.name if spec.run is None else run_key(spec.name, spec.run)
        if isinstance(outcome, BaseException):  # reported; the other agents go on
            report.failed[f"{chunk.study}/{who}"] = f"{type(outcome).__name__}: {str(outcome).splitlines()[0]}"
        else:
            store.append("results", outcome)
            report.rows_written += outcome.num_rows
        bar.update(len(chunk.seeds))

    try:
        for chunk, outcome in session.pool(work).run(_task, work, {"config": config}, retries=2):
            record(chunk, outcome)
    finally:
        bar.close()
    report.wall_s = time.perf_counter() - started
    return report


def baseline_specs(config: ExperimentConfig, names) -> list[AgentSpec]:
    """The agents without training runs among `names`; the GA as benchmark.ga_runs runs (one
    without a run number when ga_runs is 1)."""
    runs = config.benchmark.ga_runs
    return [
        AgentSpec(name, run=k if runs > 1 else None)
        for name in names
        for k in (range(runs) if name == "ga" else [None])
    ]


def _fingerprint(spec: AgentSpec, config: ExperimentConfig) -> str:
    bench = config.benchmark
    return spec.fingerprint(config.ga, generator_seed(spec, bench.ga_seed, bench.random_seed))


def current_fingerprints(config: ExperimentConfig, learners: list[AgentSpec]) -> dict[tuple, str]:
    """{(agent, run): fingerprint} of the baselines, the GA's runs and the training runs
    `learners` (a folder's, as orchestrator.folder_judgement.judge_models found them) as they
    are now: the rows the report may use."""
    specs = [*baseline_specs(config, BASELINES), *learners]
    return {(spec.name, spec.run): _fingerprint(spec, config) for spec in specs}


def latest_results(store: ResultsStore, study: str, fingerprints: dict | None = None) -> pa.Table | None:
    """The newest row of each (agent, run, seed) of a study; with `fingerprints` ({(agent,
    run): fingerprint}), only rows of those agents and runs as they are now."""
    import pyarrow.compute as pc

    table = read_results(store, pc.field("study") == study)
    if table is None or table.num_rows == 0:
        return None
    if fingerprints is not None:
        rows = zip(
            table["agent"].to_pylist(), table["run"].to_pylist(), table["agent_fingerprint"].to_pylist(), strict=True
        )
        table = table.filter(pa.array([fingerprints.get((a, r)) == f for a, r, f in rows], pa.bool_()))
        if table.num_rows == 0:
            return None
    order = [("agent", "ascending"), ("run", "ascending"), ("seed", "ascending"), ("created_at", "descending")]
    table = table.sort_by(order)
    keys = list(zip(table["agent"].to_pylist(), table["run"].to_pylist(), table["seed"].to_pylist(), strict=True))
    first = [i for i, key in enumerate(keys) if i == 0 or keys[i - 1] != key]
    return table.take(first)


def _plant_digest(config: ExperimentConfig) -> str:
    return hashlib.sha256(json.dumps(config.plant.to_dict(), sort_keys=True).encode()).hexdigest()[:16]


def _reference_returns(store: ResultsStore, config: ExperimentConfig) -> dict[int, float]:
    """{eval seed: the rule-based agent's return} stored for this config's plant."""
    import pyarrow.compute as pc

    wanted = (pc.field("horizon") == HORIZON) & (pc.field("plant") == _plant_digest(config))
    table = store.read(TRAINING_REFERENCE, wanted, schema=REFERENCE_SCHEMA)
    if table is None:
        return {}
    return dict(zip(table["seed"].to_pylist(), table["return"].to_pylist(), strict=True))


def record_training_reference(store: ResultsStore, config: ExperimentConfig) -> None:
    """Play the rule-based agent on the eval seeds the learners were selected on, as their
    evaluations during training play (HORIZON steps), and store what is not stored yet."""
    missing = [seed for seed in config.eval_seeds if seed not in _reference_returns(store, config)]
    if not missing:
        return
    rows = benchmark_rows(AgentSpec("rule_based"), missing, horizon=HORIZON, params=config.plant)
    now, plant = datetime.now(UTC), _plant_digest(config)
    table = [
        {**{k: row[k] for k in ("agent", "seed", "return", "horizon")}, "plant": plant, "created_at": now}
        for row in rows
    ]
    store.append(TRAINING_REFERENCE, pa.Table.from_pylist(table, schema=REFERENCE_SCHEMA))


def training_reference(store: ResultsStore | None, config: ExperimentConfig) -> float | None:
    """The rule-based agent's mean return on the config's eval seeds as the benchmark stored
    it, None when some are not stored (a results store written before it recorded them)."""
    returns = _reference_returns(store, config) if store is not None else {}
    if any(seed not in returns for seed in config.eval_seeds):
        return None
    return float(np.mean([returns[seed] for seed in config.eval_seeds]))
