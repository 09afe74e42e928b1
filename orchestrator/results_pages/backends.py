"""The two backends: each compiled learner's runs against its stable-baselines3 runs, the
paper's findings with each, the models keep-best kept, and what training cost
(docs/results/backends.md, and the README's equivalence table)."""

from __future__ import annotations

import numpy as np

from orchestrator.results_pages.cells import (
    compare_cells,
    compare_figure,
    confidence,
    findings,
    finished_runs,
    headline,
    interval,
    p_value,
    run_metrics,
    signed,
)
from orchestrator.results_pages.engine import PageFigure, PageTable, Rows, Studies
from workloads.learners import registry
from workloads.run_layout import LEARNING_CURVE_FILE

SB3_STUDY = "paper-runs"
"""Question 1's study, on the reference backend (stable-baselines3)."""
JAX_STUDY = "paper-runs-jax"
"""The same study on the compiled backend."""
BACKEND_STUDIES = (SB3_STUDY, JAX_STUDY)
BACKEND_LEARNERS = tuple(spec.name for spec in registry.specs() if len(spec.backends) > 1)
"""The learners with a compiled backend (more than the reference one), compared across the two
backends' studies."""


def _backends_equivalence(studies: Studies) -> Rows:
    """Each compiled learner of the compiled backend's study against the same learner of
    the reference backend's (stable-baselines3), on the final seeds, one Holm family."""
    result = studies.compare(SB3_STUDY, JAX_STUDY, list(BACKEND_LEARNERS), final=True)
    rows = []
    for row in result["agents"]:
        cells = compare_cells(row, f"{row['runs_a']}, {row['runs_b']}")
        means = f"{row['mean_a']:.2f}, {row['mean_b']:.2f}"
        rows.append([row["agent"].upper(), means, *cells[:5], p_value(row["adjusted_equivalence_p"]), cells[5]])
    header = ["learner", "mean: SB3, JAX", "runs (SB3, JAX)", "seeds", "JAX - SB3"]
    header += [f"{confidence(studies, SB3_STUDY)} CI", "Holm p (difference)", "Holm p (within +/-1)", "verdict"]
    return header, rows


def _question_1_backends(studies: Studies) -> Rows:
    """The paper's six findings on the final seeds with each backend's runs, side by side."""
    found = {}
    for name in BACKEND_STUDIES:
        statistics, _ = headline(studies.summary(name))
        found[name] = dict(findings(statistics["comparisons"]))

    def cell(c: dict | None) -> str:
        return "—" if c is None else f"{signed(c['mean_difference'])} {interval(c)}: {c['verdict']}"

    def claim(label: str) -> str:
        return "GA > every learner" if label.startswith("GA > every learner") else label

    labels = list(dict.fromkeys([*found[SB3_STUDY], *found[JAX_STUDY]]))
    by_claim = {name: {claim(label): c for label, c in found[name].items()} for name in found}
    rows = []
    for label in dict.fromkeys(claim(label) for label in labels):
        rows.append([label, *(cell(by_claim[name].get(label)) for name in BACKEND_STUDIES)])
    level = confidence(studies, SB3_STUDY)
    return ["finding", f"SB3: difference [{level} CI]: verdict", f"JAX: difference [{level} CI]: verdict"], rows


def _training_seconds(studies: Studies) -> Rows:
    """Per backend, the paper's five learners' training time summed over their runs (each run's
    wall_s in metrics.json), the RL learners' environment steps per second, and the compile time."""
    rows = []
    for name, backend in ((SB3_STUDY, "SB3"), (JAX_STUDY, "JAX")):
        runs = [m for m in run_metrics(studies.folder(name)) if m.get("learner") in registry.paper_learners()]
        rl = [m for m in runs if m.get("learner") in BACKEND_LEARNERS]
        speeds = [m["env_steps_per_s"] for m in rl if m.get("env_steps_per_s")]
        if not speeds:  # runs trained before metrics recorded it: steps over wall time
            speeds = [m["env_steps"] / m["wall_s"] for m in rl if m.get("env_steps") and m.get("wall_s")]
        compile_s = [m["compile_s"] for m in rl if m.get("compile_s") is not None]
        rows.append(
            [
                backend,
                str(len(runs)),
                f"{sum(m['wall_s'] for m in runs):,.0f}",
                f"{sum(m['wall_s'] for m in rl):,.0f}",
                f"{np.mean(speeds):,.0f}" if speeds else "—",
                f"{np.mean(compile_s):.1f}" if compile_s else "—",
            ]
        )
    header = ["backend", "runs", "training s, summed over runs", "of it " + ", ".join(map(str.upper, BACKEND_LEARNERS))]
    return [*header, "env steps/s per run (mean)", "compile s per run (mean)"], rows


def _backends_kept_models(studies: Studies) -> Rows:
    """Per compiled learner and backend: the mean of its runs' learning curves (eval return on
    the eval seeds) over the first fifth of the budget and over the rest; how many runs kept
    (keep-best on the eval seeds) a model from the first fifth, with Fisher's exact p of the two
    counts; and the mean eval return of the runs' final models, with Welch's p."""
    import pyarrow.parquet as pq
    from scipy import stats

    def runs_of(name: str, learner: str) -> list[tuple[np.ndarray, np.ndarray, dict]]:
        found = []
        for run, metrics in finished_runs(studies.folder(name)):
            if run.learner_dir == learner:
                curve = pq.read_table(run.path / LEARNING_CURVE_FILE)
                found.append((curve["timesteps"].to_numpy(), curve["eval_mean"].to_numpy(), metrics))
        return found

    def phases(runs: list) -> tuple[float, float, int, list[float]]:
        """(mean curve over the first fifth, over the rest, runs that kept a first-fifth model,
        each run's final model's eval return)."""
        early, late, kept_early = [], [], 0
        for steps, values, metrics in runs:
            fifth = metrics["timesteps"] / 5
            early.append(values[steps <= fifth].mean())
            late.append(values[steps > fifth].mean())
            kept_step = steps[int(np.argmax(values))] if metrics.get("kept") == "best" else steps[-1]
            kept_early += bool(kept_step <= fifth)
        return float(np.mean(early)), float(np.mean(late)), kept_early, [m["final_eval_return"] for *_, m in runs]

    rows = []
    for learner in BACKEND_LEARNERS:
        runs = [runs_of(name, learner) for name in BACKEND_STUDIES]
        (early_a, late_a, kept_a, final_a), (early_b, late_b, kept_b, final_b) = (phases(r) for r in runs)
        n_a, n_b = (len(r) for r in runs)
        fisher = stats.fisher_exact([[kept_a, n_a - kept_a], [kept_b, n_b - kept_b]]).pvalue
        welch = stats.ttest_ind(final_a, final_b, equal_var=False).pvalue if min(n_a, n_b) > 1 else float("nan")
        rows.append(
            [
                learner.upper(),
                f"{early_a:.2f}, {early_b:.2f}",
                f"{late_a:.2f}, {late_b:.2f}",
                f"{kept_a} of {n_a}, {kept_b} of {n_b} (p = {p_value(fisher)})",
                f"{np.mean(final_a):.2f}, {np.mean(final_b):.2f} (p = {p_value(welch)})",
            ]
        )
    header = [
        "learner",
        "curve, first fifth: SB3, JAX",
        "curve, the rest: SB3, JAX",
        "kept from the first fifth: SB3, JAX (Fisher's exact p)",
        "final model on the eval seeds: SB3, JAX (Welch's p)",
    ]
    return header, rows


TABLES = (
    PageTable(
        "backends-equivalence",
        BACKEND_STUDIES,
        f"`evodemo compare results/{SB3_STUDY} results/{JAX_STUDY} --agents {','.join(BACKEND_LEARNERS)} --final`",
        _backends_equivalence,
        partial=True,
    ),
    PageTable(
        "question-1-backends",
        BACKEND_STUDIES,
        f"the paper's findings of `evodemo report results/{SB3_STUDY}` and `evodemo report results/{JAX_STUDY}`",
        _question_1_backends,
        partial=True,
    ),
    PageTable(
        "backends-kept-models",
        BACKEND_STUDIES,
        f"the runs' learning curves and metrics.json in results/{SB3_STUDY} and results/{JAX_STUDY}",
        _backends_kept_models,
        partial=True,
    ),
    PageTable(
        "backends-training",
        BACKEND_STUDIES,
        f"the runs' metrics.json in results/{SB3_STUDY} and results/{JAX_STUDY}",
        _training_seconds,
        partial=True,
    ),
)

FIGURES = (
    PageFigure(
        "backends_learning_curves.png",
        BACKEND_STUDIES,
        "--curves-figure of the backends' compare",
        compare_figure(SB3_STUDY, JAX_STUDY, list(BACKEND_LEARNERS), "curves", final=True),
        partial=True,
    ),
)
