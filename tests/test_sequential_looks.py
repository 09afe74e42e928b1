"""The simulated false "no difference" rate of repeated looks (workloads/evaluation/sequential_looks.py)
and the script that measures it for the backends page (benchmarks/sequential_looks.py)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from workloads.evaluation.run_statistics import compare_runs_paired
from workloads.evaluation.sequential_looks import (
    RunNoise,
    equivalence_tests,
    observed_noise,
    simulate_looks,
    verdicts,
)

ROOT = Path(__file__).resolve().parent.parent
PPO_LIKE = RunNoise(run_sd=1.1, seed_sd=3.8, backend_seed_sd=0.0)


def _study(rng, runs: int, difference: float, n_seeds: int = 500) -> np.ndarray:
    return 20.0 + difference + rng.normal(0, 1.1, (runs, 1)) + rng.normal(0, 3.8, (runs, n_seeds))


@pytest.mark.parametrize(
    ("runs_a", "runs_b", "difference"), [(5, 10, -0.3), (10, 10, -0.5), (21, 35, -0.2), (29, 35, 0.4)]
)
def test_the_closed_form_tests_agree_with_the_two_level_bootstrap(runs_a, runs_b, difference):
    rng = np.random.default_rng(runs_a * 100 + runs_b)
    a, b = _study(rng, runs_a, difference), _study(rng, runs_b, 0.0)
    bootstrap = compare_runs_paired("a > b", "a", "b", a, b, samples=20_000, seed=3)
    closed = equivalence_tests(a[None], b[None])
    assert closed["mean_difference"][0] == pytest.approx(bootstrap.mean_difference)
    assert closed["equivalence_p"][0] == pytest.approx(bootstrap.equivalence_p, abs=0.01)
    assert closed["p_value"][0] == pytest.approx(bootstrap.p_value, abs=0.015)
    assert closed["ci_low"][0] == pytest.approx(bootstrap.ci_low, abs=0.05)
    assert closed["ci_high"][0] == pytest.approx(bootstrap.ci_high, abs=0.05)
    assert verdicts(closed)[0] == bootstrap.verdict


@pytest.mark.parametrize("boundary", [-1.0, 1.0])
def test_one_look_at_the_margin_says_no_difference_near_its_nominal_five_percent(boundary):
    result = simulate_looks([(10, 10)], PPO_LIKE, true_difference=boundary, simulations=3000, seed=1, n_seeds=100)
    assert result["rate"] == pytest.approx(0.05, abs=0.02)
    assert result["rate"] == result["single_look_rate"]


def test_more_looks_never_lower_the_false_no_difference_rate():
    plans = [[(20, 20)], [(10, 10), (20, 20)], [(5, 5), (10, 10), (15, 15), (20, 20)]]
    rates = [
        simulate_looks(plan, PPO_LIKE, true_difference=-1.0, simulations=2000, seed=7, n_seeds=100)["rate"]
        for plan in plans
    ]
    assert rates[0] <= rates[1] <= rates[2]
    assert rates[2] > rates[0] + 0.03


def test_a_plan_repeats_for_its_seed_and_changes_with_another():
    def run(seed):
        return simulate_looks([(5, 5), (10, 10)], PPO_LIKE, true_difference=1.0, simulations=500, seed=seed, n_seeds=50)

    assert run(3) == run(3)
    assert run(3)["decided_at_look"] != run(4)["decided_at_look"]


def test_a_plan_whose_looks_drop_runs_is_refused():
    with pytest.raises(ValueError, match=r"never drop runs: \(10, 10\) is followed by \(5, 20\)"):
        simulate_looks([(10, 10), (5, 20)], PPO_LIKE, true_difference=1.0, simulations=10, seed=0)


def test_the_observed_noise_is_the_spread_the_scores_were_drawn_with():
    rng = np.random.default_rng(11)
    noise = observed_noise(_study(rng, 200, 0.0), _study(rng, 200, 0.0))
    assert noise.run_sd == pytest.approx(np.sqrt(1.1**2 + 3.8**2 / 500), rel=0.08)
    assert noise.seed_sd == pytest.approx(3.8, rel=0.01)
    assert noise.backend_seed_sd < 0.3


def test_the_script_writes_what_the_simulation_of_its_inputs_returns(tmp_path):
    out = tmp_path / "looks.json"
    script = ROOT / "benchmarks" / "sequential_looks.py"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    subprocess.run([sys.executable, str(script), "--simulations", "40", "--out", str(out)], check=True, env=env)
    written = json.loads(out.read_text())
    assert sorted(written["learners"]) == ["dqn", "dqnrb", "ppo"]
    ppo = written["learners"]["ppo"]
    plan = ppo["plans"]["published"]
    assert [(look["runs_sb3"], look["runs_jax"]) for look in plan["looks"]][-1] == (29, 35)
    noise = RunNoise(ppo["noise"]["run_sd"], ppo["noise"]["seed_sd"], ppo["noise"]["backend_seed_sd"])
    for boundary in plan["by_boundary"].values():
        again = simulate_looks(
            [(look["runs_sb3"], look["runs_jax"]) for look in plan["looks"]],
            noise,
            true_difference=boundary["true_difference"],
            simulations=written["simulations_per_boundary"],
            seed=boundary["seed"],
            margin=written["margin"],
            n_seeds=ppo["n_seeds"],
        )
        assert {key: boundary[key] for key in again} == again
