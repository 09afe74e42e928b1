"""The performance page's table: every figure from the JSON a script of benchmarks/ wrote into
benchmarks/results/ (docs/performance.md). A row whose JSON is not there says so and names the
script that writes it."""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from orchestrator.results_pages.cells import percent
from orchestrator.results_pages.engine import ROOT, PageTable, Rows, Studies

BENCHMARKS = ROOT / "benchmarks" / "results"
"""Where the benchmark scripts write their figures (benchmarks/_common.py write_results)."""

Figures = dict
"""One benchmark's JSON."""


@dataclass(frozen=True)
class Measure:
    """One row of the table: what is measured and its figure, both read from one JSON."""

    file: str
    """Its JSON in benchmarks/results/, without .json."""
    what: str | Callable[[Figures], str]
    """What is measured, or what writes it from the JSON."""
    figure: Callable[[Figures], str]
    goal: str
    """The goal the script's docstring sets, if any."""
    script: str
    """The command that writes the JSON, run from the repository root."""


def _ga_store(d: Figures) -> str:
    before, after = d["queries_before_compaction"], d["queries_after_compaction"]

    def pair(key: str, shown: str = ".3f") -> str:
        return f"{before[key]:{shown}} / {after[key]:{shown}} s"

    return (
        f"row count {pair('row_count_s')}; query of 100 seeds {pair('filtered_query_100_seeds_s')}; "
        f"`to_imitation()` of 100 seeds {pair('to_imitation_100_seeds_s')}, of all {pair('to_imitation_all_s', '.2f')}"
    )


def _dqn_round(d: Figures) -> str:
    def width(name: str, w: Figures) -> str:
        step = w["gradient_step_ms"]
        return f"{name}: {w['env_steps_per_s']:,} env steps/s ({step['flat']:g} / {step['leaves']:g} ms a step)"

    return "; ".join(width(name, w) for name, w in d["widths"].items())


def _s3_store(d: Figures) -> str:
    local, s3 = d["local"], d["s3_loopback"]

    def pair(key: str, shown: str) -> str:
        return f"{local[key]:{shown}} / {s3[key]:{shown}} s"

    return (
        f"store commits {pair('sweep_commit_s_total', '.2f')} in all; 100-seed query "
        f"{pair('before_compaction_query_100_seeds_new_reader_s', '.3f')} "
        f"({pair('before_compaction_query_100_seeds_open_reader_s', '.3f')} with the parts already open); "
        f"compaction {pair('compaction_s', '.2f')}"
    )


def _s3_runs(d: Figures) -> str:
    local, s3 = d["local"], d["s3_loopback"]
    low, high = d["load_average_before_after"]
    return (
        f"{local['total_s']:.0f} / {s3['total_s']:.0f} s ({d['total_s3_over_local']:.2f}x; {s3['objects']} objects, "
        f"{s3['megabytes']:.1f} MB, {s3['requests']} requests); the report from a node with an empty cache "
        f"{s3['report_from_an_empty_cache_s']:.1f} s; measured with a study training on the other core "
        f"(load {low:.0f}-{high:.0f})"
    )


def _checkpoints(d: Figures) -> str:
    ppo, dqn, bcpi = d["ppo"], d["dqn_buffer_1M_full"], d["bcpi_10M_plant_steps"]
    return (
        f"PPO {ppo['write_s']:.2f} s, {ppo['disk_mb']:.1f} MB; DQN with a 1M-transition buffer {dqn['write_s']:.1f} s, "
        f"{dqn['disk_mb']:.0f} MB; bcpi at 10M plant steps {bcpi['write_s']:.2f} s, {bcpi['disk_mb']:.0f} MB"
    )


def _ppo_backends(d: Figures) -> str:
    plant, runs = d["jax_plant"], len(d["sb3"]["eval_mean_return_per_run"])
    return (
        f"{d['sb3']['env_steps_per_s']:,} / {d['jax']['env_steps_per_s']:,} env steps/s: "
        f"{d['jax_over_sb3_env_steps_per_s']}x (wall time, fastest of {runs} runs); JAX compile "
        f"{d['jax']['compile_seconds']:.1f} s on a {d['jax_compilation_cache'].split()[0]} cache (DQN's "
        f"{d['dqn']['jax']['compile_seconds']:.1f} s), apart; the JAX plant alone "
        f"{plant['one_env']['env_steps_per_s']:,} steps/s in one environment, "
        f"{plant['vmapped_1024']['env_steps_per_s'] / 1e6:.2f} M vmapped over {plant['vmapped_1024']['envs']:,}; "
        f"machine load about {d['load_average_before'][0]:.0f}"
    )


def _dqn_backends(d: Figures) -> str:
    dqn = d["dqn"]
    return (
        f"{dqn['sb3']['env_steps_per_s']:,} / {dqn['jax']['env_steps_per_s']:,} env steps/s: "
        f"{dqn['jax_over_sb3_env_steps_per_s']}x ({dqn['jax_over_sb3_env_steps_per_cpu_s']}x in CPU time); "
        f"machine load about {d['load_average_before'][0]:.0f}"
    )


def _dqn_what(d: Figures) -> str:
    steps, warm_up = d["timesteps"], d["dqn_settings"]["learning_starts"]
    share = (
        f"half of them SB3's {warm_up:,}-step warm-up" if 2 * warm_up == steps else f"{warm_up:,} of them SB3's warm-up"
    )
    return (
        f"DQN at the paper's settings, {steps // 1000}k env steps ({share}), one core each, stable-baselines3 / JAX "
        "backend (`compiled/dqn.py`)"
    )


def _vmap_runs(d: Figures) -> str:
    speeds = (
        d["tasks_one_core_env_steps_per_s"],
        d["tasks_two_cores_env_steps_per_s"],
        d["vmapped_one_core_env_steps_per_s"],
        d["vmapped_two_cores_env_steps_per_s"],
    )
    compile_s = d["compile_s"]
    faster = speeds[3] > 1.1 * speeds[1]
    verdict = "vmapping is faster" if faster else "vmapping is no faster, so training stays one task per run"
    return (
        f"{' / '.join(f'{s:,}' for s in speeds)} env steps/s (compile {compile_s['task']:.1f} s a task, "
        f"{compile_s['vmapped_one_core']:.1f} s vmapped); {verdict}"
    )


def _cli_help(d: Figures) -> str:
    shown = sorted(d["best_of_s"].values())
    against = (
        f"; `evodemo --help` {d['this_top_level_s']:.2f} s against {d['against_top_level_s']:.2f} s for the code "
        f"before its imports were lazy (`--against`), {d['against_top_level_s'] / d['this_top_level_s']:.1f}x"
        if d.get("against_top_level_s")
        else ""
    )
    return (
        f"{shown[0]:.2f} to {shown[-1]:.2f} s (slowest: {d['slowest']}), the machine at load "
        f"{d['load_average_1min_before']:.1f} when it started{against}"
    )


def _lockstep(d: Figures) -> str:
    agents = [
        f"{name} {a['one_seed_s']:.1f} / {a['lockstep_s']:.2f} s ({a['lockstep_over_one_seed']:.0f}x)"
        for name, a in d["agents"].items()
    ]
    same = all(a["same_episodes"] for a in d["agents"].values())
    return "; ".join(agents) + ("; the same actions and rewards on every seed" if same else "; episodes differ")


def _paper_training(d: Figures) -> str:
    minutes = d["paper_train_all_wall_minutes"]
    return f"{int(minutes)} min {round(minutes % 1 * 60)} s on two cores"


MEASURES = (
    Measure(
        "bench_env",
        "`env.step`, one environment, random actions, reset to a new scenario every 100 steps",
        lambda d: (
            f"{d['env_step_steps_per_s_with_resets']:,} steps/s "
            f"({d['env_step_steps_per_s_without_resets']:,} without resets)"
        ),
        "40,000",
        "bench_env.py",
    ),
    Measure(
        "bench_env",
        "batched core, N = 100 sequences x T = 100 steps, one core",
        lambda d: (
            f"{d['core_plant_steps_per_s_N100_T100'] / 1e6:.1f} M plant-steps/s, "
            f"{d['core_ms_per_population_100x100']:.2f} ms per population"
        ),
        "5 M, 2 ms",
        "bench_env.py",
    ),
    Measure(
        "bench_ga",
        "GA at paper settings (T = 100, 100 x 25), one core",
        lambda d: f"{d['ga_seconds_per_seed_median_T100_100x25']:g} s per seed (median)",
        "0.1 s",
        "bench_ga.py",
    ),
    Measure(
        "bench_ga",
        "exhaustive search",
        lambda d: f"T = 15: {d['exhaustive_seconds_T15']:g} s, T = 20: {d['exhaustive_seconds_T20']:g} s",
        "well under 1 s",
        "bench_ga.py",
    ),
    Measure(
        "bench_ga",
        "240-seed demonstration sweep",
        lambda d: (
            f"{d['sweep_240_seeds_per_s_1_worker']:g} seeds/s on 1 worker, {d['sweep_240_seeds_per_s_2_workers']:g} "
            f"on 2: {percent(d['sweep_parallel_efficiency_2_workers'])} parallel efficiency"
        ),
        "90 %",
        "bench_ga.py",
    ),
    Measure(
        "bench_train",
        "training, share of time in the environment",
        lambda d: (
            f"PPO {d['ppo_env_time_share']:.1%} ({d['ppo_env_steps_per_s']:,} steps/s), "
            f"DQN {d['dqn_env_time_share']:.1%} ({d['dqn_env_steps_per_s']:,} steps/s)".replace("%", " %")
        ),
        "under 10 %",
        "bench_train.py",
    ),
    Measure(
        "bench_train_paper",
        "all five learners at the paper's budget",
        _paper_training,
        "60 min",
        "bench_train.py --paper",
    ),
    Measure(
        "bench_scale",
        lambda d: f"{d['seeds']:,}-seed sweep on two CPUs",
        lambda d: (
            f"{d['sweep_seconds_2_workers']:.0f} s, {d['sweep_seeds_per_s_2_workers']:g} seeds/s, "
            f"{percent(d['parallel_efficiency_2_workers'])} parallel efficiency; driver RSS "
            f"{d['driver_rss_mb_at_10_percent']:.0f} MB at 10 %, {d['driver_rss_mb_at_end']:.0f} MB at the end "
            f"(max {d['driver_rss_mb_max']:.0f})"
        ),
        "flat memory",
        "bench_scale.py",
    ),
    Measure(
        "bench_scale",
        lambda d: (
            f"store of {d['transitions']:,} transitions ({d['transition_files_before_compaction']} files), "
            f"before / after `evodemo demos compact` ({d['transition_files_after_compaction']} files in seed order, "
            f"{d['compaction_s']:.1f} s)"
        ),
        _ga_store,
        "",
        "bench_scale.py",
    ),
    Measure(
        "s3",
        lambda d: (
            f"{d['seeds']}-seed sweep and a 100-seed query, local disk / S3 API on loopback (moto), "
            f"{'two' if d['workers'] == 2 else d['workers']} workers"
        ),
        _s3_store,
        "",
        "bench_s3.py",
    ),
    Measure(
        "s3_runs",
        lambda d: (
            f"`evodemo run` on the {d['config']} config ({d['runs_per_learner']} run each, {d['workers']} worker), "
            "`--out` on local disk / on the S3 API on loopback"
        ),
        _s3_runs,
        "",
        "bench_s3_runs.py --workers 1",
    ),
    Measure("checkpoints", "one checkpoint", _checkpoints, "under 1 % of training", "bench_checkpoints.py"),
    Measure(
        "run_statistics",
        lambda d: (
            f"the report's statistics over runs, {d['shape']['agents']} agents x {d['shape']['runs']} runs x "
            f"{d['shape']['seeds']} seeds, {d['shape']['bootstrap_samples']:,} resamples"
        ),
        lambda d: f"{d['report_statistics_seconds']:.1f} s",
        "10 s",
        "bench_run_statistics.py",
    ),
    Measure(
        "runs",
        lambda d: (
            f"K = {d['runs']} runs of {d['learner']} (quick config, 100 epochs) as Ray tasks, 1 / 2 workers, "
            "end to end with Ray's start"
        ),
        lambda d: (
            f"{d['train_s_1_worker']:.1f} / {d['train_s_2_workers']:.1f} s: "
            f"{percent(d['parallel_efficiency'])} parallel efficiency"
        ),
        "90 %",
        "bench_runs.py",
    ),
    Measure(
        "bc_run",
        lambda d: (
            f"one BC run of question 1 (paper settings, {d['runs'][0]['epochs']} epochs, one thread), "
            f"{d['trees'][0]} / {d['trees'][1]}: imitation's per-transition batches and loss (until 25 December) / "
            "a batch by one numpy index, the loss without the unused value network"
        ),
        lambda d: (
            f"{d['run_wall_s'][0]:.1f} / {d['run_wall_s'][1]:.1f} s ({d['ratio']:g}x; the process's CPU "
            f"{d['process_cpu_s'][0]:.1f} / {d['process_cpu_s'][1]:.1f} s, {d['cpu_ratio']:g}x), mean of "
            f"{d['pairs']} pairs; "
            + ("the same weights, learning curve and metrics" if d["identical"] else f"differ: {d['differing']}")
            + f"; machine load about {sum(d['load_1min']) / 2:.0f}"
        ),
        "",
        "bench_bc_run.py --compare A B",
    ),
    Measure(
        "bench_backends",
        lambda d: (
            f"PPO at the paper's settings, {d['timesteps'] // 1000}k env steps, one core each, "
            "stable-baselines3 / JAX backend (`compiled/ppo.py`)"
        ),
        _ppo_backends,
        "20x",
        "bench_backends.py --runs 3",
    ),
    Measure(
        "bench_backends",
        _dqn_what,
        _dqn_backends,
        "20x",
        "bench_backends.py --runs 3",
    ),
    Measure(
        "dqn_round",
        lambda d: (
            f"a compiled DQN round (train_freq {d['round_settings']['train_freq']}, "
            f"{d['round_settings']['gradient_steps']} gradient steps of {d['batch_size']}) by Q-network; a gradient "
            "step on one flat vector (until 25 December) / parameter by parameter"
        ),
        _dqn_round,
        "",
        "bench_dqn_round.py",
    ),
    Measure(
        "vmap_runs",
        lambda d: (
            f"K = {d['runs']} runs of PPO on the JAX backend (paper settings, {d['timesteps_per_run'] // 1000}k env "
            "steps each): K tasks on one core / on two cores, one vmapped program on one core / two"
        ),
        _vmap_runs,
        "",
        "bench_vmap_runs.py --runs 4 --timesteps 50000",
    ),
    Measure(
        "cli_help",
        lambda d: (
            f"`evodemo --help` and each subcommand's help ({d['helps']}), a new process each, best of {d['repeats']}"
        ),
        _cli_help,
        "0.5 s on two cores",
        "bench_cli_help.py --repeats 3",
    ),
    Measure(
        "bench_eval",
        lambda d: (
            f"one agent on the paper's {d['seeds']} benchmark and final seeds, one seed at a time (`play`) / in "
            "lockstep (`play_seeds`), one core"
        ),
        _lockstep,
        "a learner under 0.5 s",
        "bench_eval.py",
    ),
    Measure(
        "first_run",
        lambda d: (
            "the README's main command from a fresh clone, virtualenv and home directory: first run / second "
            "run into a new directory"
        ),
        lambda d: (
            f"{d['first_run']['wall_s']:.1f} / {d['second_run']['wall_s']:.1f} s, the quick config's at commit "
            f"{d['commit']} (install {d['install_s']:.0f} s apart)"
        ),
        "180 / 120 s",
        "bench_first_run.py",
    ),
)
"""The table's rows, in the page's order."""


def performance_rows(directory: Path = BENCHMARKS) -> Rows:
    """The performance table from the benchmarks' JSON in `directory`."""
    rows = []
    for measure in MEASURES:
        path = directory / f"{measure.file}.json"
        if path.is_file():
            figures = json.loads(path.read_text())
            what = measure.what if isinstance(measure.what, str) else measure.what(figures)
            figure = measure.figure(figures)
        else:
            what = measure.what if isinstance(measure.what, str) else f"what `{measure.script}` measures"
            figure = f"not measured: no benchmarks/results/{path.name}"
        rows.append([what, figure, measure.goal, f"`{measure.script}`"])
    return ["what", "figure", "goal", "script"], rows


def _performance(studies: Studies) -> Rows:
    return performance_rows()


TABLES = (
    PageTable(
        "performance",
        (),
        "benchmarks/results/*.json, written by the scripts of benchmarks/",
        _performance,
    ),
)

FIGURES = ()
