"""The cells and builders the declaration modules share: how a difference, an interval or a
p-value is written, how a generated paragraph is worded and wrapped, a study's findings and
agents tables, its runs' training times, and the figures copied from a report or drawn from a
compare."""

from __future__ import annotations

import json
import re
import shutil
from collections.abc import Callable
from pathlib import Path

from orchestrator.comparison import comparison_figure, curves_figure, improvement_figure
from orchestrator.report import PAPER_FINDINGS
from orchestrator.results_pages.engine import PageFigure, Rows, Studies
from workloads.evaluation.figures import save_figure_as
from workloads.learners import registry
from workloads.run_layout import FIGURES_DIR, METRICS_FILE, MODELS_DIR, RunFolder, run_folders


def signed(value: float) -> str:
    return f"{value:+.2f}"


def interval(row: dict) -> str:
    return f"[{row['ci_low']:.2f}, {row['ci_high']:.2f}]"


def p_value(value: float) -> str:
    return f"{value:.2g}"


def percent(share: float) -> str:
    return f"{share:.0%}".replace("%", " %")


def confidence(studies: Studies, name: str) -> str:
    return percent(studies.config(name).benchmark.confidence)


NUMBER_WORDS = (
    "zero", "one", "two", "three", "four", "five", "six", "seven", "eight", "nine", "ten", "eleven", "twelve",
    "thirteen", "fourteen", "fifteen", "sixteen", "seventeen", "eighteen", "nineteen", "twenty",
)  # fmt: skip
ORDINAL_WORDS = (
    "zeroth", "first", "second", "third", "fourth", "fifth", "sixth", "seventh", "eighth", "ninth", "tenth",
    "eleventh", "twelfth", "thirteenth", "fourteenth", "fifteenth", "sixteenth", "seventeenth", "eighteenth",
    "nineteenth", "twentieth",
)  # fmt: skip


def number_word(count: int) -> str:
    """A count as prose writes it: in words to twenty, in digits above."""
    return NUMBER_WORDS[count] if 0 <= count < len(NUMBER_WORDS) else f"{count:,}"


def ordinal_word(place: int) -> str:
    """A place in an order (1: first) in words to the twentieth, in digits above."""
    return ORDINAL_WORDS[place] if 0 <= place < len(ORDINAL_WORDS) else f"{place:,}th"


def listed(items: list[str]) -> str:
    """The items as prose joins them: "a", "a and b", "a, b and c"."""
    return items[0] if len(items) == 1 else f"{', '.join(items[:-1])} and {items[-1]}"


PROSE_WIDTH = 95
"""The column the pages' paragraphs are wrapped at."""
OPENS_A_BLOCK = re.compile(r"(?:[-+*>|=]+|#{1,6}|\d+[.)]|<.*)")
"""A word that, first on a line, would make Markdown read the line as something other than the
paragraph's (a list item, a heading, a quote, a table row, HTML)."""


def paragraph(*sentences: str, width: int = PROSE_WIDTH) -> str:
    """The sentences as one Markdown paragraph, wrapped at `width` columns; a word that would
    open a block when first on a line stays on the line before."""
    lines: list[str] = []
    for word in " ".join(sentences).split():
        if lines and (len(lines[-1]) + 1 + len(word) <= width or OPENS_A_BLOCK.fullmatch(word)):
            lines[-1] += f" {word}"
        else:
            lines.append(word)
    return "\n".join(lines)


def headline(summary: dict) -> tuple[dict, str]:
    """The final test set's statistics when the study has them, else the benchmark's."""
    if "final" in summary:
        return summary["final"], "final"
    return {"agents": summary.get("agents", []), "comparisons": summary.get("comparisons", [])}, "benchmark"


FINDING_LABELS = {"DQNRB vs DQN": 'DQNRB vs DQN ("preloading does not help")'}


def findings(comparisons: list[dict]) -> list[tuple[str, dict]]:
    """(label, comparison) of the paper's six findings: the five pairs, and the GA against the
    closest of the paper's learners."""
    by_claim = {c["claim"]: c for c in comparisons}
    found = [
        (FINDING_LABELS.get(claim, claim), by_claim[claim])
        for claim, _, b, _ in PAPER_FINDINGS
        if b and claim in by_claim
    ]
    paper = set(registry.paper_learners())
    ga = [c for c in comparisons if c["claim"].startswith("GA > ") and c["b"] in paper]
    if ga:
        closest = min(ga, key=lambda c: c["mean_difference"])
        found.append((f"GA > every learner (closest paper learner: {closest['b'].upper()})", closest))
    return found


def finding_cells(c: dict) -> list[str]:
    return [
        f"{c['n_runs_a']}, {c['n_runs_b']}",
        str(c["n_seeds"]),
        signed(c["mean_difference"]),
        interval(c),
        p_value(c["adjusted_p"]),
        c["verdict"],
    ]


def study_findings(name: str) -> Callable[[Studies], Rows]:
    def build(studies: Studies) -> Rows:
        statistics, _ = headline(studies.summary(name))
        header = ["finding", "runs (a, b)", "seeds", "mean difference", f"{confidence(studies, name)} CI"]
        header += ["Holm p", "verdict"]
        return header, [[label, *finding_cells(c)] for label, c in findings(statistics["comparisons"])]

    return build


def study_agents(name: str) -> Callable[[Studies], Rows]:
    def build(studies: Studies) -> Rows:
        statistics, _ = headline(studies.summary(name))
        level = confidence(studies, name)
        rows = [
            [
                r["agent"],
                str(r["n_runs"]),
                str(r["n_seeds"]),
                f"{r['mean']:.2f}",
                f"[{r['mean_ci_low']:.2f}, {r['mean_ci_high']:.2f}]",
                f"{r['iqm']:.2f}",
                f"[{r['iqm_ci_low']:.2f}, {r['iqm_ci_high']:.2f}]",
            ]
            for r in statistics["agents"]
        ]
        return ["agent", "runs", "seeds", "mean", f"mean {level} CI", "IQM", f"IQM {level} CI"], rows

    return build


RUN_0 = 1
"""The "run 0 alone" columns compare the first run of each learner: one network per learner, as
in the paper's study."""


def run_0_verdict(c: dict | None) -> str:
    if c is None:
        return "—"
    return c["verdict"] if c["verdict"] == "holds" else f"{c['verdict']}, {signed(c['mean_difference'])}"


def compare_cells(row: dict, runs: str) -> list[str]:
    return [
        runs,
        str(row["n"]),
        signed(row["mean_difference"]),
        interval(row),
        p_value(row["adjusted_p"]),
        row["verdict"],
    ]


def probability(row: dict) -> str:
    return f"{row['probability_b_above_a']:.2f} [{row['probability_ci_low']:.2f}, {row['probability_ci_high']:.2f}]"


def runs_text(count: int) -> str:
    return f"{count} run" if count == 1 else f"{count} runs"


def finished_runs(folder: Path) -> list[tuple[RunFolder, dict]]:
    """Every finished training run of a results folder or run directory (one with its
    metrics.json) and its metrics."""
    return [
        (run, json.loads((run.path / METRICS_FILE).read_text()))
        for run in run_folders(folder / MODELS_DIR)
        if (run.path / METRICS_FILE).is_file()
    ]


def run_metrics(folder: Path) -> list[dict]:
    """The metrics.json of every finished training run of a results folder or run directory."""
    return [metrics for _, metrics in finished_runs(folder)]


def run_walls(studies: Studies, name: str, learners: tuple[str, ...] | None = None) -> dict[str, list[float]]:
    """{learner: the wall-clock seconds each of its finished runs took (wall_s of its
    metrics.json)} of a study, of `learners` only when given, in their order (else by name)."""
    walls: dict[str, list[float]] = {}
    for run, metrics in finished_runs(studies.folder(name)):
        learner = metrics.get("learner", run.learner_dir)
        if (learners is None or learner in learners) and metrics.get("wall_s") is not None:
            walls.setdefault(learner, []).append(metrics["wall_s"])
    return {learner: walls[learner] for learner in (learners or sorted(walls)) if learner in walls}


def training_times(name: str, learners: tuple[str, ...] | None = None) -> Callable[[Studies], Rows]:
    """Per learner of a study (of `learners` only, when given): its finished runs, the wall-clock
    seconds one run took (wall_s of its metrics.json) and their sum."""

    def build(studies: Studies) -> Rows:
        rows = [
            [learner, str(len(seconds)), f"{min(seconds):,.0f} to {max(seconds):,.0f}", f"{sum(seconds):,.0f}"]
            for learner, seconds in run_walls(studies, name, learners).items()
        ]
        return ["learner", "runs", "one run took, s", "summed, s"], rows

    return build


def report_figure(folder: str, figure: str) -> Callable[[Studies, Path], None]:
    def draw(studies: Studies, path: Path) -> None:
        shutil.copyfile(studies.reported(folder) / FIGURES_DIR / f"{figure}.png", path)

    return draw


def compare_figure(
    a: str, b: str, agents: list[str] | Callable[[Studies], list[str]], kind: str, **options
) -> Callable[[Studies, Path], None]:
    """`agents`: the agents compared, or what gives them from the folders."""

    def draw(studies: Studies, path: Path) -> None:
        result = studies.compare(a, b, agents(studies) if callable(agents) else agents, **options)
        shown = (f"results/{a}", f"results/{b}")
        if kind == "curves":
            drawn = curves_figure(result, studies.folder(a), studies.folder(b), shown)
        else:
            drawn = (comparison_figure if kind == "conditions" else improvement_figure)(result, *shown)
        save_figure_as(drawn, path)

    return draw


COMPARE_FIGURES = (("", "conditions", "--figure"), ("_improvement", "improvement", "--improvement-figure"))
"""(file suffix, kind, the compare option that draws it) of the two figures a compare gives."""


def compare_figures(stem: str, a: str, b: str, agents, source: str, partial: bool = False, **options) -> tuple:
    """A compare's conditions figure (`<stem>.png`) and its probability-of-improvement figure
    (`<stem>_improvement.png`); `source` is formatted with the compare option that draws each."""
    return tuple(
        PageFigure(
            f"{stem}{suffix}.png",
            (a, b),
            source.format(option=option),
            compare_figure(a, b, agents, kind, **options),
            partial=partial,
        )
        for suffix, kind, option in COMPARE_FIGURES
    )
