"""The benchmark: every agent, and every run of every learner, on the held-out seeds as Ray
tasks, rows streamed into a results store; the short-horizon study against the exhaustive
optimum; and the final test set, benchmarked only when asked for."""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field, replace
from datetime import UTC, datetime
from pathlib import Path
from typing import NamedTuple

import pyarrow as pa

from envs.settings import SettingError
from orchestrator.config import ExperimentConfig, check_bootstrap_draws
from orchestrator.errors import UserError
from orchestrator.ray_session import fan_out
from orchestrator.run_lease import hold_lease
from orchestrator.run_storage import RemoteDir, run_location
from orchestrator.seeds import bounded_seeds, format_seeds, parse_seeds
from orchestrator.store import ResultsStore
from orchestrator.store.files import printable
from workloads.evaluation.benchmark import BASELINES, AgentSpec, benchmark_rows, find_learners, generator_seed
from workloads.progress import progress_bar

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
    source: str | None = None
    """Where the learner's run directory is on object storage, if it is."""


def _task(chunk: Chunk, config: ExperimentConfig) -> pa.Table:
    """Rows of one agent on a chunk of seeds; a learner whose run directory is on object storage
    (`chunk.source`) is pulled into this node's cache first (files it holds unchanged are kept)."""
    study, spec, seeds, horizon, source = chunk
    if source is not None:
        spec = replace(spec, run_dir=str(RemoteDir(source).pull()))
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


def _done(store: ResultsStore) -> set[tuple]:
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
        metrics_path = Path(spec.run_dir) / "metrics.json"
        recorded = json.loads(metrics_path.read_text()).get("seeds", {}) if metrics_path.is_file() else {}
        for role, text in recorded.items():
            shared = asked & set(parse_seeds(text, f"{metrics_path}: seeds.{role}"))
            if shared:
                raise UserError(
                    f"{spec.run_dir} was {'trained' if role == 'train' else 'selected'} on {role} seeds "
                    f"{format_seeds(shared)}, which the {study} would test it on; give seeds it never saw"
                )


def _results_directory(models_dir, out_dir) -> Path | RemoteDir:
    """Where results go: `out_dir`, or RUN/benchmark when models_dir is RUN/models of a run
    directory; never a parent of another path it was given (UserError asking for --out)."""
    if out_dir is not None:
        return run_location(out_dir)
    remote = RemoteDir.parse(models_dir) if models_dir is not None else None
    if remote is not None and remote.name == "models" and remote.parent().path.strip("/"):
        return remote.parent().child("benchmark")
    models = Path(models_dir).resolve() if models_dir is not None else None
    if models is not None and models.name == "models" and models.parent != Path(models.anchor):
        return models.parent / "benchmark"
    given = f"--models {printable(models_dir)!r} is not RUN/models of a run directory" if models else "without --models"
    raise UserError(f"{given}: name the results directory with --out")


def check_models_directory(models_dir: str | Path) -> Path:
    """`models_dir` as a Path (this node's copy of one on object storage, its checkpoints
    left out); UserError when it is not a directory."""
    remote = RemoteDir.parse(models_dir)
    if remote is not None:
        if not remote.exists():
            raise UserError(f"--models {remote.shown!r} does not exist; run evodemo train --out there first")
        return remote.pull(exact=True)
    if not Path(models_dir).is_dir():
        raise UserError(f"--models {str(models_dir)!r} is not a directory of trained learners; run evodemo train first")
    return Path(models_dir)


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
) -> BenchmarkOutcome:
    """Benchmark random, rule-based, the GA and every run of every learner in models_dir on
    `seeds` (default: benchmark_seeds), and the short-horizon study; with `final`, on the
    final seeds instead (and no short-horizon study). Rows already stored are skipped;
    `runs` limits the learners to their first `runs` runs."""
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
    models = check_models_directory(models_dir) if models_dir is not None else None
    learners = find_learners(models, runs) if models is not None else []
    remote_models = RemoteDir.parse(models_dir) if models_dir is not None else None
    sources = {
        (spec.name, spec.run): remote_models.child(*Path(spec.run_dir).relative_to(models).parts).text
        for spec in learners
        if remote_models is not None
    }
    if models_dir is not None and not learners:
        raise UserError(
            f"--models {printable(models_dir)!r} holds no trained learner (no <learner>/run-<k>/agent.json); "
            "give the models directory that evodemo train wrote"
        )
    _refuse_overlapping_models(learners, seeds, f"{study} ({len(seeds)} seeds)")
    out_dir = _results_directory(models_dir, out_dir)
    with hold_lease(out_dir, command="evodemo benchmark"):
        return _benchmark_into(
            out_dir,
            config,
            study,
            seeds,
            learners,
            sources,
            final,
            started,
            address=address,
            workers=workers,
            use_ray=use_ray,
            progress=progress,
        )


def _benchmark_into(
    out_dir: Path | RemoteDir,
    config: ExperimentConfig,
    study: str,
    seeds: list[int],
    learners: list[AgentSpec],
    sources: dict[tuple, str],
    final: bool,
    started: float,
    *,
    address: str | None,
    workers: int | None,
    use_ray: bool,
    progress: bool,
) -> BenchmarkOutcome:
    """run_benchmark() of `learners` (played from `sources` on object storage) into `out_dir`,
    whose lease the caller holds."""
    store = ResultsStore(out_dir.text if isinstance(out_dir, RemoteDir) else out_dir)
    done = _done(store)
    studies = [(study, [*baseline_specs(config, ("random", "rule_based", "ga")), *learners], seeds, config.horizon)]
    if not final:
        short = baseline_specs(config, BASELINES)
        studies.append(
            (SHORT_HORIZON, short, seeds[: config.benchmark.short_horizon_seeds], config.benchmark.short_horizon_steps)
        )
    work = []
    for study_name, specs, study_seeds, horizon in studies:
        for spec in specs:
            fingerprint = _fingerprint(spec, config)
            todo = [s for s in study_seeds if (study_name, spec.name, spec.run, s, fingerprint) not in done]
            size = config.benchmark.chunk_size
            source = sources.get((spec.name, spec.run)) if spec.run_dir is not None else None
            work += [Chunk(study_name, spec, todo[i : i + size], horizon, source) for i in range(0, len(todo), size)]
    report = BenchmarkOutcome(out=str(out_dir), rows_skipped=len(done))  # str(): credentials masked
    bar = progress_bar(sum(len(chunk.seeds) for chunk in work), "benchmark", "episodes", enabled=progress)

    def record(chunk: Chunk, outcome) -> None:
        spec = chunk.spec
        who = spec.name if spec.run is None else f"{spec.name}/run-{spec.run}"
        if isinstance(outcome, BaseException):  # reported; the other agents go on
            report.failed[f"{chunk.study}/{who}"] = f"{type(outcome).__name__}: {str(outcome).splitlines()[0]}"
        else:
            store.append("results", outcome)
            report.rows_written += outcome.num_rows
        bar.update(len(chunk.seeds))

    try:
        with fan_out(use_ray and bool(work), address, workers) as pool:
            for chunk, outcome in pool.run(_task, work, {"config": config}, retries=2):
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


def current_fingerprints(config: ExperimentConfig, models_dir: Path | None) -> dict[tuple, str]:
    """{(agent, run): fingerprint} of the baselines, the GA's runs and every learner run in
    models_dir as they are now: the rows the report may use."""
    specs = baseline_specs(config, BASELINES)
    if models_dir is not None and Path(models_dir).is_dir():
        specs += find_learners(Path(models_dir))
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
