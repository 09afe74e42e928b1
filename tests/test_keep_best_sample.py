"""The keep-best sample (issue 42, item 4): the script's choice of the kept model per number of
eval seeds (benchmarks/keep_best_sample.py), the named config it measures, and the backends
page's table built from what it writes (orchestrator/results_pages/keep_best_sample.py)."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest

from orchestrator.config import load_config
from orchestrator.results_pages.engine import Studies
from orchestrator.results_pages.keep_best_sample import TABLES, size_rows
from workloads.baselines import RuleBasedPolicy, SeededRandomPolicy
from workloads.learners.shared.train_settings import TrainSettings
from workloads.learners.shared.training_job import TrainingJob

ROOT = Path(__file__).resolve().parent.parent
SEEDS = [30000, 30001, 30002, 30003]


def _script():
    spec = importlib.util.spec_from_file_location("keep_best_sample", ROOT / "benchmarks" / "keep_best_sample.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def script():
    return _script()


def _job(tmp_path) -> TrainingJob:
    return TrainingJob(tmp_path, TrainSettings(final_eval_episodes=2), train_seeds=[20000], eval_seeds=SEEDS)


def test_a_sized_job_judges_on_the_first_eval_seeds_and_plays_the_last_step_on_as_many(script, tmp_path):
    job = script.sized_job(_job(tmp_path), 3)
    assert list(job.eval_seeds) == SEEDS[:3] and job.settings.final_eval_episodes == 3


def test_a_sample_larger_than_the_eval_seeds_is_refused(script, tmp_path):
    with pytest.raises(ValueError, match="at least as many"):
        script.sized_job(_job(tmp_path), 5)


def test_each_sample_size_keeps_the_evaluation_point_its_own_seeds_rank_best(script, tmp_path):
    # On the first two seeds the point at 10 looks best; on all four, the point at 20.
    points = [(10, [9.0, 9.0, 0.0, 0.0], "at 10"), (20, [5.0, 5.0, 8.0, 8.0], "at 20"), (30, [0, 0, 0, 0], "at 30")]
    kept = {}
    for size in (2, 4):
        job = script.sized_job(_job(tmp_path), size)
        cut = [(step, returns[:size], snapshot) for step, returns, snapshot in points]
        kept[size] = script.kept_choice(job, "ppo", cut, SeededRandomPolicy(0), lambda snapshot: RuleBasedPolicy())
    assert (kept[2]["kept"], kept[2]["kept_step"]) == ("best", 10)
    assert (kept[4]["kept"], kept[4]["kept_step"]) == ("best", 20)


def test_the_final_model_is_kept_when_the_best_point_plays_worse_on_the_last_step(script, tmp_path):
    job = script.sized_job(_job(tmp_path), 2)
    choice = script.kept_choice(
        job, "ppo", [(10, [30.0, 30.0], "at 10")], RuleBasedPolicy(), lambda snapshot: SeededRandomPolicy(0)
    )
    assert (choice["kept"], choice["kept_step"]) == ("final", None)
    assert choice["record"]["final_eval_seeds"] == SEEDS[:2]


def test_the_keep_best_200_config_judges_on_200_eval_seeds_beginning_with_the_papers_10():
    paper = load_config([ROOT / "configs" / "paper.yaml"])
    config = load_config([ROOT / "configs" / "paper.yaml", ROOT / "configs" / "paper-keep-best-200.yaml"])
    assert len(config.eval_seeds) == 200 and list(config.eval_seeds)[:10] == list(paper.eval_seeds)
    assert config.train.final_eval_episodes == 200 and paper.train.final_eval_episodes == 10
    assert config.train.timesteps == paper.train.timesteps and list(config.final_seeds) == list(paper.final_seeds)


def _runs(kept_steps: list[dict[int, int | None]], shift: float) -> list[dict]:
    """Runs whose kept model at 50 seeds scores `shift` above the one at 10 on every final seed."""
    base = np.arange(6, dtype=float)
    return [
        {
            "learner": "ppo",
            "train_s": 10.0,
            "sizes": {
                str(size): {
                    "kept": "best" if step is not None else "final",
                    "kept_step": step,
                    "kept_eval_return": 4.0,
                    "final_seed_returns": list(base + k + (shift if size == 50 else 0.0)),
                    "eval_s": 1.0,
                }
                for size, step in steps.items()
            },
        }
        for k, steps in enumerate(kept_steps)
    ]


def test_the_table_gives_the_paired_difference_from_the_papers_10_and_the_runs_that_moved():
    runs = _runs([{10: 100, 50: 200}, {10: 100, 50: 100}, {10: None, 50: 300}], shift=0.5)
    reference, larger = size_rows("ppo", runs, [10, 50])
    assert reference[4] == "(the reference)" and reference[6] == "1 of 3"
    assert larger[4].startswith("+0.50 [0.50, 0.50]") and larger[5] == "2 of 3" and larger[6] == "0 of 3"
    assert larger[7] == "1.0 (10 %)"


def test_the_table_gives_how_far_the_kept_models_eval_seed_mean_overstates_the_final_seeds():
    (reference,) = size_rows("ppo", _runs([{10: 100}], shift=0.0), [10])
    assert reference[2] == "2.50" and reference[3] == "4.00 (+1.50)"


def test_the_table_says_it_is_not_measured_when_the_results_folder_has_no_measurement(tmp_path):
    (table,) = TABLES
    _, rows = table.build(Studies(tmp_path, figures=False))
    assert rows[0][0].startswith("not measured: no results/keep-best-sample/keep_best_sample.json")


def test_the_table_is_built_from_the_measurement_in_the_results_folder(tmp_path):
    folder = tmp_path / "keep-best-sample"
    folder.mkdir()
    runs = _runs([{10: 100, 50: 200}, {10: 100, 50: 100}], shift=1.0)
    (folder / "keep_best_sample.json").write_text(json.dumps({"sizes": [10, 50], "runs": runs}))
    (table,) = TABLES
    _, rows = table.build(Studies(tmp_path, figures=False))
    assert [row[:2] for row in rows] == [["PPO", "10"], ["PPO", "50"]]
