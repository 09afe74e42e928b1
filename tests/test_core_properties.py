"""Invariants of the simulation core, checked with hypothesis."""

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import envs
from envs import core
from envs.scenario import _CACHE, _sort_batch

seeds = st.integers(0, 2**31 - 1)


def action_sequences(n_max=6, t_max=120):
    return st.tuples(st.integers(1, n_max), st.integers(1, t_max), st.integers(0, 2**32 - 1)).map(
        lambda p: np.random.default_rng(p[2]).integers(0, 2, size=(p[0], p[1]))
    )


@settings(max_examples=300, deadline=None)
@given(
    batch=st.lists(st.integers(0, 25), min_size=4, max_size=4),
    accuracy=st.lists(st.floats(0.0, 1.0), min_size=4, max_size=4),
    draw_seed=st.integers(0, 2**32 - 1),
)
def test_material_is_conserved_through_sorting(batch, accuracy, draw_seed):
    batch = np.array(batch, dtype=np.int64)
    true_units, false_units = np.zeros(4, dtype=np.int64), np.zeros(4, dtype=np.int64)
    draws = np.random.default_rng(draw_seed).random((4, 100))
    residue = _sort_batch(batch, np.array(accuracy), draws, true_units, false_units)
    assert true_units.sum() + false_units.sum() + residue == batch.sum()
    assert (true_units >= 0).all() and (false_units >= 0).all() and residue >= 0
    assert (true_units <= batch).all()


@settings(max_examples=60, deadline=None)
@given(seed=seeds, actions=action_sequences())
def test_material_is_conserved_through_the_plant(seed, actions):
    rollout = envs.simulate(seed, actions, trace=True)
    batches = core.get_scenario(seed, 0.05, actions.shape[1]).batches
    horizon = actions.shape[1]
    # Sorted by step t: the three initial 100-unit batches, then the batches of steps 0..t-3.
    sorted_units = 100 * min(horizon, 3) + batches[: max(horizon - 3, 0)].sum()
    held = rollout.trace.containers[:, -1].sum(axis=1)
    started = rollout.trace.events[:, :, core.EVENT_STARTED, 0] >= 0
    pressed = np.where(started, rollout.trace.events[:, :, core.EVENT_STARTED, 2], 0).sum(axis=1)
    np.testing.assert_array_equal(held + pressed, sorted_units)


@settings(max_examples=60, deadline=None)
@given(seed=seeds, actions=action_sequences(t_max=300))
def test_observations_stay_in_the_observation_space(seed, actions):
    space = envs.SortingPlantEnv().observation_space
    observations = envs.simulate(seed, actions, observations=True).observations
    flat = observations.reshape(-1, observations.shape[-1])
    assert (flat >= space.low).all() and (flat <= space.high).all()
    assert all(space.contains(o) for o in flat[::17])


@pytest.mark.slow
def test_observations_stay_in_the_space_over_many_long_episodes():
    space = envs.SortingPlantEnv().observation_space
    rng = np.random.default_rng(0)
    for seed in range(200):
        actions = np.concatenate([rng.integers(0, 2, (4, 500)), np.zeros((1, 500), int), np.ones((1, 500), int)])
        flat = envs.simulate(seed, actions, observations=True).observations.reshape(-1, 33)
        assert (flat >= space.low).all() and (flat <= space.high).all(), f"scenario seed {seed}"


@settings(max_examples=40, deadline=None)
@given(seed=seeds, actions=action_sequences())
def test_same_seed_and_actions_give_the_same_rewards(seed, actions):
    first = envs.simulate(seed, actions, observations=True)
    _CACHE.clear()  # a scenario rebuilt from nothing must be the same world
    second = envs.simulate(seed, actions, observations=True)
    assert first.rewards.tobytes() == second.rewards.tobytes()
    assert first.observations.tobytes() == second.observations.tobytes()


@settings(max_examples=40, deadline=None)
@given(seed=seeds, actions=action_sequences(n_max=8))
def test_input_stream_does_not_depend_on_the_actions(seed, actions):
    inputs = np.r_[0:8, 12:16]  # the input batch, the belt's and the sorter's batches
    observations = envs.simulate(seed, actions, observations=True).observations[:, :, inputs]
    for mode in (0, 1):  # against plants that never switch, not against each other
        constant = envs.simulate(seed, np.full((1, actions.shape[1]), mode), observations=True).observations
        assert (observations == constant[:, :, inputs]).all()


@settings(max_examples=40, deadline=None)
@given(seed=seeds, actions=action_sequences(n_max=3, t_max=100))
def test_batched_core_and_gymnasium_environment_agree_bit_for_bit(seed, actions):
    rollout = envs.simulate(seed, actions, observations=True)
    env = gym.make("SortingPlant-v0")
    for n in range(actions.shape[0]):
        obs, info = env.reset(seed=seed)
        assert info["scenario_seed"] == seed
        assert obs.tobytes() == rollout.observations[n, 0].tobytes()
        total = 0.0
        for t, action in enumerate(actions[n]):
            obs, reward, terminated, truncated, _ = env.step(int(action))
            total += reward
            assert np.float64(reward).tobytes() == rollout.rewards[n, t].tobytes()
            assert obs.tobytes() == rollout.observations[n, t + 1].tobytes()
            assert not terminated
        assert np.float64(total).tobytes() == rollout.returns[n].tobytes()


def test_environment_beyond_the_horizon_continues_the_same_scenario():
    actions = np.random.default_rng(3).integers(0, 2, 350)
    rollout = envs.simulate(42, actions[None, :], observations=True)
    env = envs.SortingPlantEnv()
    env.reset(seed=42)
    for t, action in enumerate(actions):
        obs, reward, *_ = env.step(int(action))
        assert reward == rollout.rewards[0, t]
    assert obs.tobytes() == rollout.observations[0, -1].tobytes()
