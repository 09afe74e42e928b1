"""Question 2, does DQNRB's finding change with the published flags (the horizon as a
termination): DQNRB - DQN in each study and how much it moves, and what its runs took
(docs/results/question-2.md)."""

from __future__ import annotations

from orchestrator.results_pages.cells import compare_cells, compare_figure, confidence, training_times
from orchestrator.results_pages.engine import PageFigure, PageTable, Rows, Studies
from workloads.learners import registry

TRUNCATION = "paper-runs"
"""This project's study: the horizon as a truncation."""
TERMINATION = "paper-horizon-termination"
"""The same study with the published flags: the horizon as a termination."""
DQN, DQNRB = registry.named.dqn, registry.named.dqnrb
LEARNERS = (DQN, DQNRB)
"""The learners it compares: its compare is their Holm family, its tables wait only for their runs."""
CONTRAST = (DQNRB, DQN)
COMPARE = {"contrasts": [CONTRAST], "final": True}
"""The compare's options, the table's and the figure's alike."""


def _question_2(studies: Studies) -> Rows:
    result = studies.compare(TRUNCATION, TERMINATION, list(LEARNERS), **COMPARE)
    runs = {side: {a: s["n_runs"] for a, s in result["summaries"][side].items()} for side in ("a", "b")}
    labels = {
        "a": ("DQNRB - DQN, horizon as a truncation (this project)", f"{runs['a'][DQNRB]}, {runs['a'][DQN]}"),
        "b": (
            "DQNRB - DQN, horizon as a termination (the published flags)",
            f"{runs['b'][DQNRB]}, {runs['b'][DQN]}",
        ),
        "b - a": (
            "how much the published flags change DQNRB - DQN",
            f"{runs['b'][DQNRB]}, {runs['b'][DQN]}, {runs['a'][DQNRB]}, {runs['a'][DQN]}",
        ),
    }
    rows = [[labels[r["in"]][0], *compare_cells(r, labels[r["in"]][1])] for r in result["contrasts"]]
    for r in result["agents"]:
        rows.append(
            [f"{r['agent'].upper()}, termination - truncation", *compare_cells(r, f"{r['runs_a']}, {r['runs_b']}")]
        )
    header = ["comparison", "runs", "seeds", "mean difference", f"{confidence(studies, TRUNCATION)} CI"]
    return [*header, "Holm p", "verdict"], rows


TABLES = (
    PageTable(
        "question-2-training",
        (TERMINATION,),
        f"the runs' metrics.json (wall_s) in results/{TERMINATION}",
        training_times(TERMINATION),
    ),
    PageTable(
        "question-2",
        (TRUNCATION, TERMINATION),
        f"`evodemo compare results/{TRUNCATION} results/{TERMINATION} --agents {','.join(LEARNERS)} --contrast "
        f"{'-'.join(CONTRAST)} --final`",
        _question_2,
        learners=LEARNERS,
    ),
)

FIGURES = (
    PageFigure(
        "runs_dqnrb_flags.png",
        (TRUNCATION, TERMINATION),
        "--figure of question 2's compare",
        compare_figure(TRUNCATION, TERMINATION, list(LEARNERS), "conditions", **COMPARE),
        learners=LEARNERS,
    ),
)
