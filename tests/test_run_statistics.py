"""Statistics over training runs x scenario seeds, checked against rliable's definitions written out
by hand, and the figures drawn from them."""

import json
from collections import OrderedDict

import numpy as np
import pytest
from matplotlib.collections import PathCollection, PolyCollection
from matplotlib.container import ErrorbarContainer
from scipy import stats

from workloads.evaluation import run_statistics
from workloads.evaluation.run_figures import (
    agents_over_runs_figure,
    conditions_figure,
    learning_curve_bands_figure,
    performance_profile_figure,
    probability_of_improvement_figure,
)
from workloads.evaluation.run_statistics import (
    PairedRunComparison,
    aggregate_ci,
    apply_holm,
    area_under_curve,
    as_score_matrix,
    bootstrap_distribution,
    compare_runs_paired,
    contrast,
    curve_band,
    holm,
    iqm,
    performance_profile,
    probability_of_improvement,
    steps_to_reach,
    summarise_runs,
)


def test_one_run_of_scores_becomes_a_single_row():
    matrix = as_score_matrix([1.0, 2.0, 3.0])
    assert matrix.shape == (1, 3)


@pytest.mark.parametrize(
    "values, message",
    [
        ([[1.0, 2.0], [3.0]], "same seeds"),
        ([[1.0, float("nan")]], "NaN or infinite, the first at run 0, seed column 1"),
        ([], "no scores"),
        (np.zeros((2, 2, 2)), "got shape"),
    ],
)
def test_score_matrix_refuses_ragged_missing_or_empty_scores(values, message):
    with pytest.raises(ValueError, match=message):
        as_score_matrix(values, "ppo")


def test_iqm_trims_all_runs_and_seeds_pooled():
    # rliable's aggregate_iqm: trim_mean over the flattened matrix. Pooled and sorted the eight
    # scores are 0 0 0 1 2 3 4 100; cutting int(0.25 * 8) = 2 at each end leaves 0 1 2 3.
    assert iqm([[0, 0, 0, 100], [1, 2, 3, 4]]) == 1.5
    # ten scores 1..10: int(2.5) = 2 cut at each end, the mean of 3..8
    assert iqm(np.arange(1.0, 11.0).reshape(2, 5)) == 5.5


def test_mean_is_the_mean_over_seeds_of_the_per_seed_run_means():
    # rliable's aggregate_mean: per-seed means 2 and 4, then their mean
    assert aggregate_ci([[1, 2], [3, 6]], "mean", samples=10)[0] == 3.0


def test_probability_of_improvement_counts_ties_as_half_per_seed_then_averages_over_seeds():
    x = [[1, 5], [3, 6]]  # two runs on two seeds
    y = [[2, 5]]  # one run
    # seed 0: 1 > 2 no, 3 > 2 yes -> 1/2; seed 1: 5 = 5 half, 6 > 5 yes -> 1.5/2; mean over seeds
    assert probability_of_improvement(x, y, samples=10)[0] == pytest.approx((0.5 + 0.75) / 2)


def test_an_agent_improves_on_itself_with_probability_one_half():
    scores = np.random.default_rng(0).normal(size=(3, 20))
    point, low, high = probability_of_improvement(scores, scores, samples=500)
    assert point == 0.5 and low <= 0.5 <= high


def test_performance_profile_is_the_fraction_of_scores_strictly_above_each_tau():
    profile, low, high = performance_profile({"a": [[1, 2], [3, 4]]}, [0, 2, 4], samples=200)["a"]
    np.testing.assert_array_equal(profile, [1.0, 0.5, 0.0])
    assert (low <= profile).all() and (profile <= high).all()


def test_bootstrap_of_the_mean_redraws_whole_runs_and_seeds():
    # Drawing R rows and S columns independently, the resampled mean has variance
    # (total + (S - 1) row + (R - 1) column) / (R S), with total, row and column the population
    # variances of the cells, of the run means and of the seed means. Redrawing runs within each
    # seed instead (rliable's default) would shrink the run term S-fold.
    matrix = np.array([[0.0, 1, 3, 2], [5, 7, 6, 9], [2, 2, 4, 1]])
    runs, seeds = matrix.shape
    expected = (matrix.var() + (seeds - 1) * matrix.mean(1).var() + (runs - 1) * matrix.mean(0).var()) / matrix.size
    resampled = bootstrap_distribution(matrix, "mean", samples=40_000, seed=3)
    assert resampled.mean() == pytest.approx(matrix.mean(), abs=0.03)
    assert resampled.var() == pytest.approx(expected, rel=0.04)  # Monte Carlo error of the variance is about 0.7%


@pytest.mark.parametrize("statistic", ["mean", "iqm"])
@pytest.mark.parametrize("runs", [1, 4])
def test_one_run_or_identical_runs_reduce_to_a_plain_seed_bootstrap(monkeypatch, statistic, runs):
    monkeypatch.setattr(run_statistics, "_CHUNK_CELLS", 10**9)  # one chunk: the plain bootstrap draws once too
    returns = np.random.default_rng(1).normal(10, 4, size=40)
    rng = np.random.default_rng(7)
    resamples = returns[rng.integers(0, returns.size, size=(2000, returns.size))]
    estimates = resamples.mean(axis=1) if statistic == "mean" else stats.trim_mean(resamples, 0.25, axis=1)
    plain_low, plain_high = np.quantile(estimates, [0.025, 0.975])
    _, low, high = aggregate_ci(np.tile(returns, (runs, 1)), statistic, samples=2000, seed=7)
    assert (low, high) == pytest.approx((plain_low, plain_high), rel=1e-12)


def test_intervals_are_deterministic_for_a_seed_and_change_with_it():
    a, b = np.random.default_rng(2).normal(size=(2, 4, 30))
    first = compare_runs_paired("a > b", "a", "b", a, b, samples=500, seed=5)
    assert compare_runs_paired("a > b", "a", "b", a, b, samples=500, seed=5) == first
    assert compare_runs_paired("a > b", "a", "b", a, b, samples=500, seed=6).ci_low != first.ci_low
    assert aggregate_ci(a, samples=500, seed=5) == aggregate_ci(a, samples=500, seed=5)


def test_summary_row_is_json_ready_and_uses_the_resamples_of_aggregate_ci():
    matrix = np.random.default_rng(3).normal(5, 2, size=(3, 50))
    row = summarise_runs(matrix, samples=1000, seed=4)
    json.dumps(row)
    assert (row["n_runs"], row["n_seeds"]) == (3, 50)
    assert row["run_means"] == pytest.approx(matrix.mean(axis=1).tolist())
    assert row["std"] == pytest.approx(matrix.mean(axis=0).std(ddof=1))
    assert (row["iqm"], row["iqm_ci_low"], row["iqm_ci_high"]) == aggregate_ci(matrix, "iqm", 1000, seed=4)
    assert (row["mean"], row["mean_ci_low"], row["mean_ci_high"]) == aggregate_ci(matrix, "mean", 1000, seed=4)


def test_a_matrix_summarised_again_is_not_resampled_again_and_a_changed_cell_is(monkeypatch):
    computed, summary = [], run_statistics._summary
    monkeypatch.setattr(run_statistics, "_summary", lambda *args: computed.append(args) or summary(*args))
    matrix = np.random.default_rng(8).normal(5, 2, size=(3, 40))
    first = summarise_runs(matrix, samples=400, seed=1)
    first["run_means"].append(99.0)  # a caller's edit of its row is its own
    assert summarise_runs(matrix.copy(), samples=400, seed=1) == summarise_runs(matrix, samples=400, seed=1)
    assert summarise_runs(matrix, samples=400, seed=1)["run_means"] == pytest.approx(matrix.mean(axis=1).tolist())
    assert len(computed) == 1
    matrix[2, 39] += 1.0
    assert summarise_runs(matrix, samples=400, seed=1)["mean"] == pytest.approx(matrix.mean())
    summarise_runs(matrix, samples=400, seed=2)
    summarise_runs(matrix[:, :39], samples=400, seed=2)
    assert len(computed) == 4


def test_the_probability_of_improvement_of_many_runs_draws_many_resamples_at_once(monkeypatch):
    # Its chunk holds (resamples, R_x * R_y) run-pair weights and (resamples, S) seed counts; sized
    # by R_x * R_y * S instead, 20 runs a side on 500 seeds drew one resample at a time.
    draws, counts = [], run_statistics._counts
    monkeypatch.setattr(run_statistics, "_counts", lambda *args: draws.append(args[2]) or counts(*args))
    x, y = np.random.default_rng(4).normal(size=(2, 20, 500))
    probability_of_improvement(x, y, samples=1000)
    per_chunk = run_statistics._CHUNK_CELLS // 500
    assert sum(draws) == 3 * 1000 and max(draws) == per_chunk and len(draws) == 3 * -(-1000 // per_chunk)


def _synthetic_pair(rng, runs=5, seeds=50, difference=1.0):
    """Two agents on the same seeds: shared seed difficulty (cancels in the pairing), a per-run
    offset (each training run's luck), agent-by-seed effects and per-episode noise."""
    difficulty = rng.normal(0, 10, size=seeds)

    def agent(mean):
        run_luck = rng.normal(0, 1.0, size=(runs, 1))
        return mean + difficulty + run_luck + rng.normal(0, 2.0, size=seeds) + rng.normal(0, 3.0, size=(runs, seeds))

    return agent(difference), agent(0.0)


def test_two_level_interval_covers_the_true_difference_at_about_the_nominal_rate():
    # 400 seeded draws, 1000 resamples each. On this design the 95% interval covers 94.1% of the
    # time (measured over 4000 draws; the percentile bootstrap over 5 runs is a little narrow). The
    # binomial sd over 400 draws is 0.012, so [0.89, 0.99] is about 4 sd around 0.94: no flake when
    # the random stream changes, yet a seed-only bootstrap that ignores the run-to-run spread
    # (about 0.75 here) or an interval twice too wide (about 0.999) fails.
    rng = np.random.default_rng(2024)
    covered = 0
    for draw in range(400):
        a, b = _synthetic_pair(rng)
        result = compare_runs_paired("a > b", "a", "b", a, b, samples=1000, seed=draw)
        covered += result.ci_low <= 1.0 <= result.ci_high
    assert 0.89 <= covered / 400 <= 0.99


def test_a_difference_made_of_one_lucky_run_is_inconclusive():
    rng = np.random.default_rng(5)
    difficulty = rng.normal(0, 10, size=500)
    b = difficulty + rng.normal(0, 1, size=(5, 500))
    a = difficulty + rng.normal(0, 1, size=(5, 500))
    a[0] += 10.0  # one run is far better on every seed; the other four are as good as b
    result = compare_runs_paired("a > b", "a", "b", a, b, samples=2000)
    assert result.mean_difference == pytest.approx(2.0, abs=0.2)
    assert result.ci_low <= 0.1 and result.p_value > 0.05
    assert result.verdict == "inconclusive"


@pytest.mark.parametrize("shift, verdict", [(3.0, "holds"), (-3.0, "reversed")])
def test_a_difference_shared_by_every_run_holds_or_is_reversed(shift, verdict):
    rng = np.random.default_rng(6)
    difficulty = rng.normal(0, 10, size=200)
    b = difficulty + rng.normal(0, 1, size=(5, 200))
    a = difficulty + shift + rng.normal(0, 0.3, size=(5, 1)) + rng.normal(0, 1, size=(5, 200))
    result = compare_runs_paired("a > b", "a", "b", a, b, samples=2000)
    assert result.verdict == verdict and result.p_value < 0.01


def test_a_learner_is_compared_with_a_single_run_baseline():
    rng = np.random.default_rng(7)
    baseline = rng.normal(0, 5, size=100)
    learner = baseline + 2.0 + rng.normal(0, 0.2, size=(4, 1)) + rng.normal(0, 1, size=(4, 100))
    result = compare_runs_paired("ppo > rule_based", "ppo", "rule_based", learner, baseline, samples=2000)
    assert (result.n_runs_a, result.n_runs_b, result.n_seeds) == (4, 1, 100)
    assert result.verdict == "holds"


def test_one_run_a_side_is_compared_by_a_plain_bootstrap_of_the_paired_differences(monkeypatch):
    # Two single runs (the tuned and the paper's GA) over the same seeds: only the seeds are
    # redrawn, once for both, so the interval is the percentile bootstrap of per-seed differences.
    monkeypatch.setattr(run_statistics, "_CHUNK_CELLS", 10**9)  # one chunk: the plain bootstrap draws once too
    rng = np.random.default_rng(11)
    b = rng.normal(30, 5, size=60)
    a = b + rng.normal(1.0, 2.0, size=60)
    draws = np.random.default_rng(4).integers(0, 60, size=(2000, 60))
    estimates = (a - b)[draws].mean(axis=1)
    result = compare_runs_paired("a > b", "a", "b", a, b, samples=2000, seed=4)
    assert (result.n_runs_a, result.n_runs_b, result.n_seeds) == (1, 1, 60)
    assert result.mean_difference == pytest.approx((a - b).mean())
    assert (result.ci_low, result.ci_high) == pytest.approx(tuple(np.quantile(estimates, [0.025, 0.975])), rel=1e-9)
    centred = estimates - (a - b).mean()
    assert result.p_value == pytest.approx((1 + np.count_nonzero(np.abs(centred) >= abs((a - b).mean()))) / 2001)


@pytest.mark.parametrize("shift, verdict", [(1.0, "holds"), (-1.0, "reversed"), (0.0, "no difference")])
def test_one_run_a_side_holds_is_reversed_or_shows_no_difference(shift, verdict):
    rng = np.random.default_rng(1)
    b = rng.normal(10, 5, size=100)
    a = b + shift + rng.normal(0, 0.1, size=100)
    result = compare_runs_paired("a > b", "a", "b", a, b, samples=2000)
    assert result.verdict == verdict
    if shift:
        assert result.p_value == pytest.approx(1 / 2001)  # no resample as far from the observed as 0


def test_a_two_term_contrast_is_the_paired_comparison():
    a, b = _synthetic_pair(np.random.default_rng(8))
    pair = compare_runs_paired("a > b", "a", "b", a, b, samples=1500, seed=3)
    c = contrast("a > b", [(1, "a", a), (-1, "b", b)], samples=1500, seed=3)
    assert (c.estimate, c.ci_low, c.ci_high, c.p_value, c.equivalence_p, c.verdict) == (
        pair.mean_difference,
        pair.ci_low,
        pair.ci_high,
        pair.p_value,
        pair.equivalence_p,
        pair.verdict,
    )
    assert c.terms == ((1.0, "a", 5), (-1.0, "b", 5)) and c.n_seeds == a.shape[1]


def _condition(rng, difficulty, shift, runs=5):
    """One learner under one condition: shared seed difficulty, its own run luck and noise."""
    seeds = difficulty.size
    return difficulty + shift + rng.normal(0, 0.3, size=(runs, 1)) + rng.normal(0, 1, size=(runs, seeds))


@pytest.mark.parametrize("effect, verdict", [(-3.0, "reversed"), (0.0, "no difference")])
def test_an_interaction_contrast_finds_what_a_condition_changes_in_a_difference(effect, verdict):
    # x - y is +2 under condition A; condition B adds `effect` to x only. The seeds' difficulty,
    # shared by all four, is ten times the noise and cancels in the paired resamples.
    rng = np.random.default_rng(9)
    difficulty = rng.normal(0, 10, size=300)
    x_a, y_a = _condition(rng, difficulty, 2.0), _condition(rng, difficulty, 0.0)
    x_b, y_b = _condition(rng, difficulty, 2.0 + effect), _condition(rng, difficulty, 0.0)
    terms = [(1, "x_b", x_b), (-1, "y_b", y_b), (-1, "x_a", x_a), (1, "y_a", y_a)]
    c = contrast("(x - y) in b minus in a", terms, samples=2000)
    expected = x_b.mean() - y_b.mean() - x_a.mean() + y_a.mean()
    assert c.estimate == pytest.approx(expected) and abs(c.estimate - effect) < 0.6
    assert c.ci_low <= c.estimate <= c.ci_high and c.ci_high - c.ci_low < 2.0  # the difficulty cancelled
    assert c.verdict == verdict


def test_a_contrast_refuses_no_terms_other_seeds_and_bad_weights():
    with pytest.raises(ValueError, match="at least one term"):
        contrast("c", [])
    with pytest.raises(ValueError, match="same seeds"):
        contrast("c", [(1, "x", np.zeros((2, 5))), (-1, "y", np.zeros((3, 4)))])
    with pytest.raises(ValueError, match="weights must be finite"):
        contrast("c", [(float("nan"), "x", np.zeros((2, 5)))])


def test_paired_comparison_refuses_agents_scored_on_different_seeds():
    with pytest.raises(ValueError, match="same seeds"):
        compare_runs_paired("a > b", "a", "b", np.zeros((2, 5)), np.zeros((2, 4)))


def test_holm_steps_down_monotone_and_capped_at_one():
    # sorted 0.005 0.01 0.03 0.04 times 4 3 2 1 -> 0.02 0.03 0.06 0.04, made monotone -> 0.06 for the last
    np.testing.assert_allclose(holm([0.01, 0.04, 0.03, 0.005]), [0.03, 0.06, 0.06, 0.02])
    np.testing.assert_allclose(holm([0.5, 0.9]), [1.0, 1.0])


def _comparison(claim, p_value, equivalence_p, ci=(0.5, 1.5)):
    return PairedRunComparison(
        claim=claim,
        a="a",
        b="b",
        n_runs_a=5,
        n_runs_b=5,
        n_seeds=500,
        mean_difference=sum(ci) / 2,
        ci_low=ci[0],
        ci_high=ci[1],
        confidence=0.95,
        p_value=p_value,
        equivalence_margin=1.0,
        equivalence_p=equivalence_p,
        adjusted_p=p_value,
        adjusted_equivalence_p=equivalence_p,
        verdict="holds" if p_value < 0.05 else "inconclusive",
    )


def test_holm_is_applied_across_the_family_of_claims():
    family = [_comparison(f"claim {i}", 0.02, 1.0) for i in range(3)] + [_comparison("strong", 0.001, 1.0)]
    assert all(c.verdict == "holds" for c in family)  # each claim alone
    adjusted = apply_holm(family, 0.95)
    # 8 p-values (4 difference, 4 equivalence): 0.001 * 8, then 0.02 * 7 for the three weak claims
    assert [c.adjusted_p for c in adjusted] == pytest.approx([0.14, 0.14, 0.14, 0.008])
    assert [c.verdict for c in adjusted] == ["inconclusive"] * 3 + ["holds"]
    assert [c.p_value for c in adjusted] == [0.02, 0.02, 0.02, 0.001]  # the raw p-values are kept


def test_no_difference_needs_the_adjusted_equivalence_test_to_pass():
    near_zero = (-0.2, 0.2)
    passing = apply_holm([_comparison("x", 0.6, 0.001, near_zero), _comparison("y", 0.7, 0.002, near_zero)], 0.95)
    assert [c.verdict for c in passing] == ["no difference"] * 2
    failing = apply_holm([_comparison("x", 0.6, 0.03, near_zero), _comparison("y", 0.7, 0.04, near_zero)], 0.95)
    assert [c.verdict for c in failing] == ["inconclusive"] * 2


def test_holm_refuses_a_family_of_intervals_at_another_confidence():
    with pytest.raises(ValueError, match="confidence 0.95, not 0.9"):
        apply_holm([_comparison("x", 0.01, 1.0)], 0.9)


def _differences(mean, spread, seeds=100):
    """Per-seed differences with exactly this mean and sample sd (standardised noise)."""
    noise = np.random.default_rng(8).normal(size=seeds)
    return mean + spread * (noise - noise.mean()) / noise.std()


def test_no_difference_is_written_when_both_one_sided_tests_pass():
    b = np.random.default_rng(9).normal(0, 10, size=100)
    result = compare_runs_paired("a > b", "a", "b", b + _differences(0.0, 0.5), b, samples=4000)
    assert -1.0 < result.ci_low < result.ci_high < 1.0 and result.equivalence_p < 0.05
    assert result.verdict == "no difference"


@pytest.mark.parametrize("mean", [0.5, -0.5])
def test_no_difference_is_not_written_when_only_one_one_sided_test_passes(mean):
    # interval about mean +- 0.8: on one side the margin is surely not crossed, on the other it may be
    b = np.random.default_rng(9).normal(0, 10, size=100)
    result = compare_runs_paired("a > b", "a", "b", b + _differences(mean, 4.0), b, samples=4000)
    safe, crossing = (result.ci_low, result.ci_high) if mean > 0 else (-result.ci_high, -result.ci_low)
    assert safe > -1.0 and crossing > 1.0
    assert result.p_value >= 0.05 and result.equivalence_p >= 0.05
    assert result.verdict == "inconclusive"


def test_curve_band_interpolates_runs_onto_their_common_steps():
    curves = [([0, 10, 20], [0.0, 1.0, 2.0]), ([0, 5, 20, 30], [0.0, 3.0, 4.0, 9.0])]
    grid, mean, low, high = curve_band(curves, confidence=0.95)
    np.testing.assert_array_equal(grid, [0, 5, 10, 20])  # 30 lies beyond the first run
    run_0 = np.array([0.0, 0.5, 1.0, 2.0])
    run_1 = np.array([0.0, 3.0, 3.0 + 1.0 / 3.0, 4.0])
    np.testing.assert_allclose(mean, (run_0 + run_1) / 2)
    half = stats.t.ppf(0.975, 1) * np.abs(run_0 - run_1) / 2  # t with 1 df times sd / sqrt(2)
    np.testing.assert_allclose(high - mean, half)
    np.testing.assert_allclose(mean - low, half)


def test_curve_band_of_one_run_has_no_band():
    grid, mean, low, high = curve_band([([0, 10], [1.0, 2.0])])
    np.testing.assert_array_equal(mean, [1.0, 2.0])
    assert np.isnan(low).all() and np.isnan(high).all()


def test_curve_band_refuses_runs_without_a_common_step_range():
    with pytest.raises(ValueError, match="share no step range"):
        curve_band([([0, 5], [0, 1]), ([10, 20], [0, 1])])


def test_area_under_curve_is_the_average_return_over_the_step_range():
    # trapezoids: 10 * (0 + 2) / 2 + 20 * 2 = 50 over 30 steps
    assert area_under_curve([0, 10, 30], [0.0, 2.0, 2.0]) == pytest.approx(50 / 30)


def test_steps_to_reach_is_the_first_evaluation_at_the_threshold_or_none():
    assert steps_to_reach([0, 10, 20, 30], [0.0, 2.0, 1.0, 3.0], 2.0) == 10.0
    assert steps_to_reach([0, 10], [0.0, 2.0], 2.5) is None


def _legend_texts(ax):
    return [t.get_text() for t in ax.get_legend().get_texts()]


def test_value_at_is_the_last_evaluation_by_then_or_none_before_the_first():
    seconds, values = [10.0, 20.0, 40.0], [1.0, 5.0, 3.0]
    assert run_statistics.value_at(seconds, values, 9.9) is None
    assert [run_statistics.value_at(seconds, values, t) for t in (10.0, 39.9, 40.0, 1e9)] == [1.0, 5.0, 3.0, 3.0]
    with pytest.raises(ValueError, match="increase strictly"):
        run_statistics.value_at([2.0, 1.0], [0.0, 0.0], 1.5)


def test_performance_profile_figure_shows_one_profile_and_band_per_agent(tmp_path):
    rng = np.random.default_rng(10)
    taus = np.linspace(-3, 3, 13)
    profiles = performance_profile({"ppo": rng.normal(size=(3, 40)), "rule_based": rng.normal(size=40)}, taus, 300)
    figure = performance_profile_figure(taus, profiles, "profiles")
    ax = figure.axes[0]
    assert ax.get_title() == "profiles"
    assert "τ" in ax.get_xlabel() and "fraction" in ax.get_ylabel()
    assert [line.get_label() for line in ax.get_lines()] == ["ppo", "rule_based"]
    np.testing.assert_array_equal(ax.get_lines()[0].get_ydata(), profiles["ppo"][0])
    assert sum(isinstance(c, PolyCollection) for c in ax.collections) == 2
    figure.savefig(tmp_path / "profiles.png")


def test_probability_of_improvement_figure_shows_one_interval_per_pair(tmp_path):
    rows = [
        {"a": "ppobc", "b": "ppo", "probability": 0.7, "ci_low": 0.6, "ci_high": 0.8},
        {"a": "ppo", "b": "rule_based", "probability": 0.4, "ci_low": 0.3, "ci_high": 0.55},
    ]
    figure = probability_of_improvement_figure(rows, "improvement")
    ax = figure.axes[0]
    assert ax.get_title() == "improvement"
    assert [t.get_text() for t in ax.get_yticklabels()] == ["ppobc > ppo", "ppo > rule_based"]
    (bars,) = [c for c in ax.containers if isinstance(c, ErrorbarContainer)]
    np.testing.assert_array_equal(bars.lines[0].get_xdata(), [0.7, 0.4])
    # the label reads with the rows, whatever a and b mean to the caller (compare calls its runs a and b)
    assert "the left agent scores above the right one" in ax.get_xlabel() and ax.get_xlim() == (0, 1)
    figure.savefig(tmp_path / "improvement.png")


def test_agents_over_runs_figure_shows_intervals_and_a_dot_per_run(tmp_path):
    rng = np.random.default_rng(11)
    shapes = {"rule_based": (1, 30), "ppo": (3, 30), "ppobc": (5, 30)}
    rows = [{"agent": name, **summarise_runs(rng.normal(size=shape), samples=300)} for name, shape in shapes.items()]
    figure = agents_over_runs_figure(rows, 0.95, "agents over runs")
    iqm_ax, mean_ax = figure.axes
    assert figure.get_suptitle() == "agents over runs"
    assert "interquartile mean" in iqm_ax.get_title() and "95%" in mean_ax.get_title()
    for ax in (iqm_ax, mean_ax):
        assert [t.get_text() for t in ax.get_xticklabels()] == list(shapes)
    (dots,) = [c for c in mean_ax.collections if isinstance(c, PathCollection)]
    assert len(dots.get_offsets()) == 1 + 3 + 5
    np.testing.assert_allclose(np.asarray(dots.get_offsets())[:, 1], [m for r in rows for m in r["run_means"]])
    figure.savefig(tmp_path / "agents.png")


def test_conditions_figure_shows_each_agent_under_each_condition_with_its_runs(tmp_path):
    rng = np.random.default_rng(12)
    summaries = {
        label: {name: summarise_runs(rng.normal(shift, size=(runs, 20)), samples=300) for name in ("dqn", "dqnrb")}
        for label, shift, runs in (("truncation", 0.0, 5), ("termination", 3.0, 3))
    }
    figure = conditions_figure(summaries, 0.95, "two conditions")
    (ax,) = figure.axes
    assert ax.get_title() == "two conditions" and [t.get_text() for t in ax.get_xticklabels()] == ["dqn", "dqnrb"]
    assert [t.get_text() for t in ax.get_legend().get_texts()] == ["truncation", "termination"]
    bars = [c for c in ax.containers if isinstance(c, ErrorbarContainer)]
    for container, rows in zip(bars, summaries.values(), strict=True):
        np.testing.assert_allclose(container.lines[0].get_ydata(), [rows[n]["mean"] for n in ("dqn", "dqnrb")])
    dots = [c for c in ax.collections if isinstance(c, PathCollection)]
    assert [len(d.get_offsets()) for d in dots] == [2 * 5, 2 * 3]
    figure.savefig(tmp_path / "conditions.png")
    with pytest.raises(ValueError, match="lacks"):
        conditions_figure({"a": {"dqn": {"mean": 1.0}}})


def test_conditions_figure_adds_a_panel_of_contrasts_against_zero():
    summaries = {"a": {"dqn": summarise_runs(np.arange(20.0).reshape(2, 10), samples=100)}}
    contrasts = [
        {"label": "dqnrb - dqn in a", "mean_difference": -0.3, "ci_low": -1.2, "ci_high": 0.6},
        {"label": "dqnrb - dqn change (b - a)", "mean_difference": 2.0, "ci_low": 1.0, "ci_high": 3.5},
    ]
    figure = conditions_figure(summaries, contrasts=contrasts)
    _, panel = figure.axes
    assert [t.get_text() for t in panel.get_yticklabels()] == [row["label"] for row in contrasts]
    (bars,) = [c for c in panel.containers if isinstance(c, ErrorbarContainer)]
    np.testing.assert_allclose(bars.lines[0].get_xdata(), [-0.3, 2.0])
    (segments,) = bars.lines[2]  # the horizontal intervals, one per row
    np.testing.assert_allclose([seg[:, 0] for seg in segments.get_segments()], [[-1.2, 0.6], [1.0, 3.5]])
    with pytest.raises(ValueError, match="contrast row 0 lacks"):
        conditions_figure(summaries, contrasts=[{"label": "x"}])


def test_learning_curve_bands_figure_draws_a_mean_per_learner_and_bands_over_runs(tmp_path):
    steps = np.array([0, 1_000, 10_000, 100_000])
    bands = {
        "ppo": curve_band([(steps, [0.0, 1.0, 2.0, 3.0]), (steps, [0.0, 2.0, 3.0, 5.0])]),
        "bc": curve_band([(steps, [0.0, 0.5, 0.5, 0.5])]),  # one run: a line without a band
    }
    figure = learning_curve_bands_figure(bands, "curves")
    ax = figure.axes[0]
    assert ax.get_title() == "curves" and ax.get_xscale() == "log"
    assert "steps" in ax.get_xlabel() and "mean over runs" in ax.get_ylabel()
    assert _legend_texts(ax) == ["ppo", "bc"]
    np.testing.assert_array_equal(ax.get_lines()[0].get_xdata(), steps[1:])  # step 0 has no place on a log axis
    assert sum(isinstance(c, PolyCollection) for c in ax.collections) == 1
    figure.savefig(tmp_path / "curves.png")


def test_every_bootstrap_runs_blas_on_one_thread_and_gives_the_caller_its_threads_back(monkeypatch):
    # Beside other work, OpenBLAS's threads waiting for a core made the bootstrap's small products
    # several times slower; the threads a caller set must hold again afterwards.
    from threadpoolctl import threadpool_info, threadpool_limits

    def blas_threads() -> set[int]:
        return {pool["num_threads"] for pool in threadpool_info() if pool["user_api"] == "blas"}

    seen, counts = [], run_statistics._counts

    def spy(*args):
        seen.append(blas_threads())
        return counts(*args)

    monkeypatch.setattr(run_statistics, "_counts", spy)
    monkeypatch.setattr(run_statistics, "_SUMMARIES", OrderedDict())  # a summary kept from before draws nothing
    rng = np.random.default_rng(3)
    x, y = rng.normal(20, 5, (4, 60)), rng.normal(19, 5, (3, 60))
    with threadpool_limits(2, user_api="blas"):
        before = blas_threads()
        calls = {
            "summarise_runs": lambda: summarise_runs(x, samples=300),
            "aggregate_ci": lambda: aggregate_ci(x, samples=300),
            "probability_of_improvement": lambda: probability_of_improvement(x, y, samples=300),
            "performance_profile": lambda: performance_profile({"x": x}, [15.0, 20.0], samples=300),
            "compare_runs_paired": lambda: compare_runs_paired("x > y", "x", "y", x, y, samples=300),
        }
        for name, call in calls.items():
            seen.clear()
            call()
            assert seen and all(threads == {1} for threads in seen), (name, seen)
        assert blas_threads() == before
