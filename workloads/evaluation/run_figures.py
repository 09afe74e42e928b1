"""Figures over replicated training runs; each function returns a matplotlib Figure and never shows or
saves it itself. Agents appear in the order given: the caller (the report) orders them."""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402
from matplotlib.ticker import NullFormatter  # noqa: E402

PROBABILITY_KEYS = ("a", "b", "probability", "ci_low", "ci_high")
SUMMARY_KEYS = ("agent", "mean", "mean_ci_low", "mean_ci_high", "iqm", "iqm_ci_low", "iqm_ci_high", "run_means")


def performance_profile_figure(
    taus, profiles: Mapping[str, tuple[np.ndarray, np.ndarray, np.ndarray]], title: str = ""
) -> Figure:
    """Performance profiles: per agent, the fraction of its runs x seeds scores above each return
    threshold tau, with its bootstrap band. profiles is run_statistics.performance_profile's
    result on the same taus. Raises ValueError for no agents or a profile of another length."""
    taus = np.asarray(taus, dtype=float)
    if not profiles:
        raise ValueError("performance_profile_figure needs at least one agent's profile")
    figure, ax = plt.subplots(figsize=(8, 4.5), constrained_layout=True)
    for name, (profile, low, high) in profiles.items():
        if not len(profile) == len(low) == len(high) == taus.size:
            raise ValueError(f"{name}: its profile has {len(profile)} points for {taus.size} thresholds")
        (line,) = ax.plot(taus, profile, lw=2, label=name)
        ax.fill_between(taus, low, high, color=line.get_color(), alpha=0.15)
    ax.set_xlabel("return threshold τ")
    ax.set_ylabel("fraction of runs × seeds with return > τ")
    ax.set_ylim(-0.02, 1.02)
    ax.grid(alpha=0.3)
    ax.legend(fontsize="small")
    ax.set_title(title)
    return figure


def probability_of_improvement_figure(rows: Sequence[Mapping], title: str = "") -> Figure:
    """One row per pair: the probability that agent a scores above agent b on a seed, with its
    bootstrap interval, against the 0.5 of no preference. rows carry a, b, probability, ci_low,
    ci_high. Raises ValueError for no rows or a row missing a key."""
    if not rows:
        raise ValueError("probability_of_improvement_figure needs at least one pair")
    for i, row in enumerate(rows):
        missing = [k for k in PROBABILITY_KEYS if k not in row]
        if missing:
            raise ValueError(f"probability-of-improvement row {i} lacks {missing}")
    figure, ax = plt.subplots(figsize=(7, 0.45 * len(rows) + 1.5), constrained_layout=True)
    _intervals(
        ax,
        [f"{row['a']} > {row['b']}" for row in rows],
        [(row["probability"], row["ci_low"], row["ci_high"]) for row in rows],
        reference=0.5,
        color="tab:blue",
    )
    ax.set_xlim(0, 1)
    ax.set_xlabel("probability of improvement: P(the left agent scores above the right one on a seed)")
    ax.set_title(title)
    return figure


def _intervals(ax, labels: Sequence[str], intervals: Sequence[tuple], reference: float, color: str) -> None:
    """One horizontal (point, low, high) interval per label, the first on top (as in the
    report's tables), against a dashed line at `reference`."""
    y = np.arange(len(labels))
    point, low, high = (np.array(column, dtype=float) for column in zip(*intervals, strict=True))
    ax.errorbar(point, y, xerr=[point - low, high - point], fmt="o", capsize=4, color=color)
    ax.axvline(reference, color="black", ls="--", lw=0.8)
    ax.set_yticks(y, labels)
    ax.invert_yaxis()
    ax.grid(axis="x", alpha=0.3)


def agents_over_runs_figure(rows: Sequence[Mapping], confidence: float = 0.95, title: str = "") -> Figure:
    """Figure 5 over training runs: per agent, the interquartile mean (left) and the mean (right)
    with their bootstrap intervals over runs and seeds, and each run's mean over the seeds as a dot
    beside the mean. rows are run_statistics.summarise_runs rows with an "agent" key. Raises
    ValueError for no rows or a row missing a key."""
    if not rows:
        raise ValueError("agents_over_runs_figure needs at least one agent's summary")
    for i, row in enumerate(rows):
        missing = [k for k in SUMMARY_KEYS if k not in row]
        if missing:
            raise ValueError(f"summary row {i} ({row.get('agent', '?')}) lacks {missing}")
    names = [row["agent"] for row in rows]
    x = np.arange(len(rows))
    figure, (iqm_ax, mean_ax) = plt.subplots(
        1, 2, figsize=(min(16, max(10, 1.3 * len(rows))), 4.5), sharey=True, constrained_layout=True
    )
    for ax, key, label in ((iqm_ax, "iqm", "interquartile mean"), (mean_ax, "mean", "mean")):
        point = np.array([row[key] for row in rows], dtype=float)
        low = point - [row[f"{key}_ci_low"] for row in rows]
        high = [row[f"{key}_ci_high"] for row in rows] - point
        ax.errorbar(x, point, yerr=[low, high], fmt="o", capsize=5, color="tab:red", label=label)
        ax.set_title(f"{label}, {confidence:.0%} bootstrap CI over runs and seeds")
        ax.set_xticks(x, names, rotation=30)
        ax.axhline(0, color="black", lw=0.6)
        ax.grid(axis="y", alpha=0.3)
    run_x = np.concatenate([np.full(len(row["run_means"]), i + 0.18) for i, row in enumerate(rows)])
    run_means = np.concatenate([np.asarray(row["run_means"], dtype=float) for row in rows])
    mean_ax.scatter(run_x, run_means, s=14, color="tab:gray", alpha=0.8, label="one run's mean over seeds")
    mean_ax.legend(fontsize="small")
    iqm_ax.set_ylabel("return")
    figure.suptitle(title)
    return figure


STEPS_LABEL = "simulated steps (bc: demonstration samples seen)"


def learning_curve_bands_figure(
    bands: Mapping[str, tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]],
    title: str = "",
    xlabel: str = STEPS_LABEL,
) -> Figure:
    """Eval return per learner against simulated steps, or whatever `xlabel` names (e.g. wall-clock
    seconds), on a log scale: the mean over training runs with its confidence band
    (run_statistics.curve_band's grid, mean, low, high; no band for a single run). Points at 0 are
    left out, as a log axis has no place for them. Raises ValueError for no learners."""
    if not bands:
        raise ValueError("learning_curve_bands_figure needs at least one learner's curves")
    figure, ax = plt.subplots(figsize=(9, 4.5), constrained_layout=True)
    for name, (grid, mean, low, high) in bands.items():
        grid, mean, low, high = (np.asarray(v, dtype=float) for v in (grid, mean, low, high))
        shown = grid > 0
        (line,) = ax.plot(grid[shown], mean[shown], label=name)
        banded = shown & np.isfinite(low) & np.isfinite(high)
        if banded.any():
            ax.fill_between(grid[banded], low[banded], high[banded], color=line.get_color(), alpha=0.15)
    ax.set_xscale("log")
    ax.set_xlabel(xlabel)
    ax.set_ylabel("eval return, mean over runs")
    ax.grid(alpha=0.3)
    ax.legend(loc="lower right", fontsize=8, ncol=2)
    ax.set_title(title)
    return figure


def curves_per_learner_figure(
    panels: Mapping[str, Mapping[str, tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]]],
    title: str = "",
    xlabel: str = STEPS_LABEL,
) -> Figure:
    """One panel per learner, each with that learner's learning curves under two or more
    conditions (e.g. the same learner trained by two backends): per condition the mean over runs
    with its confidence band (run_statistics.curve_band's grid, mean, low, high), on a log step
    axis as in learning_curve_bands_figure. panels maps a learner to {condition: band}; the
    conditions keep one colour across panels. Raises ValueError for no learners or a learner
    without a condition."""
    if not panels:
        raise ValueError("curves_per_learner_figure needs at least one learner")
    empty = [learner for learner, bands in panels.items() if not bands]
    if empty:
        raise ValueError(f"curves_per_learner_figure: {', '.join(empty)} has no condition's curves")
    conditions = list(dict.fromkeys(label for bands in panels.values() for label in bands))
    colours = {label: f"C{i % 10}" for i, label in enumerate(conditions)}
    columns = min(len(panels), 3)
    rows = -(-len(panels) // columns)
    figure, axes = plt.subplots(
        rows, columns, figsize=(4.6 * columns, 3.4 * rows), squeeze=False, sharey=True, constrained_layout=True
    )
    for ax, (learner, bands) in zip(axes.flat, panels.items(), strict=False):  # the grid may have spare axes
        for label, (grid, mean, low, high) in bands.items():
            grid, mean, low, high = (np.asarray(v, dtype=float) for v in (grid, mean, low, high))
            shown = grid > 0
            ax.plot(grid[shown], mean[shown], color=colours[label], label=label)
            banded = shown & np.isfinite(low) & np.isfinite(high)
            if banded.any():
                ax.fill_between(grid[banded], low[banded], high[banded], color=colours[label], alpha=0.15)
        ax.set_xscale("log")
        ax.xaxis.set_minor_formatter(NullFormatter())  # a panel within one decade labels no minor ticks
        ax.set_title(learner)
        ax.grid(alpha=0.3)
        ax.set_xlabel(xlabel, fontsize=8)
    for ax in axes[:, 0]:
        ax.set_ylabel("eval return, mean over runs")
    for ax in list(axes.flat)[len(panels) :]:
        ax.set_visible(False)
    axes.flat[0].legend(loc="lower right", fontsize=8)
    figure.suptitle(title)
    return figure


CONTRAST_KEYS = ("label", "mean_difference", "ci_low", "ci_high")


def conditions_figure(
    summaries: Mapping[str, Mapping[str, Mapping]],
    confidence: float = 0.95,
    title: str = "",
    contrasts: Sequence[Mapping] = (),
) -> Figure:
    """The same agents under two or more conditions (e.g. two run directories): per agent, one
    marker per condition with the mean's bootstrap interval over runs and seeds, and each run's
    mean as a dot beside it. summaries maps a condition's label to {agent: summarise_runs row};
    the agents are shown in the order of their first appearance. Contrasts (rows with label,
    mean_difference, ci_low, ci_high: a difference under each condition and how much the
    conditions change it) get a second panel, one interval per row against zero. Raises
    ValueError for no conditions or a row missing a key."""
    if not summaries or not any(summaries.values()):
        raise ValueError("conditions_figure needs at least one condition with an agent")
    agents = list(dict.fromkeys(agent for rows in summaries.values() for agent in rows))
    for label, rows in summaries.items():
        for agent, row in rows.items():
            missing = [k for k in ("mean", "mean_ci_low", "mean_ci_high", "run_means") if k not in row]
            if missing:
                raise ValueError(f"summary of {agent} under {label} lacks {missing}")
    for i, row in enumerate(contrasts):
        missing = [k for k in CONTRAST_KEYS if k not in row]
        if missing:
            raise ValueError(f"contrast row {i} lacks {missing}")
    width_agents = max(6, 1.6 * len(agents) + 2)
    if contrasts:
        figure, (ax, contrast_ax) = plt.subplots(
            1, 2, figsize=(width_agents + 6, 4.5), width_ratios=(width_agents, 6), constrained_layout=True
        )
        _contrast_panel(contrast_ax, contrasts, confidence)
    else:
        figure, ax = plt.subplots(figsize=(width_agents, 4.5), constrained_layout=True)
    width = 0.7 / len(summaries)
    for k, (label, rows) in enumerate(summaries.items()):
        offset = (k - (len(summaries) - 1) / 2) * width
        shown = [i for i, agent in enumerate(agents) if agent in rows]
        point = np.array([rows[agents[i]]["mean"] for i in shown], dtype=float)
        low = point - np.array([rows[agents[i]]["mean_ci_low"] for i in shown])
        high = np.array([rows[agents[i]]["mean_ci_high"] for i in shown]) - point
        x = np.array(shown, dtype=float) + offset
        bars = ax.errorbar(x, point, yerr=[low, high], fmt="o", capsize=5, label=label)
        run_means = [np.asarray(rows[agents[i]]["run_means"], dtype=float) for i in shown]
        dots_x = np.concatenate([np.full(len(m), xi + width / 3) for m, xi in zip(run_means, x, strict=True)])
        ax.scatter(dots_x, np.concatenate(run_means), s=12, color=bars.lines[0].get_color(), alpha=0.6)
    ax.set_xticks(np.arange(len(agents)), agents)
    ax.set_ylabel(f"mean return, {confidence:.0%} CI over runs and seeds (dots: runs)")
    ax.grid(axis="y", alpha=0.3)
    ax.legend(fontsize="small")
    ax.set_title(title)
    return figure


def _contrast_panel(ax, contrasts: Sequence[Mapping], confidence: float) -> None:
    """One horizontal interval per contrast row, first on top, against a dashed zero."""
    intervals = [(row["mean_difference"], row["ci_low"], row["ci_high"]) for row in contrasts]
    _intervals(ax, [row["label"] for row in contrasts], intervals, reference=0.0, color="tab:purple")
    ax.set_xlabel(f"mean difference, {confidence:.0%} CI over runs and seeds")
    ax.set_title("contrasts")
