"""Question 7, do the findings survive when every learner is tuned as well as its teacher: what
each tuning study chose and what luck flattered, what the studies cost, the tuned settings
beside the paper's, each learner's trials as a distribution, and, once the tuned study is there,
the tuning gain, the six findings again and the gap to the GA (docs/results/question-7.md)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from orchestrator.results_pages.cells import (
    compare_cells,
    compare_figures,
    confidence,
    findings,
    headline,
    interval,
    p_value,
    run_metrics,
    signed,
    training_times,
)
from orchestrator.results_pages.engine import PageFigure, PageTable, Rows, Studies
from orchestrator.tuning_record import TuningRecord
from workloads.evaluation.figures import save_figure_as, trial_scores_figure
from workloads.learners import registry

TUNED = "paper-runs-tuned"
"""The tuned study: each paper learner with its study's settings (configs/paper-runs-tuned.yaml)."""
PAPER_SETTINGS = "paper-runs-jax"
"""The same learners with the paper's settings on the same backend (question 1 on JAX)."""
REFERENCE = "paper-runs"
"""Question 1's study (SB3), whose verdicts the tuned findings stand beside."""
LEARNERS = tuple(registry.paper_learners())
"""The learners tuned: the paper's five."""


def study_folder(learner: str) -> str:
    """The results folder of a learner's tuning study (evodemo export runs/q7/tune-<learner>)."""
    return f"tune-{learner}-q7"


def _record(studies: Studies, learner: str) -> TuningRecord | None:
    return TuningRecord.read(studies.folder(study_folder(learner))) if studies.has(study_folder(learner)) else None


def _minutes(seconds) -> str:
    return "—" if seconds is None else f"{seconds / 60:,.0f}"


def _share(value) -> str:
    return "—" if value is None or np.isnan(value) else f"{value:.0%}".replace("%", " %")


def _tuning(studies: Studies) -> Rows:
    """One row a learner: its trials, the best single trial, what its new runs gave, how much
    luck flattered it, and the settings chosen's mean over their new runs; a learner whose study
    is not exported yet says so."""
    rows = []
    for learner in LEARNERS:
        record = _record(studies, learner)
        if record is None:
            rows.append([learner, "not exported yet", "—", "—", "—", "—"])
            continue
        whole, stopped = len(record.scores("finished")), len(record.scores("stopped early"))
        trials = f"{len(record.trials)} ({whole} whole budget, {stopped} stopped early)"
        flattered = record.flattering()
        chosen = record.chosen()
        single = "—" if flattered is None else f"{flattered[0]:.2f} → {flattered[1]:.2f}"
        rows.append(
            [
                learner,
                trials,
                single,
                "—" if flattered is None else signed(flattered[2]),
                f"{chosen['mean']:.2f} ({chosen['runs']} runs)",
                f"`{chosen['trial_id']}`",
            ]
        )
    header = ["learner", "trials", "best single trial → its new runs", "flattering", "chosen: mean of new runs"]
    return [*header, "chosen trial"], rows


def _costs(studies: Studies) -> Rows:
    rows = []
    for learner in LEARNERS:
        record = _record(studies, learner)
        if record is None:
            rows.append([learner, "not exported yet", "—", "—", "—", "—"])
            continue
        costs = record.costs()
        rows.append(
            [
                learner,
                _minutes(costs["fit_wall_s"]),
                _minutes(costs["trials_wall_s"]),
                _minutes(costs["selection_s"]),
                _share(costs["overhead_share_median"]),
                _share(costs["fit_overhead_share"]),
            ]
        )
    header = ["learner", "study, wall minutes", "trials, minutes summed", "re-training the best, minutes summed"]
    header = [*header, "not training, median trial"]
    return [*header, "not training, the study's worker time"], rows


def _value(value) -> str:
    if isinstance(value, float):
        return f"{value:.3g}"
    return str(list(value)) if isinstance(value, (list, tuple)) else str(value)


def _settings(studies: Studies) -> Rows:
    """Each searched setting: the paper's value and each learner's tuned one."""
    rows = []
    for learner in LEARNERS:
        record = _record(studies, learner)
        if record is None:
            rows.append([learner, "—", "—", "not exported yet"])
            continue
        paper = studies.config(PAPER_SETTINGS).train_for(learner).section(registry.get(learner).section)
        chosen = record.chosen()
        for name in record.settings():
            rows.append([learner, name, _value(getattr(paper, name)), _value(chosen[f"param_{name}"])])
    return ["learner", "setting", "the paper's", "tuned"], rows


def _gain(studies: Studies) -> Rows:
    """Tuned minus the paper's settings, learner by learner, on the final seeds: one Holm family."""
    result = studies.compare(PAPER_SETTINGS, TUNED, list(LEARNERS), final=True)
    rows = []
    for row in result["agents"]:
        means = f"{row['mean_a']:.2f} → {row['mean_b']:.2f}"
        rows.append([row["agent"], means, *compare_cells(row, f"{row['runs_a']}, {row['runs_b']}")])
    header = ["learner", "mean: paper's settings → tuned", "runs", "seeds", "tuned - paper's settings"]
    return [*header, f"{confidence(studies, TUNED)} CI", "Holm p", "verdict"], rows


def _findings(studies: Studies) -> Rows:
    """The six findings with tuned learners beside question 1's verdicts (SB3, and JAX with the
    paper's settings)."""

    def claim(label: str) -> str:
        return "GA > every learner" if label.startswith("GA > every learner") else label

    found = {
        name: {claim(label): c for label, c in findings(headline(studies.summary(name))[0]["comparisons"])}
        for name in (REFERENCE, PAPER_SETTINGS, TUNED)
    }

    def cell(c: dict | None) -> str:
        return "—" if c is None else f"{signed(c['mean_difference'])} {interval(c)}: {c['verdict']}"

    rows = [
        [label, cell(found[TUNED][label]), cell(found[REFERENCE].get(label)), cell(found[PAPER_SETTINGS].get(label))]
        for label in found[TUNED]
    ]
    level = confidence(studies, TUNED)
    header = ["finding", f"tuned (JAX): difference [{level} CI]: verdict", "question 1 (SB3)", "question 1 (JAX)"]
    return header, rows


def _gap(studies: Studies) -> Rows:
    student = studies.summary(TUNED)["final"]["student"]
    gap = student["gap"]
    verdict = f"{signed(gap['mean_difference'])} {interval(gap)}, p {p_value(gap['p_value'])}: {gap['verdict']}"
    label = f"GA - {student['best_learner']} (the best tuned learner, chosen on the {student['chosen_on']} seeds)"
    return ["on the final seeds", "value"], [[label, verdict]]


def _trials_figure(learner: str):
    """The distribution of a learner's trial scores, the paper's settings marked by the mean of
    their runs' kept models on the eval seeds (question 1 on JAX; a trial's score is on the tuning
    seeds, another sample of the same scenarios)."""

    def draw(studies: Studies, path: Path) -> None:
        record = TuningRecord.read(studies.folder(study_folder(learner)))
        paper = [
            m["kept_eval_return"] for m in run_metrics(studies.folder(PAPER_SETTINGS)) if m.get("learner") == learner
        ]
        scores = {
            "whole budget": record.scores("finished"),
            "stopped early (score where stopped)": record.scores("stopped early"),
        }
        figure = trial_scores_figure(
            scores,
            reference=float(np.mean(paper)) if paper else None,
            reference_label=f"the paper's settings ({len(paper)} runs, eval seeds)",
            title=f"{learner}: {len(record.trials)} trials of its tuning study",
        )
        save_figure_as(figure, path)

    return draw


TUNING_SOURCE = "summary.json, trials.parquet and selection.parquet of results/tune-<learner>-q7"

TABLES = (
    PageTable("question-7-tuning", (), TUNING_SOURCE, _tuning),
    PageTable("question-7-costs", (), f"the timings in {TUNING_SOURCE}", _costs),
    PageTable(
        "question-7-settings",
        (PAPER_SETTINGS,),
        f"the chosen trial in {TUNING_SOURCE}, and results/{PAPER_SETTINGS}'s config",
        _settings,
    ),
    PageTable(
        "question-7-gain",
        (PAPER_SETTINGS, TUNED),
        f"`evodemo compare results/{PAPER_SETTINGS} results/{TUNED} --agents {','.join(LEARNERS)} --final`",
        _gain,
    ),
    PageTable(
        "question-7-findings",
        (REFERENCE, PAPER_SETTINGS, TUNED),
        f"the paper's findings of `evodemo report results/{TUNED}` beside question 1's",
        _findings,
    ),
    PageTable("question-7-gap", (TUNED,), f"the student section of `evodemo report results/{TUNED}`", _gap),
    PageTable(
        "question-7-training-times",
        (TUNED,),
        f"wall_s of each run's metrics.json in results/{TUNED}",
        training_times(TUNED, LEARNERS),
    ),
)

FIGURES = (
    *(
        PageFigure(
            f"question_7_trials_{learner}.png",
            (study_folder(learner), PAPER_SETTINGS),
            f"results/{study_folder(learner)}/trials.parquet and the runs of results/{PAPER_SETTINGS}",
            _trials_figure(learner),
        )
        for learner in LEARNERS
    ),
    *compare_figures(
        "question_7_gain",
        PAPER_SETTINGS,
        TUNED,
        list(LEARNERS),
        f"{{option}} of `evodemo compare results/{PAPER_SETTINGS} results/{TUNED} --final`",
        final=True,
    ),
)
