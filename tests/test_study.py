"""The benchmark and `evodemo run`: complete, reproducible, resumable; and run directories compared."""

import json
import os
import re
import shutil
import subprocess
import sys
from collections import Counter
from dataclasses import dataclass, replace
from datetime import UTC, datetime, timedelta
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq
import pytest
from ray_cluster import is_loopback

from orchestrator.benchmark_runs import BENCHMARK, FINAL, SHORT_HORIZON, latest_results, run_benchmark
from orchestrator.cli import main
from orchestrator.config import ExperimentConfig, load_config
from orchestrator.errors import UserError
from orchestrator.pipeline import run_stages
from orchestrator.report import build_report
from orchestrator.store import ResultsStore
from orchestrator.train_runs import train
from workloads.learners.sb3.demo_dqn import DemoDQNSettings
from workloads.search.ga import run_ga

CONFIGS = ["configs/quick.yaml", "tests/tiny.yaml", "tests/tiny-study.yaml"]
PAPER_LEARNERS = ("bc", "dqn", "dqnrb", "ppo", "ppobc")
# Fewer CPUs than the machine has (where it has more than one), so that the count can only come from --workers.
WORKERS = max(1, (os.cpu_count() or 1) - 1)

# `evodemo ARGV` in a child process that, when the demonstration sweep asks how many CPUs Ray
# has, writes what the Ray it started looks like to RECORD: its CPUs, its nodes' addresses, its
# dashboard URL and every socket its processes listen on.
RECORDING_RAY = """
import json, os, sys
sys.path.insert(0, "tests")
import orchestrator.ray_session as ray_session
from ray_cluster import listening_sockets

record, real = sys.argv[1], ray_session.cluster_cpus

def cluster_cpus(ray):
    if not os.path.exists(record):
        node = ray._private.worker._global_node
        facts = {
            "cpus": ray.cluster_resources().get("CPU"),
            "node_addresses": [n["NodeManagerAddress"] for n in ray.nodes()],
            "dashboard_url": node.webui_url,
            "listening": listening_sockets(os.getpid()),
        }
        with open(record, "w") as handle:
            json.dump(facts, handle)
    return real(ray)

ray_session.cluster_cpus = cluster_cpus
from orchestrator.cli import main
sys.exit(main(sys.argv[2:]))
"""


@dataclass
class Study:
    config: ExperimentConfig
    run_dir: Path
    stdout: str
    ray: dict
    stderr: str = ""


def config_args(files) -> list[str]:
    return [arg for path in files for arg in ("--config", str(path))]


@pytest.fixture(scope="module")
def study(tmp_path_factory) -> Study:
    """`evodemo run` of the tiny study through the command line, on the local Ray it starts."""
    root = tmp_path_factory.mktemp("study")
    run_dir, record = root / "run", root / "ray.json"
    argv = ["run", *config_args(CONFIGS), "--out", str(run_dir), "--workers", str(WORKERS)]
    done = subprocess.run(
        [sys.executable, "-c", RECORDING_RAY, str(record), *argv], capture_output=True, text=True, timeout=900
    )
    assert done.returncode == 0, done.stderr[-3000:]
    return Study(load_config(CONFIGS), run_dir, done.stdout, json.loads(record.read_text()), done.stderr)


@pytest.fixture
def study_copy(study, tmp_path) -> Path:
    """A copy of the study's run directory, for a test that changes it."""
    copy = tmp_path / "run"
    shutil.copytree(study.run_dir, copy)
    return copy


def test_run_from_the_command_line_reports_its_stages_and_writes_a_report_with_every_figure(study):
    lines = study.stdout.splitlines()
    assert lines[0].startswith("done in ") and "demonstrations" in lines[0] and "report" in lines[0]
    assert lines[1] == f"report: {study.run_dir / 'report.md'} (and report.html beside it)"
    text = (study.run_dir / "report.md").read_text()
    for figure in (
        "fig3_ga_fitness",
        "fig3_short_horizon",
        "fig4_demonstrations",
        "fig5_agents",
        "fig6_episodes",
        "fig_learning_curves",
        "fig_learning_curves_seconds",
        "fig_performance_profile",
        "fig_probability_of_improvement",
    ):
        assert f"figures/{figure}.png" in text
        assert (study.run_dir / "figures" / f"{figure}.png").is_file()
        assert (study.run_dir / "figures" / f"{figure}.svg").is_file()
    html = (study.run_dir / "report.html").read_text()
    assert html.count("data:image/png;base64,") == 9
    assert "The paper's findings next to this run" in text


def test_run_into_a_log_writes_plain_lines_a_stage_and_a_finished_run_each(study):
    # Its stderr is a pipe, as under `ray job submit`, CI or nohup: no bar is redrawn.
    assert "\r" not in study.stderr
    lines = study.stderr.splitlines()
    assert [line for line in lines if line.startswith("[")][-4:] == [
        "[1/4] demonstrations",
        "[2/4] training",
        "[3/4] benchmark",
        "[4/4] report",
    ]
    runs = study.config.train.runs * len(PAPER_LEARNERS)
    assert sum(" done (" in line for line in lines if line.startswith("training: ")) == runs
    assert len(lines) <= 4 + runs + 20, study.stderr


def test_run_starts_a_local_ray_on_loopback_without_a_dashboard_and_with_the_workers_asked_for(study):
    ray = study.ray
    assert ray["cpus"] == WORKERS
    assert ray["node_addresses"] == ["127.0.0.1"]
    assert not ray["dashboard_url"]
    programs = {program for program, _, _ in ray["listening"]}
    assert {"gcs_server", "raylet"} <= programs, programs  # Ray's own processes were looked at
    assert [s for s in ray["listening"] if not is_loopback(s[1])] == []


def test_benchmark_rows_are_complete(study):
    table = latest_results(ResultsStore(study.run_dir / "benchmark"), BENCHMARK)
    agents = {"random", "rule_based", "ga", *PAPER_LEARNERS}
    runs = {(agent, run) for agent, run in zip(table["agent"].to_pylist(), table["run"].to_pylist(), strict=True)}
    baselines = {(a, None) for a in ("random", "rule_based", "ga")}
    assert runs == baselines | {(a, k) for a in PAPER_LEARNERS for k in (0, 1)}
    pairs = set(zip(table["agent"].to_pylist(), table["seed"].to_pylist(), strict=True))
    assert pairs == {(a, s) for a in agents for s in study.config.benchmark_seeds}
    short = latest_results(ResultsStore(study.run_dir / "benchmark"), SHORT_HORIZON)
    assert set(short["agent"].to_pylist()) == {"random", "rule_based", "ga", "optimum"}
    assert set(short["horizon"].to_pylist()) == {study.config.benchmark.short_horizon_steps}
    returns = dict(
        zip(
            zip(short["agent"].to_pylist(), short["seed"].to_pylist(), strict=True),
            short["return"].to_pylist(),
            strict=True,
        )
    )
    for seed in set(short["seed"].to_pylist()):
        assert returns[("optimum", seed)] >= max(returns[(a, seed)] for a in ("random", "rule_based", "ga"))


def test_benchmark_in_this_process_without_ray_reproduces_the_run_on_ray(study, tmp_path):
    run_benchmark(study.config, study.run_dir / "models", tmp_path / "again", use_ray=False, progress=False)
    order = [("agent", "ascending"), ("run", "ascending"), ("seed", "ascending")]
    first = latest_results(ResultsStore(study.run_dir / "benchmark"), BENCHMARK).sort_by(order)
    second = latest_results(ResultsStore(tmp_path / "again"), BENCHMARK).sort_by(order)
    assert first.num_rows == second.num_rows > 0
    assert first["return"].to_pylist() == second["return"].to_pylist()
    assert first["agent_fingerprint"].to_pylist() == second["agent_fingerprint"].to_pylist()


def _result_rows(run_dir: Path) -> Counter:
    table = ResultsStore(run_dir / "benchmark").read("results")
    return Counter(zip(*(table[c].to_pylist() for c in ("study", "agent", "run", "seed", "return")), strict=True))


@pytest.mark.slow
def test_rerun_resumes_without_recomputing_finished_work(study, study_copy):
    rows = _result_rows(study_copy)
    parts = sorted(ResultsStore(study_copy / "benchmark").part_files("results").values())
    missing = pq.read_metadata(parts[-1]).num_rows
    os.remove(parts[-1])  # as if the run had been interrupted before its last benchmark part
    finished = [p for d in ("demos", "models", "benchmark") for p in (study_copy / d).rglob("*") if p.is_file()]
    written = {p: p.stat().st_mtime_ns for p in finished}
    outcome = run_stages(study.config, study_copy, use_ray=False, progress=False)
    assert outcome["demonstrations"].skipped == len(study.config.demo_seeds) and outcome["demonstrations"].written == 0
    assert sorted(outcome["training"].skipped) == [f"{n}/run-{k}" for n in PAPER_LEARNERS for k in (0, 1)]
    assert not outcome["training"].metrics
    assert outcome["benchmark"].rows_written == missing
    assert _result_rows(study_copy) == rows
    assert {p: p.stat().st_mtime_ns for p in finished} == written, "files of finished work were rewritten"


@pytest.mark.slow
def test_the_report_drops_a_retrained_learner_s_older_rows_by_their_fingerprint_not_their_age(study, study_copy):
    store = ResultsStore(study_copy / "benchmark")

    def dqn_run_0() -> pa.Table:
        table = latest_results(store, BENCHMARK)
        return table.filter(pc.and_(pc.equal(table["agent"], "dqn"), pc.equal(table["run"], 0)))

    older = dqn_run_0()
    retrained = replace(study.config, train=replace(study.config.train, seed=study.config.train.seed + 1))
    report = train(retrained, ["dqn"], study_copy / "models", str(study_copy / "demos"), runs=1, use_ray=False)
    assert list(report.metrics) == ["dqn/run-0"]
    run_benchmark(study.config, study_copy / "models", study_copy / "benchmark", use_ray=False, progress=False)
    newer = dqn_run_0()
    assert set(newer["agent_fingerprint"].to_pylist()).isdisjoint(older["agent_fingerprint"].to_pylist())
    # Rows of the older model again, dated after the newer ones (as a node whose clock runs ahead
    # would write them) and scoring 1000 more, so that the report shows whether it used them.
    later = pa.array([datetime.now(UTC) + timedelta(days=1)] * older.num_rows, older.schema.field("created_at").type)
    stale = older.set_column(older.schema.get_field_index("created_at"), "created_at", later)
    stale = stale.set_column(stale.schema.get_field_index("return"), "return", pc.add(older["return"], 1000.0))
    store.append("results", stale)
    assert dqn_run_0()["agent_fingerprint"].to_pylist() == older["agent_fingerprint"].to_pylist()

    build_report(study_copy, study.config)
    agents = {row["agent"]: row for row in json.loads((study_copy / "summary.json").read_text())["agents"]}
    assert agents["dqn"]["run_means"][0] == pytest.approx(float(np.mean(newer["return"].to_numpy())))


def test_report_rebuilds_from_the_stores(study, study_copy):
    (study_copy / "report.md").unlink()
    assert main(["report", str(study_copy)]) == 0
    assert (study_copy / "report.md").read_text() == (study.run_dir / "report.md").read_text().replace(
        str(study.run_dir), str(study_copy)
    )
    summary = json.loads((study_copy / "summary.json").read_text())
    assert {row["agent"] for row in summary["agents"]} == {"random", "rule_based", "ga", *PAPER_LEARNERS}
    assert len(summary["findings"]) == 6


@pytest.mark.slow
def test_a_learner_beyond_the_paper_appears_in_the_benchmark_the_report_and_figure_5(
    study, study_copy, tmp_path, capsys, saved_figures
):
    short_pretraining = replace(study.config.train, demo_dqn=DemoDQNSettings(pretrain_steps=20))
    trained = train(
        replace(study.config, train=short_pretraining),
        ["dqfd"],
        study_copy / "models",
        str(study_copy / "demos"),
        use_ray=False,
        progress=False,
    )
    assert sorted(trained.metrics) == ["dqfd/run-0", "dqfd/run-1"]
    benchmark = ["benchmark", *config_args(CONFIGS), "--models", str(study_copy / "models"), "--no-ray"]
    assert main(benchmark) == 0
    seeds = len(study.config.benchmark_seeds)
    assert capsys.readouterr().out.startswith(f"{2 * seeds} rows written")  # only the new learner's rows
    assert main(["report", str(study_copy)]) == 0
    agents = [row["agent"] for row in json.loads((study_copy / "summary.json").read_text())["agents"]]
    assert "dqfd" in agents and "| dqfd |" in (study_copy / "report.md").read_text()
    assert "| dqfd > dqnrb |" in (study_copy / "report.md").read_text()
    # At equal wall-clock seconds: each run's eval return at its last evaluation by the shorter
    # of the two learners' median training times.
    curves = {
        name: [pq.read_table(p) for p in sorted((study_copy / "models" / name).glob("run-*/learning_curve.parquet"))]
        for name in ("dqfd", "ppobc")
    }
    at = min(np.median([t["wall_s"].to_numpy()[-1] for t in tables]) for tables in curves.values())

    def by_then(table):
        wall, values = table["wall_s"].to_numpy(), table["eval_mean"].to_numpy()
        return values[wall <= at][-1] if (wall <= at).any() else None

    (row,) = json.loads((study_copy / "summary.json").read_text())["training"]["equal_wall_clock"]
    assert row[0] == "dqfd - ppobc" and row[1] == pytest.approx(at)
    expected = {name: [by_then(t) for t in tables] for name, tables in curves.items()}
    late = sum(v is None for values in expected.values() for v in values)
    if late:  # a tiny run's first evaluation can come after the other learner's median training time
        assert row[5] == f"{late} run(s) had no evaluation yet"
    else:
        assert row[2] == pytest.approx(np.mean(expected["dqfd"]))
        assert row[3] == pytest.approx(np.mean(expected["ppobc"]))
        assert row[4] == pytest.approx(row[2] - row[3])
    assert "fig_learning_curves_seconds" in saved_figures
    assert "| dqfd > ppobc |" in (study_copy / "report.md").read_text()
    iqm_axes, mean_axes = saved_figures["fig5_agents"].axes
    for axes in (iqm_axes, mean_axes):
        assert [label.get_text() for label in axes.get_xticklabels()] == agents
    (run_dots,) = mean_axes.collections[-1:]
    assert len(run_dots.get_offsets()) == 2 * len(PAPER_LEARNERS) + 2 + 3  # a dot per run, and per baseline


@pytest.mark.slow
def test_the_ga_runs_with_several_seeds_and_the_report_puts_the_student_s_gap_beside_the_ga_s_spread(study, study_copy):
    config = replace(study.config, benchmark=replace(study.config.benchmark, ga_runs=3))
    first = run_benchmark(config, study_copy / "models", None, use_ray=False, progress=False)
    seeds = list(config.benchmark_seeds)
    short = seeds[: config.benchmark.short_horizon_seeds]
    assert first.rows_written == 3 * (len(seeds) + len(short)) and not first.failed  # only the GA's runs are new
    store = ResultsStore(study_copy / "benchmark")
    table = latest_results(store, BENCHMARK)
    ga_rows = [
        (run, seed, value, fingerprint)
        for agent, run, seed, value, fingerprint in zip(
            *(table[c].to_pylist() for c in ("agent", "run", "seed", "return", "agent_fingerprint")), strict=True
        )
        if agent == "ga"
    ]
    by_run = {(run, seed): value for run, seed, value, _ in ga_rows}
    for k in range(3):  # run k searched with GA seed ga_seed + k, exactly as the GA alone does
        for seed in seeds:
            expected = run_ga(
                seed, config.ga, horizon=config.horizon, seed=config.benchmark.ga_seed + k, params=config.plant
            )
            assert by_run[(k, seed)] == expected.best_return
    assert [by_run[(0, s)] for s in seeds] == [by_run[(None, s)] for s in seeds]  # the single GA is run 0
    assert len({fingerprint for run, _, _, fingerprint in ga_rows if run is not None}) == 3

    build_report(study_copy, config)
    summary = json.loads((study_copy / "summary.json").read_text())
    ga = next(row for row in summary["agents"] if row["agent"] == "ga")
    assert ga["n_runs"] == 3  # the single GA's rows (run None) are not mixed in
    assert ga["run_means"] == pytest.approx([np.mean([by_run[(k, s)] for s in seeds]) for k in range(3)])
    student = summary["student"]
    learners = {row["agent"]: row["mean"] for row in summary["agents"] if row["agent"] in PAPER_LEARNERS}
    best = max(learners, key=learners.get)
    assert student["best_learner"] == best and student["ga_runs"] == 3
    assert student["gap"]["mean_difference"] == pytest.approx(ga["mean"] - learners[best])
    assert student["gap"]["n_runs_a"] == 3
    best_of_runs = np.mean([max(by_run[(k, s)] for k in range(3)) for s in seeds])
    assert student["ga_best_of_runs_mean"] == pytest.approx(best_of_runs)
    assert best_of_runs >= max(ga["run_means"])
    assert "### Where the student stands" in (study_copy / "report.md").read_text()
    again = run_benchmark(config, study_copy / "models", None, use_ray=False, progress=False)
    assert again.rows_written == 0


@pytest.mark.slow
def test_run_trains_the_learners_its_config_plans_and_benchmarks_the_final_seeds_when_asked(tmp_path):
    (tmp_path / "plan.yaml").write_text("learners:\n  ppobc: 2\n  dqn: 1\nfinal_seeds: 900000-900002\n")
    config = load_config([*CONFIGS, str(tmp_path / "plan.yaml")])
    assert config.run_plan() == {"dqn": 1, "ppobc": 2} and list(config.run_plan()) == ["dqn", "ppobc"]
    assert config.run_plan(runs=3) == {"dqn": 3, "ppobc": 3}
    outcome = run_stages(config, tmp_path / "run", final=True, use_ray=False, progress=False)
    models = tmp_path / "run" / "models"
    trained = sorted(str(p.parent.relative_to(models)) for p in models.glob("*/run-*/metrics.json"))
    assert trained == ["bc/run-0", "bc/run-1", "dqn/run-0", "ppobc/run-0", "ppobc/run-1"]  # BC for ppobc's runs
    store = ResultsStore(tmp_path / "run" / "benchmark")
    for study_name, seeds in ((BENCHMARK, set(config.benchmark_seeds)), (FINAL, {900000, 900001, 900002})):
        table = latest_results(store, study_name)
        rows = set(zip(table["agent"].to_pylist(), table["run"].to_pylist(), table["seed"].to_pylist(), strict=True))
        for agent, run in (("dqn", 0), ("ppobc", 0), ("ppobc", 1), ("bc", 1), ("ga", None), ("rule_based", None)):
            assert {(agent, run, seed) for seed in seeds} <= rows, (study_name, agent, run)
    assert not outcome["benchmark"].failed
    report = (tmp_path / "run" / "report.md").read_text()
    assert "## Final test set: 3 seeds that decided nothing" in report
    for name in ("fig5_agents_final", "fig_probability_of_improvement_final"):  # the headline's figures
        assert f"](figures/{name}.png)" in report and (tmp_path / "run" / "figures" / f"{name}.svg").is_file()
    final = json.loads((tmp_path / "run" / "summary.json").read_text())["final"]
    pairs = [(row["a"], row["b"]) for row in final["probability_of_improvement"]]
    assert pairs == [(c["a"], c["b"]) for c in final["comparisons"]] and ("ppobc", "ppo") not in pairs
    again = run_stages(config, tmp_path / "run", final=True, use_ray=False, progress=False)
    assert again["benchmark"].rows_written == 0
    assert sorted(again["training"].skipped) == ["dqn/run-0", "ppobc/run-0", "ppobc/run-1"]  # BC is there


def test_benchmark_seeds_must_be_held_out(study, tmp_path):
    with pytest.raises(UserError, match="must be held out"):
        run_benchmark(
            study.config, study.run_dir / "models", tmp_path / "x", seeds=[study.config.demo_seeds[0]], use_ray=False
        )


@pytest.mark.slow
def test_benchmark_command_on_ray(ray_local, study, tmp_path):
    out = tmp_path / "bench"
    argv = ["benchmark", *config_args(CONFIGS), "--models", str(study.run_dir / "models"), "--seeds", "1-3"]
    assert main([*argv, "--out", str(out)]) == 0
    table = latest_results(ResultsStore(out), BENCHMARK)
    assert set(table["seed"].to_pylist()) == {1, 2, 3} and len(set(table["agent"].to_pylist())) == 8


@pytest.fixture
def other_run(study, tmp_path) -> Path:
    """A second run directory: the baselines and a GA of 2 generations (the study's has 5) on
    three of the study's four benchmark seeds."""
    other = tmp_path / "other"
    config = replace(study.config, ga=replace(study.config.ga, generations=2))
    run_benchmark(config, None, other / "benchmark", [1, 2, 3], use_ray=False, progress=False)
    return other


def _returns(run_dir: Path, agent: str) -> dict[int, float]:
    table = latest_results(ResultsStore(run_dir / "benchmark"), BENCHMARK)
    rows = zip(table["agent"].to_pylist(), table["seed"].to_pylist(), table["return"].to_pylist(), strict=True)
    return {seed: value for name, seed, value in rows if name == agent}


def test_compare_pairs_the_agents_of_two_runs_over_their_common_seeds(study, other_run, tmp_path, capsys):
    out = tmp_path / "compare.json"
    assert main(["compare", str(study.run_dir), str(other_run), "--agents", "ga,rule_based", "--json", str(out)]) == 0
    result = json.loads(out.read_text())
    assert result["study"] == "benchmark" and result["contrasts"] == []
    ga, rule_based = result["agents"]
    a, b = _returns(study.run_dir, "ga"), _returns(other_run, "ga")
    assert ga["agent"] == "ga" and ga["n"] == 3  # seeds 1-3: the ones both runs have
    assert ga["mean_a"] == pytest.approx(np.mean([a[s] for s in (1, 2, 3)]))
    assert ga["mean_b"] == pytest.approx(np.mean([b[s] for s in (1, 2, 3)]))
    assert ga["mean_difference"] == pytest.approx(ga["mean_b"] - ga["mean_a"]) != 0
    assert ga["ci_low"] <= ga["mean_difference"] <= ga["ci_high"]
    # The same agent on the same seeds: a difference of exactly 0 whatever the seeds resampled.
    assert rule_based["mean_difference"] == 0 and rule_based["ci_low"] == rule_based["ci_high"] == 0
    assert rule_based["verdict"] == "no difference"
    assert ga["adjusted_p"] >= ga["p_value"]  # the two rows are one Holm family
    # P(b > a) per seed, ties counting half: one run each, so the seeds' mean of 1, 0.5 or 0.
    wins = [1.0 if b[s] > a[s] else 0.5 if b[s] == a[s] else 0.0 for s in (1, 2, 3)]
    assert ga["probability_b_above_a"] == pytest.approx(np.mean(wins))
    assert ga["probability_ci_low"] <= ga["probability_b_above_a"] <= ga["probability_ci_high"]
    assert rule_based["probability_b_above_a"] == rule_based["probability_ci_low"] == 0.5
    assert "\nga " in capsys.readouterr().out  # a row of the table
    assert main(["compare", str(study.run_dir), str(tmp_path)]) == 2
    assert "no benchmark results" in capsys.readouterr().err
    assert main(["compare", str(study.run_dir), str(other_run), "--agents", "ppobc"]) == 2
    assert "agent 'ppobc' is not benchmarked in" in capsys.readouterr().err


def test_compare_pairs_an_agent_of_one_run_with_another_agent_of_the_other(study, other_run, tmp_path):
    out, improvement = tmp_path / "compare.json", tmp_path / "improvement.svg"
    argv = ["compare", str(study.run_dir), str(other_run), "--agents", "ppobc:ga", "--json", str(out)]
    assert main([*argv, "--improvement-figure", str(improvement)]) == 0
    (row,) = json.loads(out.read_text())["agents"]
    assert row["agent"] == "ppobc:ga" and (row["agent_a"], row["agent_b"]) == ("ppobc", "ga")
    assert row["n"] == 3 and (row["runs_a"], row["runs_b"]) == (2, 1)
    assert "ga (b) &gt; ppobc (a)" in improvement.read_text()  # each side named by its own agent
    ppobc = _all_runs(study.run_dir, "ppobc")
    assert len(ppobc) == 2 * 4  # two runs on the study's four seeds
    per_seed = [np.mean([value for seed, value in ppobc if seed == s]) for s in (1, 2, 3)]
    assert row["mean_a"] == pytest.approx(np.mean(per_seed))  # ppobc's runs averaged on each common seed
    ga = _returns(other_run, "ga")
    assert row["mean_b"] == pytest.approx(np.mean([ga[s] for s in (1, 2, 3)]))


def test_compare_draws_each_learners_curves_under_both_runs_on_one_panel(study, study_copy, tmp_path, capsys):
    from orchestrator.comparison import learning_curves

    ppobc = learning_curves(study.run_dir, "ppobc")
    assert len(ppobc) == 2  # its two runs, in run order
    for k, (steps, values) in enumerate(ppobc):
        table = pq.read_table(study.run_dir / "models" / "ppobc" / f"run-{k}" / "learning_curve.parquet")
        assert steps.tolist() == table["timesteps"].to_pylist() and values.tolist() == table["eval_mean"].to_pylist()
    assert learning_curves(study.run_dir, "ga") == []  # the GA does not train
    # One run fewer in b: its band is over the runs it has.
    shutil.rmtree(study_copy / "models" / "ppobc" / "run-1")
    figure = tmp_path / "curves.svg"
    argv = ["compare", str(study.run_dir), str(study_copy), "--agents", "ppobc,ga,dqn"]
    assert main([*argv, "--curves-figure", str(figure)]) == 0
    drawn = figure.read_text()
    assert f"a: {study.run_dir}" in drawn and f"b: {study_copy}" in drawn
    assert "<!-- ppobc: 2 runs in a, 1 in b -->" in drawn and "<!-- ga" not in drawn  # a panel per learner that trained
    assert f"wrote {figure}" in capsys.readouterr().out
    assert main([*argv[:-1], "ga", "--curves-figure", str(tmp_path / "none.svg")]) == 2
    assert "none of the agents compared (ga) has learning curves in both" in capsys.readouterr().err
    assert not (tmp_path / "none.svg").exists()


@pytest.mark.slow
def test_compare_contrasts_a_difference_between_two_runs_and_plots_them(study, other_run, tmp_path, capsys):
    out, figure = tmp_path / "compare.json", tmp_path / "compare.png"
    argv = ["compare", str(study.run_dir), str(other_run), "--agents", "ga", "--contrast", "ga-rule_based"]
    improvement = tmp_path / "improvement.svg"
    assert main([*argv, "--json", str(out), "--figure", str(figure), "--improvement-figure", str(improvement)]) == 0
    result = json.loads(out.read_text())
    (ga,) = result["agents"]
    assert "ga (b) &gt; ga (a)" in improvement.read_text()  # the pair's row, labelled by run
    in_a, in_b, change = result["contrasts"]
    a, b = _returns(study.run_dir, "ga"), _returns(other_run, "ga")
    rule_based_a, rule_based_b = _returns(study.run_dir, "rule_based"), _returns(other_run, "rule_based")
    assert (in_a["in"], in_b["in"], change["in"]) == ("a", "b", "b - a")
    assert in_a["n"] == 4 and in_b["n"] == change["n"] == 3  # each over the seeds its runs share
    assert in_a["mean_difference"] == pytest.approx(np.mean([a[s] - rule_based_a[s] for s in (1, 2, 3, 4)]))
    assert in_b["mean_difference"] == pytest.approx(np.mean([b[s] - rule_based_b[s] for s in (1, 2, 3)]))
    # The rule-based agent is the same in both runs, so the change of GA - rule-based is the GA's change.
    assert change["mean_difference"] == pytest.approx(ga["mean_difference"])
    assert change["ci_low"] == pytest.approx(ga["ci_low"]) and change["ci_high"] == pytest.approx(ga["ci_high"])
    assert [row["adjusted_p"] >= row["p_value"] for row in (ga, in_a, in_b, change)] == [True] * 4
    assert set(result["summaries"]["a"]) == {"ga", "rule_based"} == set(result["summaries"]["b"])
    assert figure.read_bytes().startswith(b"\x89PNG")
    printed = capsys.readouterr().out
    assert re.search(r"^ga - rule_based +b - a ", printed, re.MULTILINE) and f"wrote {figure}" in printed
    assert main([*argv, "--final"]) == 2
    assert "no final results; run evodemo benchmark --final there first" in capsys.readouterr().err
    assert main(["compare", str(study.run_dir), str(other_run), "--contrast", "ga"]) == 2
    assert "--contrast: 'ga' is not two agents X-Y" in capsys.readouterr().err
    assert main(["compare", str(study.run_dir), str(other_run), "--contrast", "ga-ppobc"]) == 2
    assert "agent 'ppobc' is not benchmarked in" in capsys.readouterr().err


def _run_returns(run_dir: Path, agent: str, run: int) -> dict[int, float]:
    table = latest_results(ResultsStore(run_dir / "benchmark"), BENCHMARK)
    columns = ("agent", "run", "seed", "return")
    rows = zip(*(table[c].to_pylist() for c in columns), strict=True)
    return {seed: value for name, k, seed, value in rows if name == agent and k == run}


def test_compare_with_runs_keeps_only_the_first_runs_of_each_learner(study, study_copy, tmp_path, capsys):
    out, figure = tmp_path / "compare.json", tmp_path / "curves.svg"
    argv = ["compare", str(study.run_dir), str(study_copy), "--agents", "rule_based:dqn,dqn", "--runs", "1"]
    assert main([*argv, "--json", str(out), "--curves-figure", str(figure)]) == 0
    result = json.loads(out.read_text())
    assert result["runs"] == 1
    against_rule_based, itself = result["agents"]
    # dqn's run 0 alone, paired over the seeds with the rule-based agent (which has no runs).
    assert (against_rule_based["runs_a"], against_rule_based["runs_b"]) == (1, 1)
    run_0, rule_based = _run_returns(study.run_dir, "dqn", 0), _returns(study.run_dir, "rule_based")
    assert run_0 != _run_returns(study.run_dir, "dqn", 1)  # so the mean below tells the runs apart
    assert against_rule_based["mean_b"] == pytest.approx(np.mean(list(run_0.values())))
    assert against_rule_based["mean_a"] == pytest.approx(np.mean(list(rule_based.values())))
    assert itself["mean_difference"] == 0 and itself["runs_a"] == 1
    assert "<!-- dqn: 1 runs in a, 1 in b -->" in figure.read_text()  # the curves of run 0 only
    assert "over the first 1 run(s) of each learner" in capsys.readouterr().out
    assert main([*argv[:-1], "0"]) == 2  # refused before anything is read
    assert "argument --runs: expected a number of at least 1, got 0" in capsys.readouterr().err


def test_compare_with_runs_refuses_an_agent_without_any_of_those_runs():
    from orchestrator.comparison import _check_runs

    present = {"rule_based": {None: {1: 0.0}}, "ppobc": {3: {1: 0.0}}}
    _check_runs([("rule_based", "rule_based")], [], 1, ("A", present), ("B", present))  # no runs: kept
    refused = r"--runs 2: agent 'ppobc' of B has no benchmarked run among its first 2; it has runs 3"
    with pytest.raises(UserError, match=refused):
        _check_runs([("rule_based", "ppobc")], [], 2, ("A", present), ("B", present))


def _all_runs(run_dir: Path, agent: str) -> list[tuple[int, float]]:
    table = latest_results(ResultsStore(run_dir / "benchmark"), BENCHMARK)
    rows = zip(table["agent"].to_pylist(), table["seed"].to_pylist(), table["return"].to_pylist(), strict=True)
    return [(seed, value) for name, seed, value in rows if name == agent]


def test_a_failing_run_prints_one_line_and_evodemo_debug_lets_the_traceback_through(tmp_path, monkeypatch, capsys):
    (tmp_path / "a-file").write_text("not a directory")
    argv = ["run", "--config", "configs/quick.yaml", "--out", str(tmp_path / "a-file"), "--no-ray"]
    message = f"--out {str(tmp_path / 'a-file')!r} is a file; give a directory"
    monkeypatch.delenv("EVODEMO_DEBUG", raising=False)
    assert main(argv) == 2
    assert capsys.readouterr().err.strip().splitlines() == [f"error: {message}"]
    monkeypatch.setenv("EVODEMO_DEBUG", "1")
    with pytest.raises(UserError) as raised:  # out of main, so Python prints its traceback
        main(argv)
    assert str(raised.value) == message
    assert raised.traceback[-1].name == "output_directory"  # where it was raised, not where it was caught
    assert (tmp_path / "a-file").read_text() == "not a directory"  # nothing written over it
