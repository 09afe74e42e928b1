"""Figures: each function returns a matplotlib Figure and never shows or saves it itself."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from envs.bales import add_press_output  # noqa: E402
from envs.core import Trace  # noqa: E402
from envs.params import CONTAINERS, MATERIALS, PlantParams  # noqa: E402

MATERIAL_COLOURS = {"A": "tab:blue", "B": "tab:orange", "C": "tab:green", "D": "tab:red", "E": "tab:gray"}


def save_figure(figure: Figure, path_stem) -> list[str]:
    """Write `figure` as PNG and SVG next to each other; return the paths written."""
    paths = []
    for suffix in (".png", ".svg"):
        path = f"{path_stem}{suffix}"
        figure.savefig(path, dpi=120, bbox_inches="tight")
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
        raise ValueError(f"cannot write {str(path)!r}: {error}") from None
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
