"""Question 4, the learners beyond the paper: each against what it extends, against PPOBC and,
a DQN, against DQN; and what their runs took (docs/results/question-4.md)."""

from __future__ import annotations

from orchestrator.results_pages.cells import (
    RUN_0,
    compare_cells,
    compare_figure,
    confidence,
    run_0_verdict,
    training_times,
)
from orchestrator.results_pages.engine import PageFigure, PageTable, Rows, Studies
from workloads.learners import registry

STUDY = "paper-runs"
"""Question 1's study, which trains the learners beyond the paper beside the paper's."""
PPOBC, DQN = registry.named.ppobc, registry.named.dqn
"""The paper's learners every learner beyond it is also held against (DQN: by those that are DQNs)."""


def _beyond_the_paper() -> tuple[str, ...]:
    """The registry's learners beyond the paper that are SB3 algorithms (bcpi, a policy iteration
    from BC, is question 3's)."""
    return tuple(spec.name for spec in registry.specs() if not spec.paper and spec.sb3_algorithm is not None)


def _pairs(learners: tuple[str, ...]) -> tuple[str, ...]:
    """ "other:learner" for each learner against what it extends, PPOBC and (a DQN) DQN, as the
    report derives its comparisons of learners beyond the paper."""
    pairs = []
    for learner in learners:
        spec = registry.get(learner)
        dqn = (DQN,) if spec.sb3_algorithm == registry.get(DQN).sb3_algorithm else ()
        pairs += [f"{other}:{learner}" for other in dict.fromkeys((spec.extends, PPOBC, *dqn)) if other]
    return tuple(pairs)


BEYOND_THE_PAPER = _beyond_the_paper()
QUESTION_4_PAIRS = _pairs(BEYOND_THE_PAPER)
QUESTION_4_LEARNERS = tuple(dict.fromkeys(name for pair in QUESTION_4_PAIRS for name in pair.split(":")))
"""The learners of QUESTION_4_PAIRS: the table waits only for their runs (its compare is their
Holm family, bcpi's runs are not in it)."""


def _question_4(studies: Studies) -> Rows:
    replicated = studies.compare(STUDY, STUDY, list(QUESTION_4_PAIRS), final=True)["agents"]
    alone = studies.compare(STUDY, STUDY, list(QUESTION_4_PAIRS), final=True, runs=RUN_0)["agents"]
    rows = []
    for row, once in zip(replicated, alone, strict=True):
        label = f"{row['agent_b']} vs {row['agent_a'].upper()}"
        rows.append([label, *compare_cells(row, f"{row['runs_a']}, {row['runs_b']}"), run_0_verdict(once)])
    header = ["comparison", "runs (a, b)", "seeds", "mean difference", f"{confidence(studies, STUDY)} CI"]
    return [*header, "Holm p", "verdict", "run 0 alone"], rows


TABLES = (
    PageTable(
        "question-4-training",
        (STUDY,),
        f"the runs' metrics.json (wall_s) in results/{STUDY}",
        training_times(STUDY, BEYOND_THE_PAPER),
        learners=BEYOND_THE_PAPER,
    ),
    PageTable(
        "question-4",
        (STUDY,),
        f"`evodemo compare results/{STUDY} results/{STUDY} --agents ... --final`; the run-0 column with `--runs 1`",
        _question_4,
        learners=QUESTION_4_LEARNERS,
    ),
)

FIGURES = (
    PageFigure(
        "runs_beyond_paper_improvement.png",
        (STUDY,),
        "--improvement-figure of question 4's compare",
        compare_figure(STUDY, STUDY, list(QUESTION_4_PAIRS), "improvement", final=True),
    ),
)
