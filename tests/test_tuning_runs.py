"""Tuning that does not pick a lucky seed: each trial trains several runs and scores their mean."""

import json
from dataclasses import replace

import numpy as np
import pyarrow.parquet as pq
import pytest

from orchestrator.config import load_config
from orchestrator.tuning import run_tuning_study
from workloads.learners.shared.train_settings import run_seed


def test_a_trial_scores_the_mean_of_its_runs_and_records_their_seeds(ray_local, tmp_path):
    config = load_config(["configs/quick.yaml", "tests/tiny.yaml"])
    space = {"learning_rate": {"distribution": "loguniform", "low": 1e-4, "high": 1e-2}}
    config = replace(
        config,
        tune=replace(
            config.tune,
            trials=2,
            concurrency=1,
            timesteps=600,
            eval_freq=300,
            grace_period=2 * 600,  # ASHA decides only once both runs are scored
            runs_per_trial=2,
            space=space,
        ),
    )
    # DQN, not BC: tiny BC runs of any seed all keep the same policy, whose mean is any one run's.
    summary = run_tuning_study("dqn", config, tmp_path / "study")
    trials = pq.read_table(tmp_path / "study" / "trials.parquet").to_pylist()
    expected_seeds = [run_seed(config.train.seed, k) for k in range(2)]
    assert [t["runs_scored"] for t in trials] == [2, 2]
    assert all(t["run_seeds"] == expected_seeds for t in trials) and len(set(expected_seeds)) == 2
    trial_runs = sorted((tmp_path / "study" / "ray_tune" / "study").glob("*/dqn/run-*"))
    assert [p.name for p in trial_runs] == ["run-0", "run-1"] * 2, "each run of each trial has its own directory"
    run_scores = {}
    for trial in trials:
        (trial_dir,) = [p for p in trial_runs[0].parents[2].iterdir() if trial["trial_id"] in p.name]
        runs = [json.loads((trial_dir / "dqn" / f"run-{k}" / "metrics.json").read_text()) for k in range(2)]
        assert [run["seed"] for run in runs] == trial["run_seeds"]
        run_scores[trial["trial_id"]] = [run["kept_eval_return"] for run in runs]
        assert trial["score"] == pytest.approx(np.mean(run_scores[trial["trial_id"]]))
    assert any(len(set(scores)) == 2 for scores in run_scores.values()), "runs that differ tell a mean from one run"
    assert "the mean of 2 training runs" in (tmp_path / "study" / "best.yaml").read_text()
    assert summary["best_score"] == max(t["score"] for t in trials)
