"""Question 6, where the student stands: the best learner against the GA on the final seeds,
and how much the GA's own luck moves it (docs/results/question-6.md)."""

from __future__ import annotations

from orchestrator.results_pages.cells import interval, p_value, signed
from orchestrator.results_pages.engine import PageTable, Rows, Studies

STUDY = "paper-runs"
"""Question 1's study, whose report has the student section."""


def _question_6(studies: Studies) -> Rows:
    """Where the student stands: the best learner (chosen on the benchmark seeds) against the GA
    on the final seeds, and how much the GA's own luck moves it (the report's student section;
    the GA's spread with more than one GA run)."""
    student = studies.summary(STUDY)["final"]["student"]
    gap, means, runs = student["gap"], student["ga_run_means"], student["ga_runs"]
    rows = [
        [
            f"GA - {student['best_learner']} (the best learner, chosen on the {student['chosen_on']} seeds; "
            f"{gap['n_runs_a']} and {gap['n_runs_b']} runs)",
            f"{signed(gap['mean_difference'])} {interval(gap)}, p {p_value(gap['p_value'])} (its own test): "
            f"{gap['verdict']}",
        ],
        [f"the means of the GA's {runs} runs", f"{min(means):.2f} to {max(means):.2f}"],
    ]
    if runs > 1:
        rows += [
            ["their standard deviation", f"{student['ga_run_mean_sd']:.2f}"],
            ["best minus worst GA run on one seed, on average", f"{student['ga_per_seed_range']:.2f}"],
            [f"the best of the {runs} GA runs on each seed, on average", f"{student['ga_best_of_runs_mean']:.2f}"],
        ]
    return ["on the final seeds", "value"], rows


TABLES = (
    PageTable(
        "question-6",
        (STUDY,),
        f"the student section of `evodemo report results/{STUDY}` (final seeds)",
        _question_6,
        partial=True,
    ),
)

FIGURES = ()
