"""The teachers: the GA's tuned settings against the paper's and what each setting explained,
and the teachers against the optimum at two horizons (docs/results/teachers.md)."""

from __future__ import annotations

import json

from orchestrator.config import load_config
from orchestrator.results_pages.cells import interval, p_value, percent, signed
from orchestrator.results_pages.engine import ROOT, PageTable, Rows, Studies
from workloads.run_layout import HELD_OUT_FILE, SUMMARY_FILE

TUNED_GA = "tune-ga"
"""The GA's tuning study: `evodemo tune ga --config configs/tune-ga.yaml`."""
TEACHERS = "teachers"
"""The teachers against the optimum: `evodemo teachers`."""
HORIZONS = (20, 100)
"""The horizons of its files teachers-T20.json and teachers-T100.json."""
PAPER_CONFIG = ROOT / "configs" / "paper.yaml"
"""Whose GA settings the tuned ones are shown beside."""

GA_COLUMNS = (
    ("population", "population_size"),
    ("generations", "generations"),
    ("crossover", "crossover_rate"),
    ("mutation rate", "mutation_rate"),
    ("mutation", "mutation"),
    ("tournament", "tournament_size"),
    ("elitism", "elitism"),
)
"""(column, GA setting) of the tuned-GA table."""


def _ga_cell(value) -> str:
    return f"{value:.3g}" if isinstance(value, float) else str(value)


def _tuned_ga(studies: Studies) -> Rows:
    """The paper's GA settings and the GA study's best, and their held-out comparison at the
    study's budget (its results folder: summary.json, held_out.json)."""
    folder = studies.folder(TUNED_GA)
    held_out = json.loads((folder / HELD_OUT_FILE).read_text())
    paper = load_config(PAPER_CONFIG).ga.to_dict()
    # The settings a study did not tune are the paper's.
    best = {**paper, **json.loads((folder / SUMMARY_FILE).read_text())["best"]}
    difference = f"{signed(held_out['mean_difference'])} {interval(held_out)}, p = {p_value(held_out['p_value'])}: "
    difference += held_out["verdict"]
    rows = [
        ["paper", *(_ga_cell(paper[key]) for _, key in GA_COLUMNS), f"{held_out['paper_mean']:.2f}", ""],
        ["tuned", *(_ga_cell(best[key]) for _, key in GA_COLUMNS), f"{held_out['tuned_mean']:.2f}", difference],
    ]
    seeds, budget = held_out["seeds"], held_out["budget"]
    return [
        "GA",
        *(name for name, _ in GA_COLUMNS),
        f"mean on {seeds} seeds at {budget:,} evaluations",
        "tuned - paper",
    ], rows


def _tuned_ga_importance(studies: Studies) -> Rows:
    """How much of the GA study's score each setting explained (Optuna's importance)."""
    importance = json.loads((studies.folder(TUNED_GA) / SUMMARY_FILE).read_text())["parameter_importance"]
    ordered = sorted(importance.items(), key=lambda kv: -kv[1])
    return ["setting", "importance"], [[name, f"{value:.2f}"] for name, value in ordered]


def _teachers(studies: Studies) -> Rows:
    short, long = (json.loads((studies.folder(TEACHERS) / f"teachers-T{t}.json").read_text()) for t in HORIZONS)
    at_100 = {row["teacher"]: row for row in long["summary"]}
    rows = []
    for row in short["summary"]:
        other = at_100.get(row["teacher"])
        cells = (
            ["—"] * 3
            if other is None
            else [f"{other['mean_return']:.2f}", f"{other['mean_gap']:.2f}", percent(other["share_at_reference"])]
        )
        label = "tuned (for T = 100)" if row["teacher"] == "tuned" else row["teacher"]
        rows.append([label, f"{row['mean_gap']:.3f}", percent(row["share_at_reference"]), *cells])
    header = ["teacher", "T = 20: mean gap to the optimum", "at the optimum", "T = 100: mean return"]
    return [*header, "mean gap to the long GA", "at or above it"], rows


TABLES = (
    PageTable(
        "tuned-ga",
        (TUNED_GA,),
        f"results/{TUNED_GA}/{SUMMARY_FILE} and {HELD_OUT_FILE} of `evodemo tune ga --config configs/tune-ga.yaml`",
        _tuned_ga,
    ),
    PageTable(
        "tuned-ga-importance",
        (TUNED_GA,),
        f"the parameter importance in results/{TUNED_GA}/{SUMMARY_FILE}",
        _tuned_ga_importance,
    ),
    PageTable(
        "teachers",
        (TEACHERS,),
        f"results/{TEACHERS}/teachers-T20.json and teachers-T100.json of `evodemo teachers`",
        _teachers,
    ),
)

FIGURES = ()
