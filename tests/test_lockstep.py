"""Lockstep play (workloads.evaluation.episodes.play_seeds) gives every seed the episode that
one-seed play (`play`, the Gymnasium view) gives it; the baselines act on the batch. The
learners are held to the same in tests/test_learner_contract.py, over the registry."""

import numpy as np
import pytest

import envs
from envs.lockstep import SeedLockstep
from envs.settings import InputError
from workloads.baselines import RandomPolicies, RandomPolicy, RuleBasedPolicy, SeededRandomPolicy, near_ties
from workloads.evaluation.benchmark import AgentSpec, benchmark_rows
from workloads.evaluation.episodes import play, play_seeds
from workloads.learners.shared.keep_best import evaluate

SEEDS = list(range(300, 340))
PARAMS = envs.PlantParams(sorting_noise=0.1, bale_size=150, press_time=3)


def same_episodes(lockstep, alone) -> bool:
    return all(
        a.scenario_seed == b.scenario_seed
        and a.actions.tolist() == b.actions.tolist()
        and a.rewards.tolist() == b.rewards.tolist()
        and a.episode_return == b.episode_return
        for a, b in zip(lockstep, alone, strict=True)
    )


def test_the_rule_based_agent_plays_in_lockstep_what_it_plays_one_seed_at_a_time():
    lockstep = list(play_seeds(RuleBasedPolicy(), SEEDS, 100, PARAMS, observations=True))
    alone = [play(RuleBasedPolicy(), seed, 100, PARAMS) for seed in SEEDS]
    assert same_episodes(lockstep, alone)
    assert all(np.array_equal(a.observations, b.observations) for a, b in zip(lockstep, alone, strict=True))


def test_the_random_agent_plays_in_lockstep_what_its_generator_of_each_seed_plays_alone():
    lockstep = list(play_seeds(SeededRandomPolicy(7), SEEDS, 300, chunk_size=9))
    alone = [play(RandomPolicy([7, seed]), seed, 300) for seed in SEEDS]
    assert same_episodes(lockstep, alone)


def test_a_seed_s_episode_does_not_depend_on_the_chunk_it_is_played_in():
    one_chunk = list(play_seeds(SeededRandomPolicy(0), SEEDS, 50))
    small_chunks = list(play_seeds(SeededRandomPolicy(0), SEEDS, 50, chunk_size=3))
    reversed_order = list(play_seeds(SeededRandomPolicy(0), SEEDS[::-1], 50, chunk_size=7))[::-1]
    assert same_episodes(one_chunk, small_chunks)
    assert same_episodes(one_chunk, reversed_order)


def test_a_seed_played_twice_in_one_chunk_gets_the_same_episode_twice():
    first, second = play_seeds(RuleBasedPolicy(), [11, 11], 100)
    assert first.actions.tolist() == second.actions.tolist()
    assert first.rewards.tolist() == second.rewards.tolist()


def test_play_seeds_records_observations_only_when_asked():
    (without,) = play_seeds(RuleBasedPolicy(), [3], 10)
    (with_them,) = play_seeds(RuleBasedPolicy(), [3], 10, observations=True)
    assert without.observations is None
    assert with_them.observations.shape == (11, envs.OBS_SIZE)


def test_keep_best_evaluation_gives_the_returns_of_one_seed_play():
    returns = evaluate(RuleBasedPolicy(), SEEDS[:10])
    assert returns.tolist() == [play(RuleBasedPolicy(), seed).episode_return for seed in SEEDS[:10]]


@pytest.mark.parametrize("agent", ["random", "rule_based"])
def test_benchmark_rows_of_a_baseline_are_its_one_seed_episodes(agent):
    rows = benchmark_rows(AgentSpec(agent), SEEDS[:12], horizon=100, random_seed=5)
    policy = {"random": lambda seed: RandomPolicy([5, seed]), "rule_based": lambda seed: RuleBasedPolicy()}[agent]
    for row in rows:
        episode = play(policy(row["seed"]), row["seed"], 100)
        assert row["actions"] == episode.actions.tolist()
        assert row["rewards"] == episode.rewards.tolist()
        assert row["return"] == episode.episode_return


def test_random_policies_refuse_a_batch_of_another_size():
    agent = RandomPolicies([RandomPolicy(0), RandomPolicy(1)])
    with pytest.raises(InputError, match="2 plants, but 3 observations"):
        agent.predict(np.zeros((3, envs.OBS_SIZE), dtype=np.float32))


def test_the_lockstep_view_refuses_a_step_past_its_steps():
    plants = SeedLockstep([1, 2], 2)
    plants.step([0, 1])
    plants.step([1, 1])
    with pytest.raises(InputError, match="have run their 2 steps"):
        plants.step([0, 0])


def test_the_lockstep_view_refuses_actions_of_another_count_or_value():
    plants = SeedLockstep([1, 2], 5)
    with pytest.raises(InputError, match="one for each of 2 plants"):
        plants.step([0, 1, 1])
    with pytest.raises(InputError, match="sensor mode"):
        plants.step([0, 2])


def test_the_benchmark_gives_a_lockstep_agent_all_its_seeds_in_one_task_and_a_planner_25():
    from orchestrator.benchmark_runs import chunk_size
    from orchestrator.config import MAX_BENCHMARK_CHUNK

    assert chunk_size(AgentSpec("dqn", "models/dqn/run-0", 0), 0) == MAX_BENCHMARK_CHUNK
    assert chunk_size(AgentSpec("rule_based"), 0) == MAX_BENCHMARK_CHUNK
    assert chunk_size(AgentSpec("ga"), 0) == chunk_size(AgentSpec("optimum"), 0) == 25
    assert chunk_size(AgentSpec("dqn", "models/dqn/run-0", 0), 7) == chunk_size(AgentSpec("ga"), 7) == 7


def test_near_ties_are_the_rows_whose_two_values_are_within_the_tolerance():
    scores = np.array([[1.0, 1.0 + 1e-7], [2.0, 2.1], [100.0, 100.0 + 5e-3], [0.5, 0.5]])
    assert near_ties(scores).tolist() == [0, 2, 3]


class RoundingQPolicy:
    """A stand-in for a DQN whose batched forward pass rounds observation 0's near tie the
    other way: alone it takes action 1, in a batch action 0."""

    class QNet:
        def __call__(self, observations):
            import torch

            values = torch.zeros((observations.shape[0], 2))
            values[:, 1] = torch.where(observations[:, 0] == 0, 1e-7, 1.0)
            return values

    q_net = QNet()

    def predict(self, batch, deterministic=True):
        alone = np.ones(batch.shape[0], dtype=np.int64)
        if batch.shape[0] > 1:
            alone[batch[:, 0] == 0] = 0
        return alone, None


def test_a_loaded_agent_decides_a_near_tie_of_its_batch_on_the_observation_alone():
    from workloads.learners.shared.loading import LoadedAgent

    agent = LoadedAgent("dqn", RoundingQPolicy(), None)
    batch = np.full((3, envs.OBS_SIZE), 0.5, dtype=np.float32)
    batch[0, 0] = 0.0
    actions, _ = agent.predict(batch)
    assert actions.tolist() == [agent.predict(row)[0] for row in batch] == [1, 1, 1]


def test_a_jax_agent_decides_a_near_tie_of_its_batch_on_the_observation_alone():
    from workloads.learners.compiled.arrays import JaxAgent

    def act(params, obs):  # the batched pass rounds observation 0's near tie the other way
        obs = np.asarray(obs)
        actions = np.ones(obs.shape[0], dtype=np.int32)
        if obs.shape[0] > 1:
            actions[obs[:, 0] == 0] = 0
        return actions

    def scores(params, obs):
        obs = np.asarray(obs)
        return np.stack([np.zeros(obs.shape[0]), np.where(obs[:, 0] == 0, 1e-7, 1.0)], axis=1)

    class RoundingAgent(JaxAgent):
        pass

    RoundingAgent.act, RoundingAgent.scores = staticmethod(act), staticmethod(scores)
    agent = RoundingAgent(None)
    batch = np.full((3, envs.OBS_SIZE), 0.5, dtype=np.float32)
    batch[0, 0] = 0.0
    actions, _ = agent.predict(batch)
    assert actions.tolist() == [agent.predict(row)[0] for row in batch] == [1, 1, 1]
