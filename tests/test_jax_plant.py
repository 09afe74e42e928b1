"""The JAX plant (envs.jax_plant, envs.jax_env) is the core's twin, step for step.

On 256 scenario seeds, under random and rule-based sensor modes: the integer state equals the
core's after every step, observations equal the Gymnasium environment's float32 observations
bit for bit, rewards are the float32 of the core's float64 rewards (so within 1e-5), and
episodes end where SortingPlant-v0's end. The exactness tricks (integer purity rounding,
thousandths without a division) are checked exhaustively. The rollout compiles once per
module (the fixtures share it).
"""

import subprocess
import sys
from dataclasses import replace

import gymnasium as gym
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from test_spec_oracle import OTHER_PARAMS  # the oracle's other plants, the same four

import envs
from envs import core, jax_plant
from envs.jax_env import SortingPlantJax
from envs.settings import InputError
from workloads.baselines import RuleBasedPolicy

SEEDS = [*range(200), *range(20000, 20056)]
HORIZON = envs.HORIZON
POLICIES = ("random", "rule_based")


@pytest.fixture(scope="module")
def pool():
    return jax_plant.make_env_params(SEEDS)


def gymnasium_episodes(actions_for, seeds=SEEDS, params=None) -> dict:
    """Play SortingPlant-v0 (its time limit included) on each seed, the modes chosen by
    actions_for(observation, t, n); return its actions, observations, rewards, ends and
    press qualities, stacked over seeds."""
    env = gym.make(envs.ENV_ID, params=params)
    record = {key: [] for key in ("actions", "observations", "rewards", "terminated", "truncated", "quality")}
    for n, seed in enumerate(seeds):
        observation, _ = env.reset(seed=seed)
        episode = {key: [] for key in record}
        episode["observations"].append(observation)
        for t in range(HORIZON):
            action = actions_for(observation, t, n)
            observation, reward, terminated, truncated, info = env.step(action)
            for key, value in (
                ("actions", action),
                ("observations", observation),
                ("rewards", reward),
                ("terminated", terminated),
                ("truncated", truncated),
                ("quality", [round(press["quality"] * 100) for press in info["presses"]]),
            ):
                episode[key].append(value)
        for key in record:
            record[key].append(episode[key])
    return {key: np.array(value) for key, value in record.items()}


@pytest.fixture(scope="module", params=POLICIES)
def episodes(request, pool):
    """For one policy: the Gymnasium episodes, the core's traces and the JAX rollout."""
    if request.param == "random":
        random_actions = np.random.default_rng(24).integers(0, 2, (len(SEEDS), HORIZON))
        gymnasium = gymnasium_episodes(lambda obs, t, n: int(random_actions[n, t]))
    else:
        rule = RuleBasedPolicy()
        gymnasium = gymnasium_episodes(lambda obs, t, n: int(rule.predict(obs)[0]))
    actions = gymnasium["actions"]
    core_states = np.stack([envs.simulate(s, actions[n], trace=True).trace.states[0] for n, s in enumerate(SEEDS)])
    core_rewards = np.stack([envs.simulate(s, actions[n]).rewards[0] for n, s in enumerate(SEEDS)])
    trajectory = jax_plant.rollout(pool, jnp.arange(len(SEEDS)), jnp.asarray(actions))
    return request.param, gymnasium, core_states, core_rewards, jax.tree.map(np.asarray, trajectory)


def test_both_policies_use_both_sensor_modes(episodes):
    _, gymnasium, *_ = episodes
    assert 0.2 < gymnasium["actions"].mean() < 0.8


def test_integer_state_equals_the_core_step_for_step(episodes):
    policy, _, core_states, _, trajectory = episodes
    assert trajectory.plants.dtype == np.int32
    differ = np.argwhere(trajectory.plants != core_states)
    assert differ.size == 0, f"{policy}: first difference at (seed index, step, field) {differ[0].tolist()}"


def test_press_quality_equals_the_gymnasium_environment(episodes):
    _, gymnasium, _, _, trajectory = episodes
    np.testing.assert_array_equal(trajectory.press_quality, gymnasium["quality"])


def test_observations_equal_the_gymnasium_observations_bit_for_bit(episodes):
    policy, gymnasium, _, _, trajectory = episodes
    assert trajectory.observations.dtype == gymnasium["observations"].dtype == np.float32
    differ = np.argwhere(trajectory.observations.view(np.uint32) != gymnasium["observations"].view(np.uint32))
    assert differ.size == 0, f"{policy}: first difference at (seed index, step, value) {differ[0].tolist()}"


def test_rewards_are_the_float32_of_the_core_rewards(episodes):
    _, gymnasium, _, core_rewards, trajectory = episodes
    np.testing.assert_array_equal(gymnasium["rewards"], core_rewards)
    assert np.abs(trajectory.rewards - core_rewards).max() < 1e-5
    assert trajectory.rewards.dtype == np.float32
    # Bit for bit: a zero reward has the core's sign.
    differ = np.argwhere(trajectory.rewards.view(np.uint32) != core_rewards.astype(np.float32).view(np.uint32))
    assert differ.size == 0, f"first difference at (seed index, step) {differ[0].tolist()}"


def test_episodes_end_as_the_gymnasium_episodes_do(episodes):
    _, gymnasium, _, _, trajectory = episodes
    np.testing.assert_array_equal(trajectory.truncated, gymnasium["truncated"])
    np.testing.assert_array_equal(trajectory.terminated, gymnasium["terminated"])
    assert trajectory.truncated[:, -1].all() and not trajectory.truncated[:, :-1].any()


def test_horizon_as_termination_ends_episodes_as_terminations(pool):
    actions = jnp.zeros((len(SEEDS), HORIZON), jnp.int32)
    trajectory = jax_plant.rollout(
        replace(pool, horizon_as_termination=jnp.bool_(True)), jnp.arange(len(SEEDS)), actions
    )
    assert np.asarray(trajectory.terminated)[:, -1].all() and not np.asarray(trajectory.terminated)[:, :-1].any()
    assert not np.asarray(trajectory.truncated).any()


@pytest.mark.parametrize("params", OTHER_PARAMS.values(), ids=OTHER_PARAMS.keys())
def test_state_observations_and_rewards_equal_the_core_with_other_plant_params(params):
    seeds = list(range(300, 316))
    actions = np.random.default_rng(5).integers(0, 2, (len(seeds), HORIZON))
    trajectory = jax_plant.rollout(jax_plant.make_env_params(seeds, params), jnp.arange(len(seeds)), actions)
    for n, seed in enumerate(seeds):
        rollout = envs.simulate(seed, actions[n], observations=True, trace=True, params=params)
        np.testing.assert_array_equal(np.asarray(trajectory.plants[n]), rollout.trace.states[0])
        assert np.asarray(trajectory.observations[n]).tobytes() == rollout.observations[0].tobytes()
        assert np.asarray(trajectory.rewards[n]).tobytes() == rollout.rewards[0].astype(np.float32).tobytes()


def test_jitted_step_equals_the_step_run_op_by_op(pool):
    steps = 30  # past the first presses starting and finishing; op by op is slow
    actions = np.random.default_rng(8).integers(0, 2, HORIZON)
    trajectory = jax.tree.map(np.asarray, jax_plant.rollout(pool, jnp.array([250]), jnp.asarray(actions[None])))
    assert (trajectory.plants[0, :steps, core.TIMER] > 0).any()
    state = jax_plant.initial_env_state(250)
    for t in range(steps):
        observation, state, reward, terminated, truncated = jax_plant.step(state, int(actions[t]), pool)
        np.testing.assert_array_equal(np.asarray(state.plant), trajectory.plants[0, t])
        np.testing.assert_array_equal(np.asarray(state.press_quality), trajectory.press_quality[0, t])
        assert np.asarray(observation).tobytes() == trajectory.observations[0, t + 1].tobytes()
        assert np.asarray(reward).tobytes() == trajectory.rewards[0, t].tobytes()
        assert not bool(terminated) and not bool(truncated)


def test_thousandths_is_the_float32_of_the_quotient_for_every_count_below_2_to_the_24():
    counts = np.arange(2**24, dtype=np.int32)
    expected = (counts / 1000.0).astype(np.float32)
    got = np.asarray(jax.jit(jax_plant.thousandths)(jnp.asarray(counts)))
    differ = np.flatnonzero(got.view(np.uint32) != expected.view(np.uint32))
    assert differ.size == 0, f"{differ.size} counts differ, the first {differ[0]}"


def test_dividing_by_a_constant_in_xla_is_not_exact():
    """Why `thousandths` exists: XLA turns x / 1000 into x * (1/1000), off by an ulp for many x."""
    counts = np.arange(2000, dtype=np.int32)
    divided = np.asarray(jax.jit(lambda n: n.astype(jnp.float32) / 1000.0)(counts))
    assert (divided != (counts / 1000.0).astype(np.float32)).any()


def test_purity_rounding_equals_pythons_round_on_every_fraction_up_to_1000_units():
    totals = np.repeat(np.arange(1, 1001), np.arange(2, 1002))
    true_units = np.concatenate([np.arange(n + 1) for n in range(1, 1001)])
    expected = np.array(
        [round(round(t / n, 2) * 100) for t, n in zip(true_units.tolist(), totals.tolist(), strict=True)]
    )
    got = np.asarray(jax.jit(jax_plant.purity_hundredths)(jnp.asarray(true_units), jnp.asarray(totals)))
    differ = np.flatnonzero(got != expected)
    assert differ.size == 0, f"round({true_units[differ[0]]}/{totals[differ[0]]}, 2): {got[differ[0]]} hundredths"


@pytest.mark.parametrize("n", [200, 600, 2000, 123_400, 9_999_800])
def test_purity_ties_round_as_python_rounds_the_double_quotient(n):
    # 100 t / n = k + 1/2 exactly: Python's round decides on the double nearest t / n.
    true_units = np.array([(2 * k + 1) * n // 200 for k in range(100)])
    expected = [round(round(t / n, 2) * 100) for t in true_units.tolist()]
    got = np.asarray(jax_plant.purity_hundredths(jnp.asarray(true_units), jnp.full(100, n)))
    assert got.tolist() == expected
    assert 0 < sum(e == k + 1 for k, e in enumerate(expected)) < 100  # some ties round up, some down


def test_thresholds_with_more_than_two_decimals_are_refused():
    with pytest.raises(InputError, match="at most two decimals.*0.853.*container A"):
        jax_plant.make_env_params([0], envs.PlantParams(thresholds=(0.853, 0.8, 0.75, 0.7)))


@pytest.mark.parametrize("pool_arg", [[], [-1], [2**31]])
def test_an_empty_seed_pool_or_a_seed_outside_int32_is_refused(pool_arg):
    with pytest.raises(InputError, match="seed_pool"):
        jax_plant.make_env_params(pool_arg)


@pytest.fixture(scope="module")
def gymnax_env():
    return SortingPlantJax([11, 12, 13])


def test_gymnax_reset_draws_every_scenario_from_the_pool(gymnax_env):
    params = gymnax_env.default_params
    keys = jax.random.split(jax.random.key(0), 64)
    observations, states = jax.vmap(gymnax_env.reset, in_axes=(0, None))(keys, params)
    assert set(np.asarray(states.scenario).tolist()) == {0, 1, 2}
    first = envs.simulate(12, np.zeros((1, 1), np.int64), observations=True).observations[0, 0]
    assert (np.asarray(observations) == first).all()  # every scenario starts from the same state


def test_gymnax_episodes_follow_the_drawn_seeds_scenario_and_reset_at_the_horizon(gymnax_env):
    params = gymnax_env.default_params
    key = jax.random.key(1)
    key, reset_key = jax.random.split(key)
    observation, state = gymnax_env.reset(reset_key, params)
    seed = [11, 12, 13][int(state.scenario)]
    actions = np.random.default_rng(2).integers(0, 2, HORIZON)
    rollout = envs.simulate(seed, actions, observations=True, trace=True)
    for t in range(HORIZON):
        key, step_key = jax.random.split(key)
        observation, state, reward, done, info = gymnax_env.step(step_key, state, int(actions[t]), params)
        assert int(info["scenario_seed"]) == seed
        assert np.float32(reward) == np.float32(rollout.rewards[0, t])
        if t < HORIZON - 1:
            assert not bool(done)
            assert np.asarray(observation).tobytes() == rollout.observations[0, t + 1].tobytes()
            np.testing.assert_array_equal(np.asarray(state.plant), rollout.trace.states[0, t])
    assert bool(done) and bool(info["truncated"]) and not bool(info["terminated"])
    assert float(info["discount"]) == 1.0
    assert int(state.time) == 0  # auto-reset into a new episode from the pool
    assert np.asarray(observation).tobytes() == rollout.observations[0, 0].tobytes()


def test_gymnax_horizon_as_termination_sets_terminated_and_a_zero_discount():
    env = SortingPlantJax([11], horizon=3, horizon_as_termination=True)
    params = env.default_params
    _, state = env.reset(jax.random.key(0), params)
    for _ in range(3):
        _, state, _, done, info = env.step(jax.random.key(0), state, 0, params)
    assert bool(done) and bool(info["terminated"]) and not bool(info["truncated"])
    assert float(info["discount"]) == 0.0


def test_gymnax_spaces_are_the_gymnasium_environments(gymnax_env):
    gymnasium_env = envs.SortingPlantEnv()
    box = gymnax_env.observation_space(gymnax_env.default_params)
    np.testing.assert_array_equal(np.asarray(box.low), gymnasium_env.observation_space.low)
    np.testing.assert_array_equal(np.asarray(box.high), gymnasium_env.observation_space.high)
    assert box.shape == (envs.OBS_SIZE,) and box.dtype == jnp.float32
    assert gymnax_env.action_space(gymnax_env.default_params).n == 2 == gymnax_env.num_actions


def test_importing_envs_does_not_import_jax():
    code = "import envs, sys; assert 'jax' not in sys.modules, 'import envs imported jax'"
    subprocess.run([sys.executable, "-c", code], check=True)


def test_jax_is_bounded_to_one_thread_and_caches_compiled_programs():
    import os

    from envs import jax_runtime

    assert "xla_cpu_multi_thread_eigen" in os.environ["XLA_FLAGS"]
    assert jax.config.jax_compilation_cache_dir == str(jax_runtime.cache_dir())


def test_core_state_layout_is_the_one_the_jax_plant_writes():
    # step_plant concatenates the state row in this order.
    layout = [core.TRUE, core.FALSE, core.RESIDUE, core.TIMER, core.PRESS_MATERIAL, core.PRESS_AMOUNT]
    assert layout == [0, 4, 8, 9, 11, 13]
    assert (core.PREVIOUS_MODE, core.MODE_BEFORE, core.STATE_SIZE) == (15, 16, 17)


# The spec's step worked by hand on small states (as tests/test_spec_step.py does for the core).


@pytest.fixture(scope="module")
def no_inflow():
    """EnvParams whose sorters deliver nothing, so that a step only does the bookkeeping."""
    params = jax_plant.make_env_params([0], horizon=20)
    return replace(
        params,
        sort_true=jnp.zeros_like(params.sort_true),
        sort_false=jnp.zeros_like(params.sort_false),
        sort_residue=jnp.zeros_like(params.sort_residue),
    )


def plant_row() -> np.ndarray:
    """A fresh plant's state row: empty containers, idle presses."""
    return np.asarray(jax_plant.initial_env_state(0).plant).copy()


jitted_step_plant = jax.jit(jax_plant.step_plant)


def hand_step(params, row, quality=(0, 0)):
    state = replace(
        jax_plant.initial_env_state(0), plant=jnp.asarray(row, jnp.int32), press_quality=jnp.asarray(quality)
    )
    state, reward = jitted_step_plant(state, 0, params)
    return np.asarray(state.plant), np.asarray(state.press_quality), np.asarray(reward), state


def test_hand_worked_reward_rounds_purities_and_multiplies_shortfalls_by_five(no_inflow):
    row = plant_row()
    row[core.TRUE : core.TRUE + 4] = [80, 0, 9, 2]
    row[core.FALSE : core.FALSE + 4] = [20, 0, 1, 1]
    _, _, reward, state = hand_step(no_inflow, row)
    # A: 0.80 - 0.85 -> -0.25; B empty -> 0; C: 0.90 - 0.75 = 0.15; D: 0.67 - 0.70 -> -0.15
    assert reward.tobytes() == np.float32(-0.25).tobytes()
    terms = np.asarray(jax.jit(jax_plant.observe)(state, no_inflow))[20:24]
    expected = [round(0.8 - 0.85, 2), 0.0, round(0.9 - 0.75, 2), round(0.67 - 0.7, 2)]
    assert terms.tobytes() == np.float32(expected).tobytes()


def test_hand_worked_press_starts_on_the_fullest_container_and_finishes_after_press_time(no_inflow):
    row = plant_row()
    row[core.TRUE], row[core.FALSE], row[core.RESIDUE] = 190, 20, 150
    row, quality, _, _ = hand_step(no_inflow, row)
    assert row[core.TRUE] == row[core.FALSE] == 0 and row[core.RESIDUE] == 150
    assert (row[core.TIMER], row[core.PRESS_MATERIAL], row[core.PRESS_AMOUNT]) == (10, 0, 210)
    assert quality[0] == round(round(190 / 210, 2) * 100)
    for _ in range(9):
        row, quality, _, _ = hand_step(no_inflow, row, quality)
        assert row[core.PRESS_MATERIAL] == 0
    row, quality, _, _ = hand_step(no_inflow, row, quality)
    assert (row[core.TIMER], row[core.PRESS_MATERIAL], row[core.PRESS_AMOUNT], quality[0]) == (0, -1, 0, 0)


def test_hand_worked_second_press_takes_over_and_ties_go_to_the_first_container(no_inflow):
    row = plant_row()
    row[core.TIMER], row[core.PRESS_MATERIAL] = 5, 2
    row[core.FALSE + 1], row[core.RESIDUE] = 201, 201
    row, quality, _, _ = hand_step(no_inflow, row)
    assert (row[core.TIMER + 1], row[core.PRESS_MATERIAL + 1], row[core.PRESS_AMOUNT + 1]) == (10, 1, 201)
    assert quality[1] == 0 and row[core.RESIDUE] == 201 and row[core.TIMER] == 4


def test_hand_worked_no_press_starts_at_exactly_one_bale(no_inflow):
    row = plant_row()
    row[core.TRUE + 3] = 200
    after, _, _, _ = hand_step(no_inflow, row)
    assert after[core.TIMER] == after[core.TIMER + 1] == 0 and after[core.TRUE + 3] == 200
