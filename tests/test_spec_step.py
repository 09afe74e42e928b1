"""The spec's step, worked by hand on small states."""

import numpy as np
import pytest

import envs
from envs import core
from envs.bales import add_press_output
from envs.core import round2, step_plant
from envs.scenario import _accuracies, _sort_batch, get_scenario

THRESHOLDS = np.array([0.85, 0.80, 0.75, 0.70])


def sort_by_hand_example():
    batch = np.array([10, 10, 10, 10], dtype=np.int64)
    accuracy = np.full(4, 0.8)
    draws = np.zeros((4, 100))
    draws[0, :2] = [0.0, 0.99]  # A's false units: x = 0 -> A; x = 0.99 * 31 -> D
    draws[1, :2] = [0.5, 0.1]  # B's: x = 0.5 * 22 = 11 -> C; x = 0.1 * 21 -> B
    draws[2, :2] = [0.0, 0.0]  # C's: A (1 left), then A is empty so x = 0 -> B
    draws[3, :2] = [0.6, 0.7]  # D's: x = 2.4 of [0,0,2,2] -> D; x = 2.1 of [0,0,2,1] -> D
    return batch, accuracy, draws


def test_sorting_follows_the_stations_and_redistribution_draws():
    batch, accuracy, draws = sort_by_hand_example()
    true_units, false_units = np.zeros(4, dtype=np.int64), np.zeros(4, dtype=np.int64)
    residue = _sort_batch(batch, accuracy, draws, true_units, false_units)
    assert true_units.tolist() == [8, 8, 7, 7]
    assert false_units.tolist() == [2, 2, 2, 2]
    assert residue == 2  # two C units are left for container E
    assert true_units.sum() + false_units.sum() + residue == batch.sum()


def test_true_units_round_half_to_even():
    true_units, false_units = np.zeros(4, dtype=np.int64), np.zeros(4, dtype=np.int64)
    batch = np.array([5, 7, 0, 0], dtype=np.int64)
    _sort_batch(batch, np.array([0.5, 0.5, 0.5, 0.5]), np.zeros((4, 100)), true_units, false_units)
    assert true_units[:2].tolist() == [2, 4]  # 2.5 -> 2 and 3.5 -> 4, as Python's round


def test_accuracy_has_load_term_boost_clipping_and_noise():
    batches = np.array([[10, 10, 15, 15], [25, 25, 25, 25]], dtype=np.int64)
    noise_draws = np.array([[0.5, 0.5, 0.5, 0.5], [0.0, 1.0 - 2**-53, 0.0, 0.0]])
    out = np.empty((2, 2, 4))
    _accuracies(batches, noise_draws, 0.05, out)
    base = 0.8 - 0.2 * 0.5**2  # 50 units arrived: 0.75
    factor = 1 + 0.05 * (0.5 - 1)  # u = -0.025
    np.testing.assert_allclose(out[0, 0], [1.0 * factor, base * factor, 1.0 * factor, base * factor])
    np.testing.assert_allclose(out[0, 1], [base * factor, 1.0 * factor, base * factor, 1.0 * factor])
    # 100 units: base 0.6; boosted 1.1 is clipped to 1 before the noise; u = -n at draw 0
    np.testing.assert_allclose(out[1, 0], [0.95, 0.6 * (1 - 0.05 * 2**-53), 0.95, 0.6 * 0.95])


def fresh_plant():
    states, qualities = core.initial_state(1)
    return states[0], qualities[0]


def step_without_inflow(state, quality, bale_size=200, press_time=10):
    zeros = np.zeros((1, 2, 4), dtype=np.int64)
    events, terms = np.empty((3, 3)), np.empty((2, 4))
    reward = step_plant(
        zeros,
        zeros,
        np.zeros((1, 2), dtype=np.int64),
        0,
        0,
        state,
        quality,
        THRESHOLDS,
        bale_size,
        press_time,
        events,
        terms,
    )
    return reward, events.copy(), terms.copy()


def test_reward_rounds_purities_and_multiplies_shortfalls_by_five():
    state, quality = fresh_plant()
    state[core.TRUE : core.TRUE + 4] = [80, 0, 9, 2]
    state[core.FALSE : core.FALSE + 4] = [20, 0, 1, 1]
    reward, _, terms = step_without_inflow(state, quality)
    # A: 0.80 - 0.85 -> -0.25; B empty -> its threshold -> 0; C: 0.90 - 0.75 = 0.15; D: 0.67 - 0.70 -> -0.15
    np.testing.assert_array_equal(terms[0], [0.8, 0.8, 0.9, 0.67])
    np.testing.assert_array_equal(terms[1], [-0.25, 0.0, 0.15, -0.15])
    expected = round(sum([round((0.8 - 0.85) * 5, 2), 0.0, round(0.9 - 0.75, 2), round((0.67 - 0.70) * 5, 2)]), 2)
    assert reward == expected == -0.25


def test_press_starts_on_the_fullest_container_above_a_bale_and_finishes_after_press_time():
    state, quality = fresh_plant()
    state[core.TRUE] = 190
    state[core.FALSE] = 20
    state[core.RESIDUE] = 150
    _, events, _ = step_without_inflow(state, quality)
    assert events[core.EVENT_STARTED].tolist() == [0, 0, 210]  # container A into press 1
    assert state[core.TRUE] == 0 and state[core.FALSE] == 0 and state[core.RESIDUE] == 150
    assert state[core.TIMER] == 10 and quality[0] == round(190 / 210, 2)
    for _ in range(9):
        _, events, _ = step_without_inflow(state, quality)
        assert events[0, 0] == core.NO_EVENT
    _, events, _ = step_without_inflow(state, quality)
    assert events[0].tolist() == [0, 210, 0.9]
    assert state[core.TIMER] == 0 and state[core.PRESS_MATERIAL] == -1


def test_second_press_takes_over_while_the_first_is_busy_and_ties_go_to_the_first_container():
    state, quality = fresh_plant()
    state[core.TIMER] = 5
    state[core.PRESS_MATERIAL] = 2
    state[core.FALSE + 1] = 201
    state[core.RESIDUE] = 201
    _, events, _ = step_without_inflow(state, quality)
    assert events[core.EVENT_STARTED].tolist() == [1, 1, 201]  # B before E on a tie, into press 2
    assert quality[1] == 0.0 and state[core.RESIDUE] == 201


def test_no_press_starts_at_exactly_one_bale():
    state, quality = fresh_plant()
    state[core.TRUE + 3] = 200
    _, events, _ = step_without_inflow(state, quality)
    assert events[core.EVENT_STARTED, 0] == core.NO_EVENT


def test_bale_log_splits_full_bales_and_places_the_remainder():
    log = {}
    made = add_press_output(log, 0, 450, 0.9, 200)
    assert [(b.size, b.quality_percent) for b in made] == [(200, 90), (250, 90)]  # 50 joins the last bale
    made = add_press_output(log, 0, 330, 0.57, 200)
    assert [(b.size, b.quality_percent) for b in made] == [(200, 57), (130, 57)]  # 130 > 100 is its own bale
    assert [b.size for b in log["A"]] == [200, 250, 200, 130]
    assert [(b.material, b.size) for b in add_press_output(log, 4, 60, 0.0, 200)] == [("E", 60)]


def test_observation_layout_and_scaling():
    actions = np.array([[1, 0, 1, 1]])
    rollout = envs.simulate(5, actions, observations=True)
    s = get_scenario(5, 0.05, 4)
    obs = rollout.observations[0]
    np.testing.assert_array_equal(obs[0, :8], np.float32(0.025))
    np.testing.assert_array_equal(obs[0, 8:12], np.float32(0.8))
    after = obs[4]  # after step index 3
    np.testing.assert_array_equal(after[0:4], (s.batches[3] / 1000).astype(np.float32))
    np.testing.assert_array_equal(after[4:8], (s.batches[2] / 1000).astype(np.float32))
    np.testing.assert_array_equal(after[8:12], s.acc[3, 1].astype(np.float32))  # belt: set by this step's mode
    np.testing.assert_array_equal(after[12:16], (s.batches[1] / 1000).astype(np.float32))
    np.testing.assert_array_equal(after[16:20], s.acc[2, 1].astype(np.float32))  # sorter: previous step's belt
    states = envs.simulate(5, actions, trace=True).trace.states[0, -1]
    for k, threshold in enumerate([0.85, 0.80, 0.75, 0.70]):
        true_units, false_units = states[core.TRUE + k], states[core.FALSE + k]
        p = round(true_units / (true_units + false_units), 2) if true_units + false_units else threshold
        assert after[20 + k] == np.float32(round(p - threshold, 2))
        assert after[24 + 2 * k] == np.float32(true_units / 1000)
        assert after[25 + 2 * k] == np.float32(false_units / 1000)
    assert after[32] == np.float32(states[core.RESIDUE] / 1000)


def test_first_three_sorts_use_the_initial_batches_and_accuracy():
    s = get_scenario(11, 0.05, 4)
    for t in range(3):
        assert s.sort_true[t, 0].sum() + s.sort_false[t, 0].sum() + s.sort_residue[t, 0] == 100
    np.testing.assert_array_equal(s.sort_true[0, 0], s.sort_true[0, 1])
    np.testing.assert_array_equal(s.sort_true[1, 0], s.sort_true[1, 1])
    assert s.sort_true[3, 0].sum() + s.sort_false[3, 0].sum() + s.sort_residue[3, 0] == s.batches[0].sum()


@pytest.mark.parametrize(
    "x", [0.125, 0.375, -0.125, 2.675, 1.005, 0.285, -0.001, 0.0, -0.0, 0.994999, 1e-9, -12.345, 0.7 - 0.85]
)
def test_round2_is_pythons_round_bit_for_bit(x):
    assert np.float64(round2(x)).tobytes() == np.float64(round(x, 2)).tobytes()
