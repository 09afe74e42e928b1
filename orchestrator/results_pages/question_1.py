"""Question 1, do the paper's findings hold over runs: its findings with run 0 alone beside
each, its agents, whether PPOBC converges faster than PPO, and the report's figures
(docs/results/question-1.md, and the README's findings table)."""

from __future__ import annotations

import numpy as np

from orchestrator.report import PAPER_FINDINGS, training_rows
from orchestrator.results_pages.cells import (
    FINDING_LABELS,
    RUN_0,
    confidence,
    report_figure,
    run_0_verdict,
    study_agents,
    study_findings,
)
from orchestrator.results_pages.engine import PageFigure, PageTable, Rows, Studies
from workloads.learners import registry

STUDY = "paper-runs"
"""Question 1's study: the paper's learners, K runs each (configs/paper-runs.yaml)."""
CONVERGENCE_LEARNERS = (registry.named.ppo, registry.named.ppobc)
"""The learners of the convergence claim: its table waits only for their runs."""


def _question_1(studies: Studies) -> Rows:
    """The paper's findings over runs (the report's final seeds) and, beside each, its verdict
    with run 0 of every learner alone (one compare, its own Holm family)."""
    header, rows = study_findings(STUDY)(studies)
    learners = [name for name in registry.paper_learners() if name != registry.BC]
    entries = {claim: f"{b}:{a}" for claim, a, b, _ in PAPER_FINDINGS if b is not None}
    entries |= {f"GA > {learner}": f"{learner}:ga" for learner in learners}
    compared = studies.compare(STUDY, STUDY, list(entries.values()), final=True, runs=RUN_0)
    alone = dict(zip(entries, compared["agents"], strict=True))
    labels = {FINDING_LABELS.get(claim, claim): claim for claim in alone}
    ga = [row for claim, row in alone.items() if claim.startswith("GA > ")]
    for row in rows:
        if row[0].startswith("GA > every learner"):
            row.append(run_0_verdict(min(ga, key=lambda c: c["mean_difference"])))
        else:
            row.append(run_0_verdict(alone.get(labels.get(row[0], ""))))
    return [*header, "run 0 alone"], rows


def _question_1_convergence(studies: Studies) -> Rows:
    """Does PPOBC converge faster than PPO: the report's differences over runs of their learning
    curves (area under the curve, steps to the rule-based agent's eval return)."""
    summary = studies.summary(STUDY)
    rows = []
    for claim in training_rows(summary, "ppobc_vs_ppo"):
        point, measure = claim["difference"], claim["measure"]
        shown = "—" if np.isnan(point) else f"{point:+,.{0 if 'steps' in measure else 2}f}"
        rows.append([measure, f"{claim['runs_ppobc']}, {claim['runs_ppo']}", shown, claim["interval"]])
    threshold = f"{summary['training']['rule_based_eval_return']:.2f}"
    header = ["measure (rule-based eval return: " + threshold + ")", "runs (PPOBC, PPO)", "difference"]
    return [*header, f"{confidence(studies, STUDY)} CI"], rows


TABLES = (
    PageTable(
        "question-1",
        (STUDY,),
        f"the final seeds' paired comparisons of `evodemo report results/{STUDY}`; the run-0 column from "
        f"`evodemo compare results/{STUDY} results/{STUDY} --agents ... --final --runs 1`",
        _question_1,
        partial=True,
    ),
    PageTable(
        "question-1-agents",
        (STUDY,),
        f"the agents table of `evodemo report results/{STUDY}` (final seeds)",
        study_agents(STUDY),
        partial=True,
    ),
    PageTable(
        "question-1-convergence",
        (STUDY,),
        f"the PPOBC - PPO training table of `evodemo report results/{STUDY}`",
        _question_1_convergence,
        learners=CONVERGENCE_LEARNERS,
    ),
)

FIGURES = tuple(
    PageFigure(
        f"runs_{name}.png", (STUDY,), f"figures/{report}.png of results/{STUDY}' report", report_figure(STUDY, report)
    )
    for name, report in (
        ("fig5_agents_final", "fig5_agents_final"),
        ("learning_curves", "fig_learning_curves"),
        ("learning_curves_seconds", "fig_learning_curves_seconds"),
        ("probability_of_improvement_final", "fig_probability_of_improvement_final"),
        ("performance_profile", "fig_performance_profile"),
    )
)
