"""bcpi: branched rollouts give exact advantages, and fitting to them improves the policy."""

from dataclasses import replace

import numpy as np
import pyarrow.parquet as pq
import pytest
import torch

import envs
from envs.params import PlantParams
from orchestrator.config import load_config
from orchestrator.train_runs import train
from workloads.baselines import RuleBasedPolicy
from workloads.learners.shared.keep_best import evaluate
from workloads.learners.shared.loading import load_agent
from workloads.learners.shared.training_job import TrainingJob
from workloads.learners.torch_only.bc import bc_policy_for
from workloads.learners.torch_only.bcpi import (
    BCPISettings,
    branch_rollout,
    fit_weighted,
    greedy_actor,
    plant_steps_per_episode,
    train_bcpi,
)

TINY = load_config(["configs/quick.yaml", "tests/tiny.yaml"])
PLANT = PlantParams()


def rule_based(observations: np.ndarray) -> np.ndarray:
    return RuleBasedPolicy().predict(observations)[0]


def env_return(scenario_seed: int, horizon: int, flip_at: int | None) -> float:
    """The rule-based agent in the Gymnasium environment, taking the other mode at step flip_at."""
    env = envs.SortingPlantEnv()
    obs, _ = env.reset(seed=scenario_seed)
    total = 0.0
    for t in range(horizon):
        mode = int(rule_based(obs[None])[0])
        obs, reward, *_ = env.step(1 - mode if t == flip_at else mode)
        total += reward
    return total


def test_every_branch_returns_what_the_environment_returns_for_that_flip():
    horizon = 40
    branches = branch_rollout(rule_based, 7, horizon, PLANT)
    assert branches.episode_return == env_return(7, horizon, None)
    for t in range(horizon):
        assert branches.branch_returns[t] == env_return(7, horizon, t)


def test_branches_at_some_steps_return_what_the_environment_returns_for_those_flips():
    branches = branch_rollout(rule_based, 5, 40, PLANT, np.array([33, 2, 17]))
    np.testing.assert_array_equal(branches.branch_steps, [2, 17, 33])
    assert [float(r) for r in branches.branch_returns] == [env_return(5, 40, t) for t in (2, 17, 33)]
    assert branches.plant_steps == 40 + (40 - 2) + (40 - 17) + (40 - 33)
    assert branches.plant_steps <= plant_steps_per_episode(40, 3)
    np.testing.assert_array_equal(branches.branched_observations, branches.observations[[2, 17, 33]])


def test_branch_steps_outside_the_horizon_are_refused():
    with pytest.raises(ValueError, match="branch steps must lie in 0..39"):
        branch_rollout(rule_based, 5, 40, PLANT, np.array([3, 40]))


def test_the_episode_is_the_policy_s_own_and_its_cost_is_counted():
    horizon = 30
    branches = branch_rollout(rule_based, 3, horizon, PLANT)
    expected = envs.simulate(3, branches.actions[None], observations=True)
    np.testing.assert_array_equal(branches.observations, expected.observations[0, :horizon])
    np.testing.assert_array_equal(branches.actions, rule_based(branches.observations))
    assert branches.episode_return == expected.returns[0]
    assert branches.plant_steps == plant_steps_per_episode(horizon) == sum(t + 2 for t in range(horizon))


def test_better_actions_take_the_other_mode_only_where_it_returns_more():
    branches = branch_rollout(rule_based, 11, 50, PLANT)
    better = branches.better_actions
    flipped = better != branches.actions
    assert flipped.any() and (~flipped).any()
    assert (branches.advantages[flipped] > 0).all() and (branches.advantages[~flipped] <= 0).all()


def test_zero_weight_states_do_not_move_the_policy():
    policy = bc_policy_for(envs.SortingPlantEnv(), 0)
    before = {k: v.clone() for k, v in policy.state_dict().items()}
    obs = np.random.default_rng(0).uniform(0, 1, size=(64, 33)).astype(np.float32)
    optimizer = torch.optim.Adam(policy.parameters(), lr=1e-2)
    fit_weighted(
        policy, optimizer, obs, np.ones(64, int), np.zeros(64), epochs=3, batch_size=16, generator=torch.Generator()
    )
    for key, value in policy.state_dict().items():
        assert torch.equal(value, before[key]), key


@pytest.mark.slow
def test_fitting_to_the_branch_advantages_improves_the_policy_on_those_seeds():
    policy = bc_policy_for(envs.SortingPlantEnv(), 0)
    act = greedy_actor(policy)
    seeds = range(20000, 20020)
    optimizer = torch.optim.Adam(policy.parameters(), lr=1e-3)
    generator = torch.Generator().manual_seed(0)
    returns, data = [], []
    for _ in range(3):
        rollouts = [branch_rollout(act, seed, 100, PLANT) for seed in seeds]
        returns.append(np.mean([r.episode_return for r in rollouts]))
        data += rollouts
        fit_weighted(
            policy,
            optimizer,
            np.concatenate([r.observations for r in data]),
            np.concatenate([r.better_actions for r in data]),
            np.concatenate([np.abs(r.advantages) for r in data]),
            epochs=20,
            batch_size=256,
            generator=generator,
        )
    final = np.mean([branch_rollout(act, seed, 100, PLANT).episode_return for seed in seeds])
    assert final > returns[0] + 5.0, (returns, final)


@pytest.fixture()
def bc_run(tiny_bc_run):
    return tiny_bc_run


def bcpi_job(bc_run, run_dir, bcpi: BCPISettings | None = None, **fields) -> TrainingJob:
    settings = TINY.train if bcpi is None else replace(TINY.train, bcpi=bcpi)
    return TrainingJob(
        run_dir=run_dir,
        settings=replace(settings, **fields),
        train_seeds=TINY.train_seeds,
        eval_seeds=TINY.eval_seeds,
        bc_policy=bc_run / "models" / "bc",
    )


def test_bcpi_spends_its_simulator_budget_and_its_artifact_loads(bc_run, tmp_path):
    bcpi = BCPISettings(simulator_steps=5 * 5150, seeds_per_iteration=2, epochs=2)
    metrics = train_bcpi(bcpi_job(bc_run, tmp_path / "bcpi", bcpi))
    assert [it["episodes"] for it in metrics["iterations"]] == [2, 2, 1]
    assert metrics["simulator_steps"] == metrics["timesteps"] == 5 * 5150
    assert metrics["labelled_states"] == 500
    agent = load_agent(tmp_path / "bcpi", expected_learner="bcpi")
    assert agent.predict(np.zeros(33))[0] in (0, 1)
    # The artifact is the model kept: it scores kept_eval_return on the final evaluation episodes.
    assert np.mean(evaluate(agent, metrics["final_eval_seeds"])) == metrics["kept_eval_return"]


def test_bcpi_with_fewer_branches_runs_more_episodes_in_the_same_budget(bc_run, tmp_path):
    budget = plant_steps_per_episode(100)
    bcpi = BCPISettings(simulator_steps=budget, branches_per_episode=5, seeds_per_iteration=2, epochs=1)
    metrics = train_bcpi(bcpi_job(bc_run, tmp_path / "bcpi", bcpi, eval_freq=10 * budget))
    dearest = plant_steps_per_episode(100, 5)
    episodes = sum(it["episodes"] for it in metrics["iterations"])
    assert episodes >= budget // dearest > 1
    assert metrics["labelled_states"] == 5 * episodes
    assert budget - dearest < metrics["simulator_steps"] <= budget
    evaluated = [it["eval_mean"] is not None for it in metrics["iterations"]]
    assert evaluated == [False] * (len(evaluated) - 1) + [True], "only the BC start and the last iteration"
    assert len(pq.read_table(tmp_path / "bcpi" / "learning_curve.parquet")) == 2


def test_bcpi_refuses_a_budget_below_one_branched_episode(bc_run, tmp_path):
    job = replace(bcpi_job(bc_run, tmp_path / "bcpi"), timesteps=5000)
    with pytest.raises(ValueError, match="bcpi needs at least 5150 simulator steps"):
        train_bcpi(job)


def test_training_bcpi_by_name_trains_bc_first(tmp_path, bc_run):
    config = replace(TINY, train=replace(TINY.train, bcpi=BCPISettings(simulator_steps=5150, epochs=1)))
    report = train(config, ["bcpi"], tmp_path / "models", str(bc_run / "demos"), use_ray=False, progress=False)
    assert not report.failed, report.failed
    assert sorted(report.metrics) == ["bc/run-0", "bcpi/run-0"]
    assert report.metrics["bcpi/run-0"]["bc_run"] == str((tmp_path / "models" / "bc" / "run-0").resolve())
