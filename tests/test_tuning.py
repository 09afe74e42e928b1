"""Hyperparameter studies: spaces as data, Ray Tune + Optuna, ASHA, resume, best.yaml."""

import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
import yaml

from envs import numerics
from orchestrator.cli import build_parser, main
from orchestrator.config import load_config
from orchestrator.demo_sweep import generate
from orchestrator.errors import UserError
from orchestrator.results_export import export_results
from orchestrator.results_pages import question_7
from orchestrator.results_pages.engine import Studies
from orchestrator.store import DemoStore
from orchestrator.train_runs import load_demonstrations
from orchestrator.tuning import (
    Parameter,
    _costs,
    decode,
    parse_space,
    run_tuning_study,
    selection_outcome,
    study_searcher,
    targets,
    trial_job,
)
from orchestrator.tuning_record import TuningRecord
from workloads.evaluation.run_statistics import VERDICTS, compare_runs_paired
from workloads.learners import registry
from workloads.learners.shared.train_settings import deciding_settings, run_seed
from workloads.run_layout import SELECTION_DIR
from workloads.search.ga import GAConfig, run_ga
from workloads.search.objectives import ga_config_within_budget

GA_QUICK = ["configs/tune-ga-quick.yaml"]
GA_TINY_FILES = [*GA_QUICK, "tests/tiny.yaml", "tests/tune-ga-tiny.yaml"]
"""A GA study whose trials and held-out comparison take seconds."""
GA_TINY = [arg for path in GA_TINY_FILES for arg in ("--config", path)]


def test_shipped_study_configs_have_valid_spaces():
    for target, path in [
        ("ga", "configs/tune-ga.yaml"),
        ("ga", "configs/tune-ga-quick.yaml"),
        ("ppo", "configs/tune-ppo.yaml"),
        ("ppo", "configs/tune-ppo-quick.yaml"),
        ("dqn", "configs/tune-dqn.yaml"),
        ("dqn", "configs/tune-dqn-quick.yaml"),
        ("bcpi", "configs/tune-bcpi.yaml"),
        ("bcpi", "configs/tune-bcpi-quick.yaml"),
        *((target, f"configs/tune-{target}-q7.yaml") for target in ("bc", "dqn", "dqnrb", "ppo", "ppobc")),
    ]:
        parameters = parse_space(target, load_config(path).tune.space)
        assert parameters and {p.distribution for p in parameters} <= {
            "uniform",
            "loguniform",
            "int",
            "int_log",
            "categorical",
        }


@pytest.mark.parametrize(
    "target, space, message",
    [
        ("ga", {}, "the search space is empty"),
        ("ga", {"popsize": {"distribution": "int", "low": 1, "high": 5}}, "tune.space.popsize: not a parameter of ga"),
        ("ppo", {"learning_rate": {"distribution": "loguniform", "low": 0, "high": 1}}, "needs low > 0"),
        ("ppo", {"gamma": {"distribution": "uniform", "low": 0.99, "high": 0.9}}, "needs numbers low < high"),
        ("ga", {"elitism": {"distribution": "int", "low": 0.5, "high": 3}}, "whole-number bounds"),
        ("ga", {"mutation": {"distribution": "categorical"}}, "needs a non-empty list of choices"),
        ("ga", {"elitism": {"distribution": "normal", "low": 0, "high": 3}}, "'normal' is not one of"),
        ("ppobc", {"pi_arch": {"distribution": "categorical", "choices": [[64]]}}, "not a parameter of ppobc"),
        ("dqn", {"horizon_as_termination": {"distribution": "categorical", "choices": [True]}}, "not a parameter"),
        ("sac", {"x": {}}, "unknown tuning target 'sac'"),
    ],
)
def test_bad_spaces_are_refused_naming_the_field(target, space, message):
    with pytest.raises(UserError, match=message.replace("(", r"\(")):
        parse_space(target, space)


def test_a_network_width_is_searched_as_the_index_of_its_choice():
    (width,) = parse_space("ppo", {"pi_arch": {"distribution": "categorical", "choices": [[32, 32], [256, 256]]}})
    assert width.encoded
    assert width.to_tune().categories == [0, 1]
    assert decode([width], {"pi_arch": 1}) == {"pi_arch": [256, 256]}
    scalar = Parameter("n_steps", "categorical", choices=(256, 512))
    assert not scalar.encoded and scalar.to_tune().categories == [256, 512]
    assert decode([scalar], {"n_steps": np.int64(512)}) == {"n_steps": 512}


def test_a_trial_is_evaluated_on_the_tuning_seeds_not_the_eval_seeds(tmp_path):
    config = load_config(["configs/quick.yaml", "tests/tiny.yaml", "tests/tune-tiny.yaml"])
    job = trial_job(config, tmp_path, config.train, 0)
    assert job.eval_seeds == config.tuning_seeds
    assert not set(job.eval_seeds) & set(config.eval_seeds)
    assert job.budget == config.tune.timesteps


def test_the_selection_takes_the_best_mean_of_new_runs_and_measures_the_flattering():
    selection = [
        {"trial_id": "lucky", "run": 0, "seed": 0, "score": 30.0},
        {"trial_id": "steady", "run": 0, "seed": 0, "score": 25.0},
        {"trial_id": "lucky", "run": 1, "seed": 7, "score": 20.0},
        {"trial_id": "lucky", "run": 2, "seed": 8, "score": 22.0},
        {"trial_id": "steady", "run": 1, "seed": 7, "score": 24.0},
        {"trial_id": "steady", "run": 2, "seed": 8, "score": 26.0},
    ]
    outcome = selection_outcome([], selection)
    assert outcome["trial_id"] == "steady" and outcome["mean"] == 25.0 and outcome["runs"] == 2
    assert outcome["best_single_trial"] == "lucky"
    assert outcome["flattering"] == pytest.approx(30.0 - 21.0)


def test_a_studys_trial_seconds_count_the_trials_stopped_early_too():
    """summary.json's trials_wall_s is Ray's seconds of every trial, as the pages count them
    (orchestrator.tuning_record); the trainers' seconds and the share not training count every
    trial that reports them, a trial stopped early too (one recorded before reports none)."""
    nan = float("nan")
    rows = [
        {"status": "finished", "wall_s": 136.5, "train_s": 136.7, "compile_s": 0.0},
        {"status": "stopped early", "wall_s": 20.0, "train_s": 19.0, "compile_s": 5.0},
        {"status": "stopped early", "wall_s": 77.6, "train_s": nan, "compile_s": nan},
        {"status": "stopped early", "wall_s": 50.8, "train_s": nan, "compile_s": nan},
    ]
    costs = _costs(rows)
    assert costs["trials_wall_s"] == pytest.approx(284.9) and costs["trials_train_s"] == pytest.approx(155.7)
    # Timed a little longer than Ray's clock: no overhead, not < 0; the stopped trial's 6 s of 20 not training.
    assert costs["overhead_share_max"] == pytest.approx(0.3) and costs["overhead_share_median"] == pytest.approx(0.15)
    record = TuningRecord(Path("study"), {}, rows, [])
    assert record.costs()["training_s"] == pytest.approx(136.7 + 14.0)
    assert record.costs()["overhead_share_median"] == pytest.approx(0.15)


def test_a_run_recorded_before_max_grad_norm_existed_reads_as_trained_with_its_default():
    today = {"timesteps": 1000, "ppo": {"learning_rate": 3e-4, "max_grad_norm": 0.5}}
    before = {"timesteps": 1000, "ppo": {"learning_rate": 3e-4}}
    assert deciding_settings(before, "ppo") == deciding_settings(today, "ppo")
    assert deciding_settings({**today, "ppo": {"max_grad_norm": 0.9}}, "ppo") != deciding_settings(before, "ppo")


def test_a_bigger_population_is_not_a_free_win():
    assert ga_config_within_budget(GAConfig(), {"population_size": 50}, 2600).generations == 51
    assert ga_config_within_budget(GAConfig(), {"population_size": 200}, 2600).evaluations <= 2600
    assert ga_config_within_budget(GAConfig(), {"generations": 5}, 2600).generations == 5
    with pytest.raises(ValueError, match="exceeds the budget"):
        ga_config_within_budget(GAConfig(), {"population_size": 3000}, 2600)


def _suggested(config, finish_newest_first: bool, trials: int = 16) -> list[dict]:
    """What the study's searcher suggests over `trials` trials run two at a time, each scored
    by a fixed function of its settings, when a free slot is filled as soon as one trial ends
    and the trials end oldest first or newest first (as their durations decide in a study)."""
    space = {p.name: p.to_tune() for p in parse_space("ga", config.tune.space)}
    searcher = study_searcher(config, 2)
    searcher.set_search_properties("score", "max", space)
    asked, running = [], []
    while len(asked) < trials:
        while len(running) < 2 and len(asked) < trials:
            settings = searcher.suggest(f"trial-{len(asked)}")
            if settings is None:  # the searcher waits for the running trials
                break
            running.append((f"trial-{len(asked)}", settings))
            asked.append(settings)
        trial, settings = running.pop(-1 if finish_newest_first else 0)
        score = settings["population_size"] / 100 - abs(np.log(settings["mutation_rate"] / 0.05)) + settings["elitism"]
        searcher.on_trial_complete(trial, {"score": score})
    return asked


def test_what_a_study_suggests_does_not_depend_on_which_trial_finished_first():
    # TPE samples its first ten trials at random (its seed decides them); from then on it
    # models the finished trials, so a study that asked whenever a slot freed would model
    # other trials when they end in another order.
    config = load_config(GA_QUICK)
    oldest_first = _suggested(config, finish_newest_first=False)
    assert _suggested(config, finish_newest_first=True) == oldest_first
    assert _suggested(replace(config, tune=replace(config.tune, seed=1)), False) != oldest_first


def test_tune_ga_writes_a_best_config_that_evodemo_uses_and_a_held_out_comparison(
    ray_local, tmp_path, capsys, saved_figures
):
    out = tmp_path / "study"
    argv = ["tune", "ga", *GA_TINY, "--trials", "4"]
    assert main([*argv, "--concurrency", "2", "--out", str(out)]) == 0
    summary = json.loads((out / "summary.json").read_text())
    config = load_config(GA_TINY_FILES)
    assert summary["trials"] == 4 and summary["statuses"] == {"finished": 4}
    trials = pq.read_table(out / "trials.parquet").to_pylist()
    assert {"param_population_size", "param_mutation_rate", "score", "status", "wall_s"} <= set(trials[0])
    assert summary["best_score"] == max(t["score"] for t in trials)
    assert summary["rule_based_score"] < summary["best_score"]
    best = yaml.safe_load((out / "best.yaml").read_text())
    assert set(best) == {"ga"} and best["ga"]["population_size"] == summary["best"]["population_size"]
    merged = load_config(["configs/quick.yaml", out / "best.yaml"])
    assert (
        merged.ga.population_size
        == best["ga"]["population_size"]
        != load_config("configs/quick.yaml").ga.population_size
    )
    assert merged.ga.evaluations <= config.tune.evaluations_per_seed
    assert merged.demo_settings_id() != load_config("configs/quick.yaml").demo_settings_id()

    # held_out.json: the tuned and the paper's GA at the same budget on the benchmark seeds, paired.
    held_out = json.loads((out / "held_out.json").read_text())
    seeds = list(config.benchmark_seeds)
    tuned = [run_ga(s, merged.ga, horizon=config.horizon).best_return for s in seeds]
    paper = [run_ga(s, GAConfig(), horizon=config.horizon).best_return for s in seeds]
    assert (held_out["seeds"], held_out["budget"]) == (len(seeds), config.tune.evaluations_per_seed)
    assert held_out["tuned_mean"] == pytest.approx(np.mean(tuned))
    assert held_out["paper_mean"] == pytest.approx(np.mean(paper))
    assert held_out["mean_difference"] == pytest.approx(np.mean(tuned) - np.mean(paper))
    assert held_out["ci_low"] <= held_out["mean_difference"] <= held_out["ci_high"]
    # tested as the report tests its claims: one run a side, bootstrapped over the paired seeds
    bench = config.benchmark
    expected = compare_runs_paired(
        "tuned GA > paper GA",
        "tuned",
        "paper",
        tuned,
        paper,
        samples=bench.bootstrap_samples,
        confidence=bench.confidence,
    )
    assert (held_out["n_runs_a"], held_out["n_runs_b"], held_out["n_seeds"]) == (1, 1, len(seeds))
    assert (held_out["ci_low"], held_out["ci_high"], held_out["p_value"]) == pytest.approx(
        (expected.ci_low, expected.ci_high, expected.p_value)
    )
    assert held_out["verdict"] == expected.verdict and held_out["verdict"] in VERDICTS
    assert f"-> {out}/held_out.json" in capsys.readouterr().out

    history = saved_figures["optimisation_history"].axes[0]
    trial_points, best_so_far = history.lines
    assert list(trial_points.get_ydata()) == [t["score"] for t in trials]  # one point per trial, in order
    assert best_so_far.get_ydata()[-1] == summary["best_score"]
    assert history.get_xlabel() == "trial (in order of completion)" and history.get_ylabel() == "objective"
    importance = saved_figures["parameter_importance"].axes[0]
    bars = {
        label.get_text(): bar.get_width()
        for label, bar in zip(importance.get_yticklabels(), importance.patches, strict=True)
    }
    assert bars == pytest.approx(summary["parameter_importance"])
    assert set(bars) == set(config.tune.space)
    for name in ("optimisation_history", "parameter_importance"):
        assert (out / f"{name}.png").read_bytes()[:4] == b"\x89PNG"

    # Its results folder (evodemo export) keeps the records and gives the teachers page's table.
    from orchestrator.results_pages import TABLES, Studies

    results = tmp_path / "results"
    assert main(["export", str(out), "--out", str(results / "tune-ga")]) == 0
    assert sorted(p.name for p in (results / "tune-ga").iterdir()) == [
        "best.yaml",
        "export.json",
        "held_out.json",
        "summary.json",
        "trials.parquet",
    ]
    header, rows = TABLES["tuned-ga"].build(Studies(results, figures=False))
    assert [row[0] for row in rows] == ["paper", "tuned"]
    assert rows[1][header.index("population")] == str(summary["best"]["population_size"])
    assert rows[1][-1].startswith(f"{held_out['mean_difference']:+.2f} [") and rows[1][-1].endswith(held_out["verdict"])
    capsys.readouterr()
    assert main(["report", str(results / "tune-ga")]) == 2  # a GA study: nothing to report as a study
    assert "the results folder of a tuning study" in capsys.readouterr().err


def test_learner_study_with_asha_stops_a_trial_early(ray_local, tmp_path):
    config = load_config(["configs/quick.yaml", "tests/tiny.yaml", "tests/tune-tiny.yaml"])
    summary = run_tuning_study("dqn", config, tmp_path / "study")
    assert summary["trials"] == 5
    trials = pq.read_table(tmp_path / "study" / "trials.parquet").to_pylist()
    stopped = [t for t in trials if t["status"] == "stopped early"]
    assert stopped, summary["statuses"]
    # What was trained, on disk: a stopped trial's training never finished, a finished one's did.
    trial_dirs = [d for d in (tmp_path / "study" / "ray_tune" / "study").iterdir() if d.is_dir()]
    for trial in trials:
        (trial_dir,) = [d for d in trial_dirs if trial["trial_id"] in d.name]
        assert (trial_dir / "dqn" / "metrics.json").is_file() == (trial["status"] == "finished"), trial
        # Every trial says how long its trainer took, a stopped one too (SB3 compiles nothing).
        assert trial["train_s"] > 0 and trial["compile_s"] == 0.0 and trial["setup_s"] >= 0, trial
    # Trials run in the worker process of a trial before them (its imports done).
    processes = {json.loads((d / "result.json").read_text().splitlines()[-1])["pid"] for d in trial_dirs}
    assert len(processes) < len(trials), processes
    best = yaml.safe_load((tmp_path / "study" / "best.yaml").read_text())["train"]["dqn"]
    assert set(best) == {"learning_rate", "exploration_fraction"}
    # The finished trials trained again with one new seed; the best new mean decides.
    finished = {t["trial_id"]: t for t in trials if t["status"] == "finished"}
    selection = pq.read_table(tmp_path / "study" / "selection.parquet").to_pylist()
    assert {(r["trial_id"], r["run"]) for r in selection} == {(t, k) for t in finished for k in (0, 1)}
    assert all(r["seed"] == run_seed(config.train.seed, r["run"]) for r in selection)
    assert {r["trial_id"]: r["score"] for r in selection if r["run"] == 0} == {
        t: row["score"] for t, row in finished.items()
    }
    new = {r["trial_id"]: r["score"] for r in selection if r["run"] == 1}
    for trial_id, score in new.items():
        metrics = json.loads(
            (tmp_path / "study" / "selection" / trial_id / "dqn" / "run-1" / "metrics.json").read_text()
        )
        assert metrics["kept_eval_return"] == score
        (seconds,) = [r["wall_s"] for r in selection if r["trial_id"] == trial_id and r["run"] == 1]
        assert seconds == metrics["wall_s"] > 0
    chosen = summary["selection"]
    assert new[chosen["trial_id"]] == max(new.values()) == chosen["mean"]
    assert best == {
        "learning_rate": finished[chosen["trial_id"]]["param_learning_rate"],
        "exploration_fraction": finished[chosen["trial_id"]]["param_exploration_fraction"],
    }
    single = max(finished.values(), key=lambda t: t["score"])
    assert chosen["flattering"] == pytest.approx(single["score"] - new[single["trial_id"]])
    # What the pages read of the study.
    record = TuningRecord.read(tmp_path / "study")
    assert record.target == "dqn" and record.settings() == ["learning_rate", "exploration_fraction"]
    assert record.chosen()["trial_id"] == chosen["trial_id"] and record.chosen()["mean"] == chosen["mean"]
    assert len(record.scores("finished")) == len(finished) and len(record.scores("stopped early")) == len(stopped)
    assert record.flattering()[2] == chosen["flattering"]
    costs = record.costs()
    # Every trial's training (a stopped one's too) fits in the study's worker seconds.
    assert 0 < costs["training_s"] < summary["concurrency"] * costs["fit_wall_s"]
    assert costs["selection_s"] == pytest.approx(sum(r["wall_s"] for r in selection if r["run"] == 1))
    # Exported as question 7 reads it, the study fills its learner's row of the tuning table;
    # a selection recorded before it held its runs' seconds gains them from the runs' metrics.
    untimed = pq.read_table(tmp_path / "study" / "selection.parquet").drop_columns(["wall_s"])
    pq.write_table(untimed, tmp_path / "study" / "selection.parquet")
    export_results(tmp_path / "study", tmp_path / "results" / question_7.study_folder("dqn"))
    exported = pq.read_table(tmp_path / "results" / question_7.study_folder("dqn") / "selection.parquet")
    assert exported.to_pandas().equals(
        pq.read_table(tmp_path / "study" / "selection.parquet")
        .to_pandas()
        .assign(wall_s=[r["wall_s"] for r in selection])
    )  # NaN where a row is a trial itself, whose seconds are in trials.parquet
    studies = Studies(tmp_path / "results", figures=False)
    try:
        header, rows = next(t for t in question_7.TABLES if t.name == "question-7-tuning").build(studies)
    finally:
        studies.close()
    row = dict(zip(header, next(r for r in rows if r[0] == "dqn"), strict=True))
    assert row["trials"] == f"5 ({len(finished)} whole budget, {len(stopped)} stopped early)"
    assert row["chosen trial"] == f"`{chosen['trial_id']}`"
    assert row["flattering"] == f"{chosen['flattering']:+.2f}"
    assert all(r[1] == "not exported yet" for r in rows if r[0] != "dqn")


def test_the_command_line_offers_every_tuning_target():
    assert targets() == ["ga", "bc", "dqn", "dqnrb", "ppo", "ppobc", "bcpi"]
    with pytest.raises(UserError, match="invalid choice: 'dqfd'"):
        build_parser().parse_args(["tune", "dqfd", "--config", "configs/quick.yaml"])


def test_a_bcpi_study_trains_its_bc_policy_once_and_tunes_bcpi_settings(ray_local, tmp_path):
    config = load_config(["configs/quick.yaml", "tests/tiny.yaml", "configs/tune-bcpi-quick.yaml"])
    config = replace(config, tune=replace(config.tune, trials=2, timesteps=6000, grace_period=6000))
    store = tmp_path / "demos"
    generate(config, DemoStore(store, create=True), use_ray=False, progress=False)
    demonstrations = load_demonstrations(config, str(store))[0]
    summary = run_tuning_study("bcpi", config, tmp_path / "study", demonstrations=demonstrations)
    assert summary["statuses"] == {"finished": 2}
    assert (tmp_path / "study" / "bc" / "run-0" / "metrics.json").is_file()
    trained = [p.parent.name for p in (tmp_path / "study" / "ray_tune").rglob("metrics.json")]
    assert trained == ["bcpi", "bcpi"]
    best = yaml.safe_load((tmp_path / "study" / "best.yaml").read_text())
    assert set(best["train"]["bcpi"]) == {"seeds_per_iteration", "branches_per_episode", "learning_rate"}
    merged = load_config(["configs/quick.yaml", tmp_path / "study" / "best.yaml"])
    assert merged.train.bcpi.seeds_per_iteration == summary["best"]["seeds_per_iteration"]


def tiny_configs(study: Path) -> list[str]:
    """The --config arguments of a tiny study: the quick config, the suite's tiny budgets, `study`."""
    return ["--config", "configs/quick.yaml", "--config", "tests/tiny.yaml", "--config", str(study)]


@pytest.mark.parametrize("target", ["bc", "dqnrb", "ppo", "ppobc"])
def test_a_learner_target_runs_a_one_trial_study_from_the_command_line(target, ray_local, tmp_path, tiny_bc_run):
    one_trial = {"trials": 1, "concurrency": 1, "timesteps": 600, "eval_freq": 300, "grace_period": 300}
    space = {"learning_rate": {"distribution": "loguniform", "low": 1e-4, "high": 1e-3}}
    (tmp_path / "one-trial.yaml").write_text(yaml.safe_dump({"tune": {**one_trial, "space": space}}))
    out = tmp_path / "study"
    configs = tiny_configs(tmp_path / "one-trial.yaml")
    assert main(["tune", target, *configs, "--store", str(tiny_bc_run / "demos"), "--out", str(out)]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["statuses"] == {"finished": 1}
    (trained,) = (out / "ray_tune").rglob("metrics.json")
    metrics = json.loads(trained.read_text())
    assert metrics["learner"] == target and summary["best_score"] == metrics["kept_eval_return"]
    section = registry.get(target).section
    best = yaml.safe_load((out / "best.yaml").read_text())
    assert best == {"train": {section: {"learning_rate": summary["best"]["learning_rate"]}}}
    merged = load_config(["configs/quick.yaml", out / "best.yaml"])
    assert merged.train.section(section).learning_rate == summary["best"]["learning_rate"]
    assert (out / "bc" / "run-0" / "metrics.json").is_file() == registry.get(target).starts_from_bc


PORTABLE_ONE_TRIAL = {
    "train": {"numerics": "portable"},
    "tune": {
        "trials": 1,
        "concurrency": 1,
        "timesteps": 600,
        "eval_freq": 300,
        "grace_period": 300,
        "select_top": 1,
        "select_runs": 1,
        "space": {"learning_rate": {"distribution": "loguniform", "low": 1e-4, "high": 1e-3}},
    },
}
"""A one-trial DQN study (stable-baselines3, torch) under portable numerics, its trial trained
again once with a new seed (the selection step)."""


@pytest.mark.cluster
@pytest.mark.slow
def test_a_portable_study_trains_its_trials_and_their_retraining_on_workers_under_portable_numerics(tmp_path):
    """In a new process, as `evodemo tune` runs: its local Ray's workers start with the portable
    environment, so a trial's torch loads pinned (on a CPU with AVX-512 it would report AVX512),
    and so does the run that trains the best trial again (a Ray task, not a Ray Tune trial)."""
    (tmp_path / "portable.yaml").write_text(yaml.safe_dump(PORTABLE_ONE_TRIAL))
    out = tmp_path / "study"
    ray_files = tempfile.mkdtemp(prefix="ray-", dir="/tmp")  # short: Ray's socket paths have a limit
    env = {
        key: value for key, value in os.environ.items() if key not in (numerics.ENV_VAR, *numerics.PORTABLE_TORCH_ENV)
    }
    env |= {"RAY_TMPDIR": ray_files, "PYTHONPATH": str(Path.cwd())}
    configs = tiny_configs(tmp_path / "portable.yaml")
    try:
        done = subprocess.run(
            [sys.executable, "-m", "orchestrator.cli", "tune", "dqn", *configs, "--out", str(out)],
            env=env,
            capture_output=True,
            text=True,
            timeout=900,
        )
    finally:
        shutil.rmtree(ray_files, ignore_errors=True)
    assert done.returncode == 0, done.stderr[-3000:]

    (trained,) = (out / "ray_tune").rglob("metrics.json")
    (retrained,) = (out / SELECTION_DIR).rglob("metrics.json")
    for run in (trained, retrained):
        record = json.loads(run.read_text())["numerics"]
        assert record["setting"] == "portable" and record["torch_cpu_capability"] == "AVX2", run
        assert record["environment"].items() >= numerics.PORTABLE_TORCH_ENV.items(), run
    assert pq.read_table(out / "selection.parquet").column("run").to_pylist() == [0, 1]


def test_a_portable_study_is_refused_on_a_ray_this_process_started_without_its_environment(ray_local, tmp_path):
    config = load_config(["configs/quick.yaml", "tests/tiny.yaml"])
    space = PORTABLE_ONE_TRIAL["tune"]["space"]
    config = replace(config, train=replace(config.train, numerics="portable"), tune=replace(config.tune, space=space))

    with pytest.raises(UserError, match="does not start its workers with ATEN_CPU_CAPABILITY, EVODEMO_NUMERICS"):
        run_tuning_study("dqn", config, tmp_path / "study")
    assert not (tmp_path / "study" / "ray_tune").exists()


# Run in a child process: `evodemo ARGV` whose GA trials each leave a marker (run number, trial
# id, PID) in MARKERS when they start; the HOLD-th trial run to start then waits (0: none waits).
MARKED_TRIALS = """
import sys
import orchestrator.tuning as tuning
markers, hold = sys.argv[1], int(sys.argv[2])

def ga_trial(params, config):
    import os, time
    from pathlib import Path
    from ray import tune
    import orchestrator.tuning  # in a trial's process: the real module
    run = len(list(Path(markers).iterdir())) + 1
    (Path(markers) / f"{run}-{tune.get_context().get_trial_id()}-{os.getpid()}").touch()
    if run == hold:
        time.sleep(600)
    return orchestrator.tuning._ga_trial(params, config)

tuning._ga_trial = ga_trial
from orchestrator.cli import main
sys.exit(main(sys.argv[3:]))
"""


def _trial_runs(markers: Path) -> list[tuple[int, str, int]]:
    """(run number, trial id, PID) of every trial run that started, in order."""
    found = [path.name.split("-", 1) for path in markers.iterdir()]
    return sorted((int(run), rest.rsplit("-", 1)[0], int(rest.rsplit("-", 1)[1])) for run, rest in found)


@pytest.mark.cluster
@pytest.mark.slow
def test_an_interrupted_study_resumes_without_rerunning_finished_trials(tmp_path):
    out, markers = tmp_path / "study", tmp_path / "trial-runs"
    markers.mkdir()
    tune = ["tune", "ga", *GA_TINY, "--trials", "4", "--concurrency", "1"]
    command = [sys.executable, "-c", MARKED_TRIALS, str(markers)]
    with open(tmp_path / "first.log", "w") as log:
        first = subprocess.Popen(
            [*command, "3", *tune, "--out", str(out)], stdout=log, stderr=subprocess.STDOUT, start_new_session=True
        )
    study = out / "ray_tune" / "study"
    deadline = time.time() + 300
    # Two trials reported (a GA trial reports once, when done); the third started and waits.
    while len(_reported_trials(study)) < 2 or len(_trial_runs(markers)) < 3:
        assert first.poll() is None, (tmp_path / "first.log").read_text()[-2000:]
        assert time.time() < deadline, (tmp_path / "first.log").read_text()[-2000:]
        time.sleep(0.05)
    # Ray writes experiment_state-*.json in place: a kill in the middle of that write leaves a
    # study no resume can restore (evodemo says so in one line). Frozen first, so that the
    # state checked complete is the state the kill leaves.
    while True:
        os.killpg(first.pid, signal.SIGSTOP)
        if _complete_state(study):
            break
        os.killpg(first.pid, signal.SIGCONT)
        assert time.time() < deadline, "the study's experiment state never read complete"
        time.sleep(0.2)
    os.killpg(first.pid, signal.SIGKILL)
    first.wait(timeout=30)
    finished_before = _reported_trials(study)
    runs_before = _trial_runs(markers)
    assert len(finished_before) == 2 and len(runs_before) == 3
    resumed = subprocess.run(
        [*command, "0", *tune, "--out", str(out), "--resume"], capture_output=True, text=True, timeout=600
    )
    assert resumed.returncode == 0, resumed.stderr[-3000:]

    trials = pq.read_table(out / "trials.parquet").to_pylist()
    assert len(trials) == 4 and len({t["trial_id"] for t in trials}) == 4
    runs = _trial_runs(markers)
    runs_of = {trial: [run for run, t, _ in runs if t == trial] for trial in {t["trial_id"] for t in trials}}
    done_before = {reports[-1]["trial_id"] for reports in finished_before.values()}
    interrupted = runs_before[2][1]
    assert done_before == {trial for _, trial, _ in runs_before[:2]}  # the first two runs finished
    assert all(runs_of[trial] == [run] for run, trial, _ in runs_before[:2])  # and did not run again
    assert len(runs_of[interrupted]) == 2  # the trial killed mid-run ran again
    assert sorted(len(r) for r in runs_of.values()) == [1, 1, 1, 2]  # the fourth ran once, after the resume
    pids_before = {pid for _, _, pid in runs_before}
    assert pids_before.isdisjoint(pid for _, _, pid in runs[3:])  # in the new Ray's processes
    after = _reported_trials(study)
    assert all(after[directory] == reports for directory, reports in finished_before.items())  # nothing new


@pytest.mark.cluster
@pytest.mark.slow
def test_a_study_stopped_with_ctrl_c_writes_nothing_of_its_part_and_says_to_resume(tmp_path):
    out, markers = tmp_path / "study", tmp_path / "trial-runs"
    markers.mkdir()
    tune = ["tune", "ga", "--config", GA_QUICK[0], "--config", "tests/tiny.yaml", "--trials", "3", "--concurrency", "1"]
    first = subprocess.Popen(
        [sys.executable, "-c", MARKED_TRIALS, str(markers), "2", *tune, "--out", str(out)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    deadline = time.time() + 300
    while len(_reported_trials(out / "ray_tune" / "study")) < 1 or len(_trial_runs(markers)) < 2:
        assert first.poll() is None, first.stderr.read()[-2000:]
        assert time.time() < deadline, "the study never reached its second trial"
        time.sleep(0.05)
    os.kill(first.pid, signal.SIGINT)  # Ctrl-C: Ray Tune saves the study and returns its trials so far
    try:
        _, stderr = first.communicate(timeout=120)
    finally:
        if first.poll() is None:
            os.killpg(first.pid, signal.SIGKILL)
    assert first.returncode == 130, stderr[-2000:]
    assert "of 3 trials ended, nothing selected or written" in stderr and "--resume" in stderr
    assert not [name for name in ("summary.json", "best.yaml", "trials.parquet") if (out / name).exists()]


def _complete_state(study: Path) -> bool:
    """Ray's newest experiment state file of the study reads as JSON."""
    states = sorted(study.glob("experiment_state-*.json"))
    try:
        return bool(states) and isinstance(json.loads(states[-1].read_text()), dict)
    except (OSError, ValueError):
        return False


def test_a_study_whose_state_was_cut_by_a_kill_is_refused_in_one_line(tmp_path, capsys):
    study = tmp_path / "study" / "ray_tune" / "study"
    study.mkdir(parents=True)
    (study / "tuner.pkl").write_bytes(b"")
    (study / "experiment_state-2026-12-13_18-25-45.json").write_text("")
    argv = ["tune", "ga", "--config", GA_QUICK[0], "--config", "tests/tiny.yaml", "--out", str(tmp_path / "study")]
    assert main([*argv, "--resume"]) == 2
    error = capsys.readouterr().err.strip()
    assert "experiment_state-2026-12-13_18-25-45.json is incomplete" in error and len(error.splitlines()) == 1


def _reported_trials(study) -> dict[str, list[dict]]:
    """Trial directory -> the results it reported (result.json lines), of the trials that reported."""
    results = {}
    for path in study.glob("*/result.json"):
        lines = [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
        if lines:
            results[path.parent.name] = lines
    return results


def _finished_study(folder: Path, target: str, section: str, best: dict) -> Path:
    folder.mkdir(parents=True)
    summary = {
        "target": target,
        "trials": 64,
        "best_score": 25.0,
        "selection": {"trial_id": "t1", "mean": 24.5, "runs": 3},
    }
    (folder / "summary.json").write_text(json.dumps(summary))
    (folder / "best.yaml").write_text(yaml.safe_dump({"train": {section: best}}))
    return folder


def test_config_tuned_prints_learner_settings_that_a_study_merges(tmp_path, capsys):
    ppo = _finished_study(tmp_path / "tune-ppo", "ppo", "ppo", {"learning_rate": 0.001, "pi_arch": [64, 64]})
    ppobc = _finished_study(tmp_path / "tune-ppobc", "ppobc", "ppo", {"n_epochs": 5})
    assert main(["config", "tuned", f"ppo={ppo}", f"ppobc={ppobc}"]) == 0
    fragment = tmp_path / "tuned.yaml"
    fragment.write_text(capsys.readouterr().out)
    config = load_config(["configs/paper.yaml", fragment])
    assert config.train_for("ppo").ppo.pi_arch == (64, 64) and config.train_for("ppo").ppo.learning_rate == 0.001
    assert config.train_for("ppobc").ppo.n_epochs == 5 and config.train_for("ppobc").ppo.pi_arch == (32, 32)
    assert "trial t1, mean 24.50 over 3 new runs" in fragment.read_text()


def test_config_tuned_refuses_a_study_of_another_learner(tmp_path, capsys):
    ppo = _finished_study(tmp_path / "tune-ppo", "ppo", "ppo", {"learning_rate": 0.001})
    assert main(["config", "tuned", f"dqn={ppo}"]) == 2
    assert "a study of 'ppo', not of 'dqn'" in capsys.readouterr().err


def test_no_final_seed_enters_tuning_selection_or_keep_best_in_any_shipped_config():
    """Every study and tuning config of the repository, merged over the paper's as they are run:
    the final seeds are disjoint from the tuning seeds (trials and their re-training evaluate and
    keep their best there) and from the eval seeds (the study's keep-best)."""
    shipped = sorted(Path("configs").glob("*.yaml")) + sorted(Path("results").glob("*/config.yaml"))
    assert len(shipped) > 10
    for path in shipped:
        config = load_config(["configs/paper.yaml", path])
        final = set(config.final_seeds)
        for name in ("tuning_seeds", "eval_seeds", "train_seeds", "demo_seeds", "benchmark_seeds"):
            assert not final & set(getattr(config, name)), (path, name)
        assert trial_job(config, Path("unused"), config.train, 1).eval_seeds == config.tuning_seeds
