"""Replicates: independent training runs of every learner, their seeds, their layout, what
they train on, and what the benchmark refuses."""

import json
import shutil
from dataclasses import replace
from pathlib import Path

import pytest

import envs.env
import envs.lockstep
import workloads.learners.torch_only.bcpi as bcpi_module
from orchestrator.benchmark_runs import BENCHMARK, latest_results, run_benchmark
from orchestrator.cli import main
from orchestrator.config import load_config
from orchestrator.errors import UserError
from orchestrator.store import ResultsStore
from orchestrator.train_runs import _Display, train
from workloads.learners import registry
from workloads.learners.sb3.demo_dqn import DemoDQNSettings
from workloads.learners.shared.train_settings import run_seed
from workloads.learners.torch_only.bcpi import BCPISettings
from workloads.run_layout import run_path

TINY = load_config(["configs/quick.yaml", "tests/tiny.yaml"])
ROOT = Path(__file__).resolve().parent.parent
QUICK = str(ROOT / "configs" / "quick.yaml")


def test_each_run_has_its_own_seed_derived_from_the_study_seed():
    seeds = [run_seed(0, k) for k in range(5)]
    assert seeds[0] == 0 and len(set(seeds)) == 5
    assert [run_seed(0, k) for k in range(5)] == seeds
    assert run_seed(1, 1) != run_seed(0, 1)


@pytest.mark.slow
def test_runs_are_trained_into_their_own_directories_and_a_rerun_with_more_trains_only_the_new(tmp_path, tiny_bc_run):
    store = str(tiny_bc_run / "demos")
    first = train(TINY, ["bc"], tmp_path, store, runs=2, use_ray=False, progress=False)
    assert sorted(first.metrics) == ["bc/run-0", "bc/run-1"]
    recorded = [json.loads((run_path(tmp_path, "bc", k) / "metrics.json").read_text()) for k in range(2)]
    assert [m["run"] for m in recorded] == [0, 1]
    assert [m["seed"] for m in recorded] == [run_seed(TINY.train.seed, 0), run_seed(TINY.train.seed, 1)]
    assert (run_path(tmp_path, "bc", 0) / "bc_policy.pt").read_bytes() != (
        run_path(tmp_path, "bc", 1) / "bc_policy.pt"
    ).read_bytes()
    more = train(TINY, ["bc"], tmp_path, store, runs=3, use_ray=False, progress=False)
    assert sorted(more.skipped) == ["bc/run-0", "bc/run-1"] and list(more.metrics) == ["bc/run-2"]


@pytest.mark.slow
def test_run_k_of_a_learner_that_starts_from_bc_starts_from_bc_run_k(tmp_path, tiny_bc_run):
    config = replace(TINY, train=replace(TINY.train, bcpi=BCPISettings(simulator_steps=5150, seeds_per_iteration=1)))
    report = train(config, ["bcpi"], tmp_path, str(tiny_bc_run / "demos"), runs=2, use_ray=False, progress=False)
    assert sorted(report.metrics) == ["bc/run-0", "bc/run-1", "bcpi/run-0", "bcpi/run-1"]
    for k in range(2):
        assert report.metrics[f"bcpi/run-{k}"]["bc_run"] == str(run_path(tmp_path, "bc", k).resolve())


@pytest.fixture
def scenario_log(monkeypatch):
    """Every scenario seed an environment, a lockstep evaluation or a branched rollout starts, in order."""
    seen = []
    real_get, real_scenario_for = envs.env.get_scenario, bcpi_module.scenario_for
    monkeypatch.setattr(envs.env, "get_scenario", lambda seed, *a: seen.append(seed) or real_get(seed, *a))
    monkeypatch.setattr(envs.lockstep, "get_scenario", lambda seed, *a: seen.append(seed) or real_get(seed, *a))
    monkeypatch.setattr(bcpi_module, "scenario_for", lambda seed, *a: seen.append(seed) or real_scenario_for(seed, *a))
    return seen


@pytest.mark.parametrize("name", registry.names())
def test_training_scenarios_never_leave_the_train_seeds(name, tmp_path, tiny_bc_run, scenario_log):
    # Seeded 3, a learner used to play its first episode on scenario 3: a benchmark seed.
    # The reference backend: its episodes are drawn in Python, where scenario_log hears them
    # (the compiled one draws inside its program: tests/test_jax_training.py checks its pools).
    settings = replace(
        TINY.train,
        backend="sb3",
        seed=3,
        bcpi=BCPISettings(simulator_steps=5150, seeds_per_iteration=1),
        demo_dqn=DemoDQNSettings(pretrain_steps=10),
    )
    config = replace(TINY, train=settings)
    shutil.copytree(tiny_bc_run / "models" / "bc", run_path(tmp_path, "bc", 0))
    report = train(config, [name], tmp_path, str(tiny_bc_run / "demos"), use_ray=False, progress=False)
    assert not report.failed, report.failed
    allowed = set(config.train_seeds) | set(config.eval_seeds)
    assert scenario_log and set(scenario_log) <= allowed, sorted(set(scenario_log) - allowed)[:5]
    if name != "bc":  # bc plays only evaluation episodes
        assert set(scenario_log) & set(config.train_seeds)


def test_a_model_that_trained_on_benchmark_seeds_is_refused(tmp_path, tiny_bc_run):
    models = tmp_path / "models"
    shutil.copytree(tiny_bc_run / "models" / "bc", run_path(models, "bc", 0))
    metrics_path = run_path(models, "bc", 0) / "metrics.json"
    metrics = json.loads(metrics_path.read_text())
    metrics["seeds"] = {"train": "1-3", "eval": "30000-30004"}
    metrics_path.write_text(json.dumps(metrics))
    with pytest.raises(UserError, match=r"trained on train seeds 1-2, which the benchmark"):
        run_benchmark(TINY, models, tmp_path / "bench", [1, 2], use_ray=False, progress=False)
    assert not (tmp_path / "bench").exists()


@pytest.mark.slow
def test_train_follows_the_configs_plan_of_runs_and_runs_overrides_it(tmp_path, tiny_bc_run, capsys):
    plan = tmp_path / "plan.yaml"
    plan.write_text("learners:\n  bc: 2\n")
    models = tmp_path / "models"
    argv = ["train", "--config", QUICK, "--config", str(ROOT / "tests" / "tiny.yaml"), "--config", str(plan)]
    argv += ["--algo", "bc", "--store", str(tiny_bc_run / "demos"), "--out", str(models), "--no-ray"]
    assert main(argv) == 0
    assert sorted(p.name for p in (models / "bc").iterdir()) == ["run-0", "run-1"]  # train.runs is 1
    assert main([*argv, "--runs", "3"]) == 0
    assert sorted(p.name for p in (models / "bc").iterdir()) == ["run-0", "run-1", "run-2"]
    assert "2 run(s) already trained with these settings, skipped: bc/run-0, bc/run-1" in capsys.readouterr().out


def test_the_final_seeds_are_used_only_with_final(tmp_path, tiny_bc_run):
    final = list(TINY.final_seeds)
    with pytest.raises(UserError, match="final seeds; the final test set is used only with --final"):
        run_benchmark(TINY, None, tmp_path / "bench", final[:2], use_ray=False, progress=False)
    small = replace(TINY, final_seeds=type(TINY.final_seeds)(final[:2]))
    models = tmp_path / "models"
    shutil.copytree(tiny_bc_run / "models" / "bc", run_path(models, "bc", 0))
    run_benchmark(small, models, tmp_path / "bench", final=True, use_ray=False, progress=False)
    table = latest_results(ResultsStore(tmp_path / "bench"), "final")
    assert sorted(set(table["seed"].to_pylist())) == final[:2]
    assert latest_results(ResultsStore(tmp_path / "bench"), BENCHMARK) is None


def test_benchmark_rows_carry_the_run_and_baselines_have_none(tmp_path, tiny_bc_run):
    models = tmp_path / "models"
    train(TINY, ["bc"], models, str(tiny_bc_run / "demos"), runs=2, use_ray=False, progress=False)
    run_benchmark(TINY, models, tmp_path / "bench", [1, 2], use_ray=False, progress=False)
    table = latest_results(ResultsStore(tmp_path / "bench"), BENCHMARK)
    runs = {(a, r) for a, r in zip(table["agent"].to_pylist(), table["run"].to_pylist(), strict=True)}
    assert runs == {("bc", 0), ("bc", 1), ("random", None), ("rule_based", None), ("ga", None)}


def test_a_models_directory_without_learners_is_refused_and_nothing_is_written(tmp_path, capsys):
    empty = tmp_path / "empty"
    empty.mkdir()
    argv = ["benchmark", "--config", "configs/quick.yaml", "--models", str(empty), "--out", str(tmp_path / "b")]
    assert main([*argv, "--no-ray"]) == 2
    assert "holds no trained learner" in capsys.readouterr().err
    assert not (tmp_path / "b").exists()
    assert main(["benchmark", "--config", "configs/quick.yaml", "--no-ray"]) == 2
    assert "without --models: name the results directory with --out" in capsys.readouterr().err


@pytest.mark.slow
@pytest.mark.parametrize(
    "argv",
    [
        ["train", "--config", QUICK, "--algo", "bc", "--no-ray"],
        ["run", "--config", QUICK, "--no-ray"],
    ],
)
def test_an_out_uri_nothing_answers_at_is_refused_in_one_line_not_written_as_a_local_folder(
    argv, tmp_path, monkeypatch, capsys
):
    monkeypatch.chdir(tmp_path)
    uri = "s3://bucket/run?endpoint_override=http://127.0.0.1:9&scheme=http"
    assert main([*argv, "--out", uri]) == 2
    error = capsys.readouterr().err.strip()
    assert error.startswith(f"error: --out {uri!r}: cannot reach it") and "check the endpoint" in error
    assert len(error.splitlines()) == 1
    assert list(tmp_path.iterdir()) == []


def test_commands_that_write_only_locally_refuse_a_uri_before_any_work(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    uri = "s3://bucket/teachers?endpoint_override=http://127.0.0.1:9&scheme=http"
    assert main(["teachers", "--config", QUICK, "--steps", "4", "--out", uri]) == 2
    assert "this command writes to a local directory" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []


def test_a_run_first_seen_part_way_starts_its_progress_bar_there():
    display = _Display({"bc/run-0": 100}, {"bc/run-0": "epoch"}, enabled=True)
    display.update({"bc/run-0": {"timesteps": 20}})
    bar = display.bars["bc/run-0"]
    # The rate counts the steps since the bar began: 20 done before it are not 20 per ~0 s.
    assert (bar.n, bar.format_dict["initial"]) == (20, 20)
    display.update({"bc/run-0": {"timesteps": 40, "eval_return": 1.5}})
    assert bar.n == 40 and bar.format_dict["initial"] == 20
    display.update({"bc/run-0": {"done": True}})
    assert "bc/run-0" not in display.bars and display.finished.n == 1
    display.close()
