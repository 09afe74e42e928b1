"""Figures: each function returns a matplotlib Figure and never shows or saves it itself."""

from __future__ import annotations

import io
from pathlib import Path

import matplotlib

from envs.settings import InputError
from workloads.folder_files import write_whole

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from envs.bales import add_press_output  # noqa: E402
from envs.core import Trace  # noqa: E402
from envs.params import CONTAINERS, MATERIALS, PlantParams  # noqa: E402

MATERIAL_COLOURS = {"A": "tab:blue", "B": "tab:orange", "C": "tab:green", "D": "tab:red", "E": "tab:gray"}


def save_figure(figure: Figure, path_stem) -> list[str]:
    """Write `figure` as PNG and SVG next to each other, each whole under a temporary name and
    renamed (a link in its place is replaced, never written through); return the paths written."""
    paths = []
    for suffix in (".png", ".svg"):
        path = f"{path_stem}{suffix}"
        drawn = io.BytesIO()
        figure.savefig(drawn, format=suffix[1:], dpi=120, bbox_inches="tight")
        write_whole(Path(path), drawn.getvalue())
        paths.append(path)
    plt.close(figure)
    return paths


def episode_figure(
    observations: np.ndarray,
    trace: Trace,
    rewards: np.ndarray,
    actions: np.ndarray,
    params: PlantParams | None = None,
    title: str = "",
) -> Figure:
    """One episode: inputs and belt load, sensor mode, accuracies, purities against their
    thresholds, container levels with press starts and bales, per-step and cumulative reward.

    observations (T+1, 33) and trace (one plant, T steps) come from `envs.simulate`.
    """
    params = params if params is not None else PlantParams()
    steps = np.arange(1, len(actions) + 1)
    obs = observations[1:]
    figure, axes = plt.subplots(6, 1, figsize=(11, 15), sharex=True, constrained_layout=True)
    inputs, mode_ax, accuracy_ax, purity_ax, level_ax, reward_ax = axes

    units = obs[:, 0:4] * 1000
    inputs.stackplot(steps, units.T, labels=MATERIALS, colors=[MATERIAL_COLOURS[m] for m in MATERIALS], alpha=0.8)
    inputs.plot(steps, units.sum(axis=1), color="black", lw=1, label="belt load")
    inputs.set_ylabel("input batch (units)")
    inputs.legend(loc="upper right", ncol=5, fontsize="small")

    mode_ax.step(steps, actions, where="mid", color="black")
    mode_ax.set_yticks([0, 1], ["0: boost A+C", "1: boost B+D"])
    mode_ax.set_ylim(-0.3, 1.3)
    mode_ax.set_ylabel("sensor mode")

    for k, m in enumerate(MATERIALS):
        accuracy_ax.plot(steps, obs[:, 8 + k], color=MATERIAL_COLOURS[m], label=f"belt {m}")
        accuracy_ax.plot(steps, obs[:, 16 + k], color=MATERIAL_COLOURS[m], ls=":", label=f"sorter {m}")
    accuracy_ax.set_ylabel("accuracy")
    accuracy_ax.legend(loc="lower right", ncol=4, fontsize="x-small")

    for k, m in enumerate(MATERIALS):
        threshold = params.thresholds[k]
        purity_ax.plot(steps, obs[:, 20 + k] + threshold, color=MATERIAL_COLOURS[m], label=m)
        purity_ax.axhline(threshold, color=MATERIAL_COLOURS[m], ls="--", lw=0.8)
    purity_ax.set_ylabel("purity (dashed: threshold)")
    purity_ax.legend(loc="lower right", ncol=4, fontsize="small")

    levels = trace.containers[0]
    for k, c in enumerate(CONTAINERS):
        level_ax.plot(steps, levels[:, k], color=MATERIAL_COLOURS[c], label=c)
    level_ax.axhline(params.bale_size, color="black", ls="--", lw=0.8, label="bale size")
    events = trace.events[0]
    log: dict = {}
    for i, step in enumerate(steps):
        container = int(events[i, 2, 0])
        if container >= 0:
            level_ax.plot(step, events[i, 2, 2], marker="v", color=MATERIAL_COLOURS[CONTAINERS[container]], ms=7)
        for press in range(2):
            material = int(events[i, press, 0])
            if material >= 0:
                made = add_press_output(log, material, int(events[i, press, 1]), events[i, press, 2], params.bale_size)
                level_ax.plot(step, 0, marker="s", color=MATERIAL_COLOURS[CONTAINERS[material]], ms=5 + len(made))
    level_ax.set_ylabel("container level (units)\n▼ press starts, ■ bales out")
    level_ax.legend(loc="upper left", ncol=6, fontsize="small")

    reward_ax.bar(steps, rewards, color="tab:purple", alpha=0.6, label="reward")
    reward_ax.set_ylabel("reward per step")
    cumulative = reward_ax.twinx()
    cumulative.plot(steps, np.cumsum(rewards), color="black", label="cumulative")
    cumulative.set_ylabel("cumulative reward")
    reward_ax.set_xlabel("step")
    bale_count = sum(len(b) for b in log.values())
    figure.suptitle(f"{title}  return {float(np.sum(rewards)):.2f}, {bale_count} bales".strip())
    return figure


def save_figure_as(figure: Figure, path) -> None:
    """Write `figure` to one file (format from the suffix) and close it; ValueError if it cannot."""
    try:
        figure.savefig(path, dpi=120, bbox_inches="tight")
    except (OSError, ValueError) as error:
        raise InputError(f"cannot write {str(path)!r}: {error}") from None
    finally:
        plt.close(figure)


def ga_fitness_figure(history: np.ndarray, title: str = "") -> Figure:
    """GA fitness over generations (the paper's Figure 3, left): max, mean and min of each
    generation, and the best return marked where it was first reached. history (G+1, 3)."""
    generations = np.arange(len(history))
    figure, ax = plt.subplots(figsize=(7, 4), constrained_layout=True)
    ax.plot(generations, history[:, 0], label="max", color="tab:green")
    ax.plot(generations, history[:, 1], label="mean", color="tab:blue")
    ax.plot(generations, history[:, 2], label="min", color="tab:red")
    ax.fill_between(generations, history[:, 2], history[:, 0], color="tab:blue", alpha=0.08)
    best = int(np.argmax(history[:, 0]))
    ax.plot(best, history[best, 0], marker="*", ms=14, color="gold", mec="black", label=f"best {history[best, 0]:.2f}")
    ax.set_xlabel("generation")
    ax.set_ylabel("fitness (return)")
    ax.set_title(title)
    ax.legend()
    return figure


def agent_order(names) -> list[str]:
    """Agents in the report's order: baselines, the paper's learners, others, then the oracles."""
    from workloads.learners import registry

    names = list(dict.fromkeys(names))
    first = ["random", "rule_based", *registry.paper_learners()]
    known = [n for n in first if n in names]
    others = sorted(n for n in names if n not in first and n not in ("ga", "optimum"))
    oracles = [n for n in ("ga", "optimum") if n in names]
    return known + others + oracles


def returns_boxplot_figure(returns_by_agent: dict[str, np.ndarray], title: str = "", ylabel: str = "return") -> Figure:
    """Boxplots of per-seed values per agent, means marked (the paper's Figure 3, right)."""
    names = agent_order(returns_by_agent)
    figure, ax = plt.subplots(figsize=(1.6 * len(names) + 2, 4.5), constrained_layout=True)
    data = [np.asarray(returns_by_agent[n]) for n in names]
    ax.boxplot(data, showmeans=True, meanprops={"marker": "D", "markerfacecolor": "white", "markeredgecolor": "black"})
    ax.set_xticks(range(1, len(names) + 1), names)
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(axis="y", alpha=0.3)
    return figure


def demonstration_study_figure(seeds, returns_by_agent: dict[str, np.ndarray], title: str = "") -> Figure:
    """Per-seed returns of random, rule-based and GA on the demonstration seeds, and their
    boxplots (the paper's Figure 4)."""
    order = np.argsort(seeds)
    seeds = np.asarray(seeds)[order]
    figure, (lines, boxes) = plt.subplots(
        1, 2, figsize=(13, 4.5), gridspec_kw={"width_ratios": [3, 1]}, constrained_layout=True
    )
    colours = {"random": "tab:gray", "rule_based": "tab:orange", "ga": "tab:green"}
    names = agent_order(returns_by_agent)
    for name in names:
        lines.plot(
            seeds, np.asarray(returns_by_agent[name])[order], marker=".", lw=0.8, label=name, color=colours.get(name)
        )
    lines.set_xlabel("demonstration seed")
    lines.set_ylabel("return")
    lines.legend()
    lines.grid(alpha=0.3)
    boxes.boxplot([np.asarray(returns_by_agent[n]) for n in names], showmeans=True)
    boxes.set_xticks(range(1, len(names) + 1), names)
    figure.suptitle(title)
    return figure


def agent_episodes_figure(
    scenario_seed: int, episodes: dict[str, tuple[np.ndarray, Trace, np.ndarray]], params: PlantParams | None = None
) -> Figure:
    """One episode of each agent on the same scenario: purities against thresholds, sensor
    mode, container levels with bales. episodes: agent -> (observations, trace, actions)."""
    params = params if params is not None else PlantParams()
    names = agent_order(episodes)
    figure, axes = plt.subplots(
        len(names), 3, figsize=(16, 2.4 * len(names)), sharex=True, squeeze=False, constrained_layout=True
    )
    for row, name in enumerate(names):
        observations, trace, actions = episodes[name]
        steps = np.arange(1, len(actions) + 1)
        purity_ax, mode_ax, level_ax = axes[row]
        for k, m in enumerate(MATERIALS):
            purity_ax.plot(steps, observations[1:, 20 + k] + params.thresholds[k], color=MATERIAL_COLOURS[m], label=m)
            purity_ax.axhline(params.thresholds[k], color=MATERIAL_COLOURS[m], ls="--", lw=0.6)
        purity_ax.set_ylabel(name, fontsize="large")
        mode_ax.step(steps, actions, where="mid", color="black")
        mode_ax.set_yticks([0, 1], ["A+C", "B+D"])
        levels = trace.containers[0]
        for k, c in enumerate(CONTAINERS):
            level_ax.plot(steps, levels[:, k], color=MATERIAL_COLOURS[c], label=c)
        finished = trace.events[0, :, :2, 0] >= 0
        bale_steps = np.nonzero(finished.any(axis=1))[0] + 1
        level_ax.plot(bale_steps, np.zeros_like(bale_steps), "ks", ms=4, label="bales out")
        if row == 0:
            purity_ax.set_title("purity (dashed: threshold)")
            mode_ax.set_title("sensor mode")
            level_ax.set_title("container levels")
            purity_ax.legend(ncol=4, fontsize="x-small")
            level_ax.legend(ncol=6, fontsize="x-small")
    for ax in axes[-1]:
        ax.set_xlabel("step")
    figure.suptitle(f"one episode of each agent on scenario {scenario_seed}")
    return figure


def optimisation_history_figure(scores, title: str = "") -> Figure:
    """Score of each trial in the order trials finished, and the best so far."""
    scores = np.asarray(scores, dtype=float)
    figure, ax = plt.subplots(figsize=(8, 4), constrained_layout=True)
    trials = np.arange(1, len(scores) + 1)
    ax.plot(trials, scores, "o", color="tab:blue", alpha=0.7, label="trial")
    best = np.fmax.accumulate(np.where(np.isnan(scores), -np.inf, scores))
    ax.step(trials, best, where="post", color="tab:red", label="best so far")
    ax.set_xlabel("trial (in order of completion)")
    ax.set_ylabel("objective")
    ax.set_title(title)
    ax.legend()
    ax.grid(alpha=0.3)
    return figure


def parameter_importance_figure(importances: dict[str, float], title: str = "") -> Figure:
    """Horizontal bars of each parameter's importance to the objective (Optuna's estimate)."""
    names = sorted(importances, key=importances.get)
    figure, ax = plt.subplots(figsize=(7, 0.5 * len(names) + 1.5), constrained_layout=True)
    ax.barh(names, [importances[n] for n in names], color="tab:green")
    ax.set_xlabel("importance")
    ax.set_title(title)
    return figure


def trial_scores_figure(
    scores: dict[str, np.ndarray], reference: float | None = None, reference_label: str = "", title: str = ""
) -> Figure:
    """The empirical CDF of a study's trial scores, one step line per group of trials (e.g.
    'whole budget', 'stopped early by ASHA'), and a vertical line at `reference` (e.g. what the
    paper's settings score): how much of what a learner reaches depends on its settings."""
    figure, ax = plt.subplots(figsize=(7, 4), constrained_layout=True)
    for (label, values), colour in zip(scores.items(), ("tab:blue", "tab:gray", "tab:green"), strict=False):
        values = np.sort(np.asarray(values, dtype=float)[~np.isnan(np.asarray(values, dtype=float))])
        if values.size == 0:
            continue
        shares = np.arange(1, values.size + 1) / values.size
        ax.step(values, shares, where="post", color=colour, label=f"{label} ({values.size})")
    if reference is not None:
        ax.axvline(reference, color="tab:red", linestyle="--", label=reference_label or "reference")
    ax.set_xlabel("trial score: mean return of the kept model on the tuning seeds")
    ax.set_ylabel("share of trials at or below")
    ax.set_ylim(0, 1.02)
    ax.set_title(title)
    ax.legend(loc="upper left", fontsize="small")
    ax.grid(alpha=0.3)
    return figure
