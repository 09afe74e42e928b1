"""Every study figure shows its data (axes, labels, one series per agent) and renders to a file."""

import matplotlib.pyplot as plt
import numpy as np
import pytest

import envs
from workloads.evaluation import figures


@pytest.fixture
def rng():
    return np.random.default_rng(0)


def render(figure, tmp_path, name) -> None:
    """Save as PNG and SVG, which closes the figure."""
    paths = figures.save_figure(figure, tmp_path / name)
    assert [p[-4:] for p in paths] == [".png", ".svg"]
    assert (tmp_path / f"{name}.png").read_bytes()[:4] == b"\x89PNG"
    assert b"<svg" in (tmp_path / f"{name}.svg").read_bytes()[:2000]
    assert not plt.fignum_exists(figure.number)


def tick_labels(axes) -> list[str]:
    return [label.get_text() for label in axes.get_xticklabels()]


def test_ga_fitness_figure_shows_max_mean_min_and_the_best(tmp_path, rng):
    history = np.sort(rng.normal(size=(26, 3)), axis=1)[:, ::-1]
    figure = figures.ga_fitness_figure(history, "GA")
    (ax,) = figure.axes
    maximum, mean, minimum, best = ax.lines
    np.testing.assert_array_equal(maximum.get_ydata(), history[:, 0])
    np.testing.assert_array_equal(mean.get_ydata(), history[:, 1])
    np.testing.assert_array_equal(minimum.get_ydata(), history[:, 2])
    peak = int(np.argmax(history[:, 0]))
    assert list(best.get_xdata()) == [peak] and list(best.get_ydata()) == [history[peak, 0]]
    assert [t.get_text() for t in ax.get_legend().get_texts()][:3] == ["max", "mean", "min"]
    assert (ax.get_xlabel(), ax.get_ylabel(), ax.get_title()) == ("generation", "fitness (return)", "GA")
    render(figure, tmp_path, "ga")


def test_short_horizon_boxplot_has_a_box_per_agent_in_the_report_order(tmp_path, rng):
    data = {name: rng.normal(i, 1, 50) for i, name in enumerate(["optimum", "random", "ga", "rule_based"])}
    figure = figures.returns_boxplot_figure(data, "15 steps")
    (ax,) = figure.axes
    assert tick_labels(ax) == ["random", "rule_based", "ga", "optimum"]
    means = [line.get_ydata()[0] for line in ax.lines if line.get_marker() == "D"]  # the marked means
    assert means == pytest.approx([data[n].mean() for n in tick_labels(ax)])
    assert (ax.get_ylabel(), ax.get_title()) == ("return", "15 steps")
    render(figure, tmp_path, "short")


def test_demonstration_study_figure_draws_each_agent_per_seed_and_as_a_box(tmp_path, rng):
    seeds = np.arange(10127, 10107, -1)  # given in reverse, drawn in seed order
    returns = {n: rng.normal(size=20) for n in ("random", "rule_based", "ga")}
    figure = figures.demonstration_study_figure(seeds, returns, "demos")
    lines, boxes = figure.axes
    assert [line.get_label() for line in lines.lines] == ["random", "rule_based", "ga"]
    for line in lines.lines:
        np.testing.assert_array_equal(line.get_xdata(), np.arange(10108, 10128))
        np.testing.assert_array_equal(line.get_ydata(), returns[line.get_label()][::-1])
    assert lines.get_xlabel() == "demonstration seed" and tick_labels(boxes) == ["random", "rule_based", "ga"]
    render(figure, tmp_path, "demos")


def test_agent_episodes_figure(tmp_path, rng):
    episodes = {}
    for name in ("rule_based", "ppo"):
        actions = rng.integers(0, 2, 100)
        rollout = envs.simulate(4, actions[None, :], observations=True, trace=True)
        episodes[name] = (rollout.observations[0], rollout.trace, actions)
    figure = figures.agent_episodes_figure(4, episodes)
    assert len(figure.axes) == 6  # a row of purity, mode and container panels per agent
    rows = [figure.axes[i : i + 3] for i in (0, 3)]
    assert [purity.get_ylabel() for purity, _, _ in rows] == ["rule_based", "ppo"]
    for (_, mode, _), name in zip(rows, ("rule_based", "ppo"), strict=True):
        np.testing.assert_array_equal(mode.lines[0].get_ydata(), episodes[name][2])  # the agent's actions
    assert [ax.get_title() for ax in rows[0]] == ["purity (dashed: threshold)", "sensor mode", "container levels"]
    render(figure, tmp_path, "episodes")


def test_optimisation_history_shows_each_trial_and_the_best_so_far(tmp_path):
    scores = [3.0, np.nan, 5.0, 4.0]  # a trial that failed has no score
    figure = figures.optimisation_history_figure(scores, "ga study")
    (ax,) = figure.axes
    trials, best = ax.lines
    assert list(trials.get_xdata()) == [1, 2, 3, 4]
    np.testing.assert_array_equal(trials.get_ydata(), scores)
    assert list(best.get_ydata()) == [3.0, 3.0, 5.0, 5.0]
    assert [t.get_text() for t in ax.get_legend().get_texts()] == ["trial", "best so far"]
    render(figure, tmp_path, "history")


def test_parameter_importance_has_a_bar_per_parameter_the_largest_on_top(tmp_path):
    figure = figures.parameter_importance_figure({"mutation_rate": 0.6, "population_size": 0.3, "elitism": 0.1})
    (ax,) = figure.axes
    figure.canvas.draw()
    labels = [label.get_text() for label in ax.get_yticklabels()]
    assert labels == ["elitism", "population_size", "mutation_rate"]  # bottom to top
    assert [bar.get_width() for bar in ax.patches] == [0.1, 0.3, 0.6]
    assert ax.get_xlabel() == "importance"
    render(figure, tmp_path, "importance")


def test_the_trial_scores_figure_draws_a_cdf_per_group_and_marks_the_reference(tmp_path):
    scores = {"whole budget": np.array([3.0, 1.0, 2.0]), "stopped early": np.array([0.5, np.nan])}
    figure = figures.trial_scores_figure(scores, reference=2.5, reference_label="paper settings")
    (ax,) = figure.axes
    whole, stopped, reference = ax.lines
    np.testing.assert_array_equal(whole.get_xdata(), [1.0, 2.0, 3.0])
    np.testing.assert_allclose(whole.get_ydata(), [1 / 3, 2 / 3, 1.0])
    np.testing.assert_array_equal(stopped.get_xdata(), [0.5])  # a trial without a score is left out
    assert list(reference.get_xdata()) == [2.5, 2.5]
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert labels == ["whole budget (3)", "stopped early (1)", "paper settings"]
    render(figure, tmp_path, "trial-scores")
