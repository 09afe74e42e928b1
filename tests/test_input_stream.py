"""The input stream follows the spec's order of generator calls."""

import numpy as np
import pytest
from spec_reference import literal_batches

from envs.scenario import SAMPLE_UNITS, Scenario, _draw_sample


def test_fixed_seed_gives_fixed_batches():
    batches = Scenario(0, 0.05).ensure(5).batches
    assert batches.tolist() == [
        [23, 23, 21, 28],
        [11, 11, 15, 16],
        [19, 15, 14, 14],
        [17, 15, 10, 15],
        [20, 21, 27, 12],
    ]


@pytest.mark.slow
@pytest.mark.parametrize("first_chunk", [1, 37, 150])
def test_batches_equal_the_spec_calls_made_literally(first_chunk):
    for seed in range(0, 400, 3):
        expected = literal_batches(seed, 150)
        scenario = Scenario(seed, 0.05).ensure(first_chunk).ensure(150)
        np.testing.assert_array_equal(scenario.batches, expected, err_msg=f"scenario seed {seed}")


def test_batches_hold_20_to_100_units():
    sizes = np.concatenate([Scenario(seed, 0.05).ensure(200).batches.sum(axis=1) for seed in range(50)])
    assert sizes.min() >= 20 and sizes.max() <= 100
    assert sizes.min() <= 22 and sizes.max() >= 98


def test_pattern_frequencies_are_point_two_three_times_and_point_four():
    g = np.random.default_rng(2024)
    sample = np.zeros(SAMPLE_UNITS, dtype=np.int64)
    draws = 20_000
    patterns = np.array([_draw_sample(g, sample) for _ in range(draws)])
    frequencies = np.bincount(patterns, minlength=5)[1:] / draws
    # Four standard deviations of a binomial proportion at n = 20,000 are about 0.012.
    np.testing.assert_allclose(frequencies, [0.2, 0.2, 0.2, 0.4], atol=0.012)


def test_every_sample_has_100_units_and_dominant_materials_dominate():
    g = np.random.default_rng(7)
    sample = np.zeros(SAMPLE_UNITS, dtype=np.int64)
    dominant = {1: {0, 2}, 2: {1, 3}, 3: {2, 3}}
    for _ in range(2000):
        pattern = _draw_sample(g, sample)
        counts = np.bincount(sample, minlength=4)
        assert counts.sum() == SAMPLE_UNITS
        if pattern in dominant:
            assert set(np.argsort(counts)[-2:]) == dominant[pattern]
            assert counts[list(dominant[pattern])].min() >= 30
        else:
            assert counts.min() >= 20 and counts.max() <= 31
