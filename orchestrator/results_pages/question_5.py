"""Question 5, does a better teacher make better students: the students taught by the paper's
GA and by the tuned GA, the two teachers side by side, and what the runs took
(docs/results/question-5.md)."""

from __future__ import annotations

import json

from orchestrator.results_pages.cells import (
    RUN_0,
    compare_cells,
    compare_figures,
    confidence,
    finished_runs,
    headline,
    probability,
    run_0_verdict,
    run_metrics,
    runs_text,
    training_times,
)
from orchestrator.results_pages.engine import PageTable, Rows, Studies
from workloads.learners import registry
from workloads.run_layout import DEMO_SUMMARY_FILE

PAPER_TEACHER = "paper-runs"
"""The students of the paper's GA: question 1's study."""
TUNED_TEACHER = "paper-tuned-teacher"
"""The same students of the tuned GA."""
QUESTION_5_STUDIES = (PAPER_TEACHER, TUNED_TEACHER)
QUESTION_5_LEARNERS = (registry.BC, registry.named.ppobc, registry.named.dqfd)
"""The students of question 5, each taught by the paper's GA and the tuned GA."""
BC = registry.BC
"""The student whose training accuracy says how faithfully it imitates each teacher."""
COMPARE = {"final": True, "differ_in": ("demonstrations",)}
"""The compare's options, the table's and the figures' alike."""


def _question_5_students(studies: Studies) -> list[str]:
    """QUESTION_5_LEARNERS that both folders hold finished runs of (the others wait: the table
    is rebuilt when they come)."""
    held = [{run.learner_dir for run, _ in finished_runs(studies.folder(name))} for name in QUESTION_5_STUDIES]
    return [learner for learner in QUESTION_5_LEARNERS if all(learner in names for names in held)]


def _question_5(studies: Studies) -> Rows:
    students = _question_5_students(studies)
    replicated = studies.compare(*QUESTION_5_STUDIES, students, **COMPARE)["agents"]
    alone = studies.compare(*QUESTION_5_STUDIES, students, **COMPARE, runs=RUN_0)
    by_agent = {r["agent"]: r for r in alone["agents"]}
    rows = []
    for row in replicated:
        cells = compare_cells(row, f"{row['runs_a']}, {row['runs_b']}")
        rows.append([row["agent"], *cells[:5], probability(row), cells[5], run_0_verdict(by_agent.get(row["agent"]))])
    header = ["learner", "runs (paper GA, tuned GA)", "seeds", "tuned - paper teacher"]
    header += [f"{confidence(studies, PAPER_TEACHER)} CI", "Holm p", "P(tuned > paper)", "verdict", "run 0 alone"]
    return header, rows


def _question_5_teachers(studies: Studies) -> Rows:
    """The two teachers side by side: their demonstrations (demos.json), the GA on the final
    seeds (each study's report), and how faithfully BC imitates each (training_accuracy of the
    BC runs' metrics.json)."""
    rows = []
    for name, teacher in ((PAPER_TEACHER, "the paper's GA"), (TUNED_TEACHER, "the tuned GA")):
        demos = json.loads((studies.folder(name) / DEMO_SUMMARY_FILE).read_text())["summary"]
        agents = {r["agent"]: r for r in headline(studies.summary(name))[0]["agents"]}
        accuracy = [m["training_accuracy"] for m in run_metrics(studies.folder(name)) if m.get("learner") == BC]
        rows.append(
            [
                teacher,
                f"{demos['seeds_accepted']} of {demos['seeds_tried']}",
                f"{demos['mean_ga_return']:.2f}",
                f"{agents['ga']['mean']:.2f} ({runs_text(agents['ga']['n_runs'])})" if "ga" in agents else "—",
                f"{min(accuracy):.2f} to {max(accuracy):.2f} ({runs_text(len(accuracy))})" if accuracy else "—",
            ]
        )
    header = ["teacher", "demonstration seeds accepted", "their mean return", "the GA on the final seeds"]
    return [*header, "BC's training accuracy"], rows


TABLES = (
    PageTable(
        "question-5-training",
        (TUNED_TEACHER,),
        f"the runs' metrics.json (wall_s) in results/{TUNED_TEACHER}",
        training_times(TUNED_TEACHER),
    ),
    PageTable(
        "question-5",
        QUESTION_5_STUDIES,
        f"`evodemo compare results/{PAPER_TEACHER} results/{TUNED_TEACHER} --agents {','.join(QUESTION_5_LEARNERS)} "
        "--final --differ-in demonstrations` (of the three, those both folders hold); the run-0 column with `--runs 1`",
        _question_5,
        partial=True,
    ),
    PageTable(
        "question-5-teachers",
        QUESTION_5_STUDIES,
        f"demos.json, the reports' agents tables and the BC runs' metrics.json of results/{PAPER_TEACHER} and "
        f"results/{TUNED_TEACHER}",
        _question_5_teachers,
        learners=(BC,),
    ),
)

FIGURES = compare_figures(
    "runs_tuned_teacher",
    *QUESTION_5_STUDIES,
    _question_5_students,
    "{option} of question 5's compare",
    partial=True,
    **COMPARE,
)
