"""Question 3, bcpi against PPOBC: at three budgets and at equal seconds of training, what each
gains from a larger budget, and what its runs took (docs/results/question-3.md)."""

from __future__ import annotations

from orchestrator.report import training_rows
from orchestrator.results_pages.cells import (
    compare_cells,
    confidence,
    interval,
    p_value,
    probability,
    report_figure,
    signed,
    training_times,
)
from orchestrator.results_pages.engine import PageFigure, PageTable, Rows, Studies
from workloads.learners import registry

PAPER_RUNS = "paper-runs"
"""Question 1's study: PPOBC at 1M env steps (SB3), bcpi at 10M plant steps."""
PAPER_RUNS_JAX = "paper-runs-jax"
"""The same study on the JAX backend: PPOBC at 1M env steps."""
BCPI_1M = "paper-bcpi-1m"
"""bcpi at 1M plant steps."""
STEPS_3M = "paper-3m"
"""PPOBC (JAX backend) and bcpi at 3M steps each."""
STUDIES = (PAPER_RUNS, PAPER_RUNS_JAX, BCPI_1M, STEPS_3M)
PPOBC, BCPI = registry.named.ppobc, registry.named.bcpi
QUESTION_3_LEARNERS = (PPOBC, BCPI)
"""The learners question 3's tables read: they wait only for these runs."""

QUESTION_3_BUDGETS = (
    (
        "each at its own budget: bcpi 10M plant steps, PPOBC 1M env steps",
        (PAPER_RUNS, PAPER_RUNS),
    ),
    ("at equal simulated steps, 1M each", (PAPER_RUNS, BCPI_1M)),
    ("at equal simulated steps, 3M each (PPOBC on the JAX backend)", (STEPS_3M, STEPS_3M)),
)
"""Question 3's comparisons of bcpi with PPOBC: label, (PPOBC's folder, bcpi's folder)."""


def _question_3(studies: Studies) -> Rows:
    """bcpi - PPOBC at three budgets (each compare its own Holm family), and at equal seconds of
    training from the report's learning curves."""
    rows = []
    for label, (a, b) in QUESTION_3_BUDGETS:
        row = studies.compare(a, b, [f"{PPOBC}:{BCPI}"], final=True)["agents"][0]
        cells = [f"{row['runs_a']}, {row['runs_b']}; {row['n']}", signed(row["mean_difference"]), interval(row)]
        command = f"`evodemo compare results/{a} results/{b} --agents {PPOBC}:{BCPI} --final`"
        rows.append([label, *cells, p_value(row["adjusted_p"]), probability(row), row["verdict"], command])
    for pair in training_rows(studies.summary(PAPER_RUNS), "equal_wall_clock"):
        if pair["pair"] == f"{BCPI} - {PPOBC}":
            rows.append(
                [
                    f"at equal wall-clock seconds, {pair['at_seconds']:.0f} s of training (eval return)",
                    "eval seeds",
                    signed(pair["difference"]),
                    pair["interval"],
                    "—",
                    "—",
                    "over runs",
                    f"the training table of `evodemo report results/{PAPER_RUNS}`",
                ]
            )
    header = ["comparison", "runs (PPOBC, bcpi); seeds", "bcpi - PPOBC", f"{confidence(studies, PAPER_RUNS)} CI"]
    return [*header, "Holm p", "P(bcpi > PPOBC) on a seed", "verdict", "command"], rows


QUESTION_3_STEPS = (
    ("PPOBC (JAX backend), 3M - 1M env steps", PPOBC, (PAPER_RUNS_JAX, STEPS_3M)),
    ("bcpi, 3M - 1M plant steps", BCPI, (BCPI_1M, STEPS_3M)),
    ("bcpi, 10M - 3M plant steps", BCPI, (STEPS_3M, PAPER_RUNS)),
)
"""What a learner gains from a larger budget: label, learner, (smaller budget's folder, larger's)."""


def _question_3_steps(studies: Studies) -> Rows:
    rows = []
    for label, learner, (a, b) in QUESTION_3_STEPS:
        row = studies.compare(a, b, [learner], final=True)["agents"][0]
        means = f"{row['mean_a']:.2f} → {row['mean_b']:.2f}"
        cells = compare_cells(row, f"{row['runs_a']}, {row['runs_b']}")
        rows.append([label, means, *cells, f"`evodemo compare results/{a} results/{b} --agents {learner} --final`"])
    header = ["larger budget - smaller", "mean (smaller → larger)", "runs", "seeds", "difference"]
    return [*header, f"{confidence(studies, PAPER_RUNS)} CI", "Holm p", "verdict", "command"], rows


QUESTION_3_TRAINING = (
    ("PPOBC, 1M env steps, SB3", PAPER_RUNS, PPOBC),
    ("PPOBC, 1M env steps, JAX", PAPER_RUNS_JAX, PPOBC),
    ("PPOBC, 3M env steps, JAX", STEPS_3M, PPOBC),
    ("bcpi, 1M plant steps", BCPI_1M, BCPI),
    ("bcpi, 3M plant steps", STEPS_3M, BCPI),
    ("bcpi, 10M plant steps", PAPER_RUNS, BCPI),
)
"""What question 3's runs cost: label, folder, learner (neither counts the BC run it starts from)."""


def _question_3_training(studies: Studies) -> Rows:
    rows = []
    for label, name, learner in QUESTION_3_TRAINING:
        header, found = training_times(name, (learner,))(studies)
        rows.extend([label, f"`{name}`", *row[1:]] for row in found)
    return ["runs of", "results folder", *header[1:]], rows


TABLES = (
    PageTable(
        "question-3",
        (PAPER_RUNS, BCPI_1M, STEPS_3M),
        f"`evodemo compare ... --agents {PPOBC}:{BCPI} --final` at three budgets, and the equal-wall-clock row of "
        f"results/{PAPER_RUNS}' report",
        _question_3,
        learners=QUESTION_3_LEARNERS,
    ),
    PageTable(
        "question-3-training",
        STUDIES,
        "the runs' metrics.json (wall_s) in the four results folders",
        _question_3_training,
        learners=QUESTION_3_LEARNERS,
    ),
    PageTable(
        "question-3-steps",
        STUDIES,
        "`evodemo compare` of one learner's runs at two budgets",
        _question_3_steps,
        learners=QUESTION_3_LEARNERS,
    ),
)

FIGURES = (
    PageFigure(
        "runs_learning_curves_3m.png",
        (STEPS_3M,),
        f"fig_learning_curves of results/{STEPS_3M}",
        report_figure(STEPS_3M, "fig_learning_curves"),
    ),
)
