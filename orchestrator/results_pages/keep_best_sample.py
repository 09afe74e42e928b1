"""The keep-best sample on the backends page: the final-seed return of the model keep-best keeps
when it judges on 10 (the paper's), 50 or 200 eval seeds, and what those evaluations cost
(docs/results/backends.md), from results/keep-best-sample/keep_best_sample.json, which
benchmarks/keep_best_sample.py writes."""

from __future__ import annotations

import json

import numpy as np

from orchestrator.results_pages.cells import signed
from orchestrator.results_pages.engine import PageTable, Rows, Studies
from workloads.evaluation.run_statistics import aggregate_ci

FOLDER = "keep-best-sample"
FILE = "keep_best_sample.json"
SCRIPT = "python benchmarks/keep_best_sample.py"
SAMPLES, CONFIDENCE = 10_000, 0.95
"""The bootstrap of the paired differences, as the reports' (configs/paper.yaml's benchmark section)."""


def final_matrix(runs: list[dict], size: int) -> np.ndarray:
    """Runs x final seeds: each run's kept model at `size` eval seeds, on the final seeds."""
    return np.array([run["sizes"][str(size)]["final_seed_returns"] for run in runs], dtype=float)


def size_rows(learner: str, runs: list[dict], sizes: list[int]) -> list[list[str]]:
    """One row per sample size of `learner`'s runs: the kept model's final-seed mean, its paired
    difference from the first size's (same runs, same seeds: a two-level bootstrap of the
    runs x seeds differences, `aggregate_ci`), how many runs kept another model than the first
    size did, the kept model's mean on the eval seeds it was judged on (the last step's; how far
    it overstates the final seeds' is the winner's curse of the choice), and the seconds of the
    evaluations per run."""
    reference = final_matrix(runs, sizes[0])
    rows = []
    for size in sizes:
        matrix = final_matrix(runs, size)
        if size == sizes[0]:
            difference, moved = "(the reference)", "—"
        else:
            point, low, high = aggregate_ci(matrix - reference, "mean", SAMPLES, CONFIDENCE, seed=0)
            difference = f"{signed(point)} [{low:.2f}, {high:.2f}]"
            others = sum(r["sizes"][str(size)]["kept_step"] != r["sizes"][str(sizes[0])]["kept_step"] for r in runs)
            moved = f"{others} of {len(runs)}"
        kept_final = sum(r["sizes"][str(size)]["kept"] == "final" for r in runs)
        judged = np.mean([r["sizes"][str(size)]["kept_eval_return"] for r in runs])
        eval_s = np.mean([r["sizes"][str(size)]["eval_s"] for r in runs])
        rows.append(
            [
                learner.upper(),
                str(size),
                f"{matrix.mean():.2f}",
                f"{judged:.2f} ({signed(judged - matrix.mean())})",
                difference,
                moved,
                f"{kept_final} of {len(runs)}",
                f"{eval_s:.1f} ({eval_s / np.mean([r['train_s'] for r in runs]):.0%})".replace("%", " %"),
            ]
        )
    return rows


def _keep_best_sample(studies: Studies) -> Rows:
    header = [
        "learner",
        "eval seeds",
        "kept model, final-seed mean",
        "its eval-seed mean at the last step (minus the final-seed mean)",
        f"difference from 10 [{CONFIDENCE:.0%} CI]".replace("%", " %"),
        "runs keeping another model than with 10",
        "runs keeping the final model",
        "evaluation s per run (of training's)",
    ]
    path = studies.folder(FOLDER) / FILE
    if not path.is_file():
        return header, [[f"not measured: no results/{FOLDER}/{FILE} (`{SCRIPT}`)", *[""] * (len(header) - 1)]]
    measured = json.loads(path.read_text())
    learners = list(dict.fromkeys(run["learner"] for run in measured["runs"]))
    rows = []
    for learner in learners:
        runs = [run for run in measured["runs"] if run["learner"] == learner]
        rows += size_rows(learner, runs, measured["sizes"])
    return header, rows


TABLES = (
    PageTable(
        "keep-best-sample",
        (),
        f"results/{FOLDER}/{FILE}, written by `{SCRIPT}`",
        _keep_best_sample,
    ),
)

FIGURES = ()
