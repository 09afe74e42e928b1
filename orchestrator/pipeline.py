"""`evodemo run`: demonstrations, training, benchmark and report in one resumable command."""

from __future__ import annotations

import contextlib
import sys
import time
from dataclasses import replace
from pathlib import Path

import yaml

from orchestrator.benchmark_runs import run_benchmark
from orchestrator.config import ExperimentConfig, load_config
from orchestrator.demo_sweep import generate
from orchestrator.errors import UserError
from orchestrator.report import build_report
from orchestrator.results_export import check_restorable, refuse_tuning_folder, restore_runs
from orchestrator.run_dir import RunDir, refuse_overlap
from orchestrator.run_lease import hold_lease
from orchestrator.store import DemoStore
from orchestrator.store.files import printable
from orchestrator.train_runs import check_trainable, train
from workloads.run_layout import CONFIG_FILE


def _stage(number: int, title: str) -> None:
    print(f"[{number}/4] {title}", file=sys.stderr, flush=True)


def run_stages(
    config: ExperimentConfig,
    out: str | Path | None = None,
    *,
    runs: int | None = None,
    final: bool = False,
    address: str | None = None,
    workers: int | None = None,
    use_ray: bool = True,
    progress: bool = True,
    restore_from: str | Path | None = None,
    force: bool = False,
) -> dict:
    """Run every stage into the run directory; each stage skips the work already there. The
    learners and their runs are config.run_plan(runs); `final` also benchmarks the final seeds.
    `restore_from`, a results folder of this study, gives its runs and rows to the run directory
    once its demonstrations are made (results_export.restore_runs): only the others train.
    `force`: a folder judge_folder doubts (the results folder, the run directory's runs) is read
    as it assumes, each assumption said on stderr."""
    started = time.perf_counter()
    plan = config.run_plan(runs)
    if runs is not None:
        config = replace(config, train=replace(config.train, runs=runs))
    # Before the demonstrations are made: a learner whose settings cannot train is said now,
    # and a results folder of another study.
    check_trainable(config, plan)
    if restore_from is not None:
        refuse_overlap(out or f"runs/{config.name}", "--out", restore_from, "--from")
        check_restorable(restore_from, config, force=force).say_assumptions()
    run_dir = RunDir.at(out or f"runs/{config.name}")
    # Its stages' directories too, so that no train or benchmark into them starts meanwhile.
    with hold_lease(run_dir, run_dir.models, run_dir.benchmark, command="evodemo run"):
        return _run_stages(
            config,
            run_dir,
            plan,
            started,
            final=final,
            address=address,
            workers=workers,
            use_ray=use_ray,
            progress=progress,
            restore_from=restore_from,
            force=force,
        )


def _run_stages(
    config: ExperimentConfig,
    run_dir: RunDir,
    plan: dict[str, int],
    started: float,
    *,
    final: bool,
    address: str | None,
    workers: int | None,
    use_ray: bool,
    progress: bool,
    restore_from: str | Path | None,
    force: bool = False,
) -> dict:
    """The stages of run_stages into `run_dir`, whose leases the caller holds."""
    plain = config.to_dict()
    plain["demos"]["store"] = printable(plain["demos"]["store"])  # the run directory travels: no credentials
    run_dir.write_config(yaml.safe_dump(plain, sort_keys=False))
    if use_ray:
        from orchestrator.ray_session import ray_session

        session = ray_session(address, workers)
    else:
        session = contextlib.nullcontext()
    timings = {}
    with session:
        _stage(1, "demonstrations")
        t = time.perf_counter()
        store = DemoStore(run_dir.demos.text, create=True)
        demos = generate(config, store, use_ray=use_ray, progress=progress)
        timings["demonstrations_s"] = time.perf_counter() - t
        restored = restore_runs(restore_from, run_dir, config, force=force) if restore_from is not None else None
        if restored is not None:
            print(
                f"restored {len(restored.runs)} runs and {restored.rows} result rows from {restored.source} "
                "(records and rows, no weights)",
                file=sys.stderr,
                flush=True,
            )
            if restored.not_restored:
                shown = ", ".join(restored.not_restored)
                print(f"not restored (no rows there), trained here: {shown}", file=sys.stderr)
        _stage(2, "training")
        t = time.perf_counter()
        trained = train(
            config, list(plan), run_dir.models, run_dir.demos.text, runs_of=plan, use_ray=use_ray, progress=progress
        )
        timings["training_s"] = time.perf_counter() - t
        _stage(3, "benchmark")
        t = time.perf_counter()
        # Every run the plan asked for; a directory holding more (an earlier, larger plan) is
        # benchmarked only up to train.runs when the plan is the default one.
        limit = None if config.learners else config.train.runs
        options = {"runs": limit, "use_ray": use_ray, "progress": progress, "force": force}
        bench = run_benchmark(config, run_dir.models, run_dir.benchmark, **options)
        if final:
            final_bench = run_benchmark(config, run_dir.models, run_dir.benchmark, final=True, **options)
            bench = replace(
                bench,
                rows_written=bench.rows_written + final_bench.rows_written,
                rows_skipped=bench.rows_skipped + final_bench.rows_skipped,
                failed={**bench.failed, **{f"final/{k}": v for k, v in final_bench.failed.items()}},
            )
        timings["benchmark_s"] = time.perf_counter() - t
    _stage(4, "report")
    t = time.perf_counter()
    report = build_report(run_dir, config, force=force)
    timings["report_s"] = time.perf_counter() - t
    timings["total_s"] = time.perf_counter() - started
    return {
        "run_dir": run_dir,
        "report": report,
        "demonstrations": demos,
        "training": trained,
        "benchmark": bench,
        "restored": restored,
        "timings": timings,
    }


def config_of_run(run_dir: str | Path, configs: list[str] | None = None) -> ExperimentConfig:
    """The config a run directory was made with (or the configs given)."""
    if configs:
        return load_config(configs)
    place = RunDir.named(run_dir)
    refuse_tuning_folder(place)
    config = place.config()
    if config is None:
        raise UserError(f"{place}: no {CONFIG_FILE}; pass --config, or give a directory made by evodemo run")
    return config
