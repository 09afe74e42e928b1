"""Statistics on known inputs."""

import numpy as np
import pytest

from workloads.evaluation.statistics import bootstrap_ci, iqm, paired_comparison


def test_iqm_is_the_mean_of_the_middle_half():
    assert iqm([1, 2, 3, 4, 5, 6, 7, 8]) == 4.5
    assert iqm([0, 0, 1, 1, 1, 1, 100, -100]) == 0.75  # middle four of the sorted values: 0, 1, 1, 1


def test_bootstrap_interval_covers_the_true_mean_about_95_percent_of_the_time():
    rng = np.random.default_rng(0)
    covered = 0
    for trial in range(300):
        sample = rng.normal(5.0, 2.0, size=60)
        low, high = bootstrap_ci(sample, "mean", samples=2000, seed=trial)
        covered += low <= 5.0 <= high
    assert 0.90 <= covered / 300 <= 0.99


@pytest.mark.parametrize(
    "shift, verdict",
    [(1.0, "holds"), (-1.0, "does not hold"), (0.0, "inconclusive")],
)
def test_paired_comparison_signs(shift, verdict):
    rng = np.random.default_rng(1)
    b = rng.normal(10, 5, size=100)
    a = b + shift + rng.normal(0, 0.1, size=100)
    result = paired_comparison("a > b", "a", "b", a, b, samples=2000)
    assert result.verdict == verdict
    assert np.sign(result.mean_difference) == np.sign(shift) or shift == 0
    if shift:
        assert result.p_value < 1e-6


def test_paired_comparison_refuses_unpaired_values():
    with pytest.raises(ValueError, match="equal length"):
        paired_comparison("x", "a", "b", [1, 2], [1])
