"""The tables and figures of the study pages, generated from the results folders in results/
(`evodemo results tables [--check]`, or `python -m orchestrator.results_pages [--check]`),
never typed.

A page holds each generated table between `<!-- table: NAME -->` and `<!-- /table -->`. TABLES
says, for each NAME, which results folders it needs (results/<folder>/, written by `evodemo
export`) and which part of their report or of a compare of them it is; FIGURES does the same
for the files of docs/figures/ that the pages show. A table or figure whose folders are not
there yet is skipped and named with what it needs; everything else is rebuilt from the folders
alone (offline, without weights, without Ray).
"""

from __future__ import annotations

import json
import re
import shutil
import sys
import tempfile
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from orchestrator.comparison import compare_runs, comparison_figure, curves_figure, improvement_figure
from orchestrator.config import ExperimentConfig
from orchestrator.errors import UserError
from orchestrator.report import build_report
from orchestrator.run_dir import RunDir
from workloads.evaluation.figures import save_figure_as
from workloads.learners import registry
from workloads.run_layout import (
    CONFIG_FILE,
    DEMO_SUMMARY_FILE,
    EXPORT_FILE,
    FIGURES_DIR,
    HELD_OUT_FILE,
    LEARNING_CURVE_FILE,
    METRICS_FILE,
    MODELS_DIR,
    SUMMARY_FILE,
    RunFolder,
    run_folders,
)

ROOT = Path(__file__).resolve().parent.parent
PAGES = (
    "README.md",
    "docs/getting-started.md",
    "docs/results/index.md",
    *(f"docs/results/{name}.md" for name in ("question-1", "question-2", "question-3", "question-4", "question-5")),
    "docs/results/question-6.md",
    "docs/results/backends.md",
    "docs/results/teachers.md",
)
"""The pages that may hold generated tables, relative to the repository."""
FIGURES_OUT = "docs/figures"
MARKER = re.compile(r"(<!-- table: (?P<name>[\w-]+) -->\n)(?P<body>.*?)(<!-- /table -->)", flags=re.S)

Rows = tuple[list[str], list[list[str]]]


class Studies:
    """The results folders under one directory, each reported once (in a temporary copy, so
    that nothing is written into results/) and compared on demand."""

    def __init__(self, results: str | Path, figures: bool = True) -> None:
        self.results = Path(results)
        self.figures = figures
        """False: reports without figures, when only page tables are wanted."""
        self._scratch = Path(tempfile.mkdtemp(prefix="evodemo-results-"))
        self._reported: dict[str, Path] = {}
        self._compared: dict[str, dict] = {}

    def has(self, name: str) -> bool:
        folder = self.results / name
        return (folder / EXPORT_FILE).is_file() or any(folder.glob("teachers-T*.json"))

    def folder(self, name: str) -> Path:
        return self.results / name

    def unfinished(self, name: str, learners: tuple[str, ...] | None = None) -> list[str]:
        """The runs `name`'s config plans (of `learners` only, when given) that its folder holds
        no finished run of (their run_key), e.g. a study exported while its last learners still
        train."""
        from workloads.run_layout import METRICS_FILE, MODELS_DIR, run_key, run_path

        models = self.folder(name) / MODELS_DIR
        if not self.folder(name).joinpath(CONFIG_FILE).is_file():  # a GA study's: no runs to wait for
            return []
        return [
            run_key(learner, k)
            for learner, runs in self.config(name).run_plan().items()
            if learners is None or learner in learners
            for k in range(runs)
            if not (run_path(models, learner, k) / METRICS_FILE).is_file()
        ]

    def config(self, name: str) -> ExperimentConfig:
        return RunDir.named(self.folder(name)).config()

    def reported(self, name: str) -> Path:
        """A copy of the folder with its report built (report.md, summary.json, figures/)."""
        if name not in self._reported:
            copy = self._scratch / name
            shutil.copytree(self.folder(name), copy)
            build_report(copy, self.config(name), draw_figures=self.figures)
            self._reported[name] = copy
        return self._reported[name]

    def summary(self, name: str) -> dict:
        return json.loads((self.reported(name) / SUMMARY_FILE).read_text())

    def compare(self, a: str, b: str, agents: list[str], **options) -> dict:
        """compare_runs of two folders, once per question asked (a table and its figures ask alike)."""
        key = repr((a, b, list(agents), sorted(options.items())))
        if key not in self._compared:
            self._compared[key] = compare_runs(self.folder(a), self.folder(b), agents, **options)
        return self._compared[key]

    def close(self) -> None:
        shutil.rmtree(self._scratch, ignore_errors=True)


@dataclass(frozen=True)
class PageTable:
    name: str
    needs: tuple[str, ...]
    """The results folders (results/<name>/) it is built from."""
    source: str
    """Where its numbers come from, for people."""
    build: Callable[[Studies], Rows]
    partial: bool = False
    """Built from its folders also while their studies are unfinished (it names its runs);
    otherwise it waits until every run their configs plan is there."""
    learners: tuple[str, ...] | None = None
    """The learners it reads, when it waits only for their runs (a compare of those agents is
    one Holm family of its own); None: every learner (a report's family holds them all)."""


@dataclass(frozen=True)
class PageFigure:
    file: str
    """Its name in docs/figures/."""
    needs: tuple[str, ...]
    source: str
    draw: Callable[[Studies, Path], None]
    """Writes the figure at the path given."""
    partial: bool = False
    learners: tuple[str, ...] | None = None
    """As PageTable.learners."""
    """As PageTable.partial."""


def _signed(value: float) -> str:
    return f"{value:+.2f}"


def _ci(row: dict) -> str:
    return f"[{row['ci_low']:.2f}, {row['ci_high']:.2f}]"


def _p(value: float) -> str:
    return f"{value:.2g}"


def _percent(share: float) -> str:
    return f"{share:.0%}".replace("%", " %")


def _confidence(studies: Studies, name: str) -> str:
    return _percent(studies.config(name).benchmark.confidence)


def _headline(summary: dict) -> tuple[dict, str]:
    """The final test set's statistics when the study has them, else the benchmark's."""
    if "final" in summary:
        return summary["final"], "final"
    return {"agents": summary.get("agents", []), "comparisons": summary.get("comparisons", [])}, "benchmark"


FINDING_LABELS = {"DQNRB vs DQN": 'DQNRB vs DQN ("preloading does not help")'}


def _findings(comparisons: list[dict]) -> list[tuple[str, dict]]:
    """(label, comparison) of the paper's six findings: the five pairs, and the GA against the
    closest of the paper's learners."""
    from orchestrator.report import PAPER_FINDINGS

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


def _finding_cells(c: dict) -> list[str]:
    return [
        f"{c['n_runs_a']}, {c['n_runs_b']}",
        str(c["n_seeds"]),
        _signed(c["mean_difference"]),
        _ci(c),
        _p(c["adjusted_p"]),
        c["verdict"],
    ]


def _study_findings(name: str) -> Callable[[Studies], Rows]:
    def build(studies: Studies) -> Rows:
        statistics, _ = _headline(studies.summary(name))
        header = ["finding", "runs (a, b)", "seeds", "mean difference", f"{_confidence(studies, name)} CI"]
        header += ["Holm p", "verdict"]
        return header, [[label, *_finding_cells(c)] for label, c in _findings(statistics["comparisons"])]

    return build


def _study_agents(name: str) -> Callable[[Studies], Rows]:
    def build(studies: Studies) -> Rows:
        statistics, _ = _headline(studies.summary(name))
        level = _confidence(studies, name)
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


def _run_0_verdict(c: dict | None) -> str:
    if c is None:
        return "—"
    return c["verdict"] if c["verdict"] == "holds" else f"{c['verdict']}, {_signed(c['mean_difference'])}"


def _question_1(studies: Studies) -> Rows:
    """The paper's findings over runs (the report's final seeds) and, beside each, its verdict
    with run 0 of every learner alone (one compare, its own Holm family)."""
    from orchestrator.report import PAPER_FINDINGS

    header, rows = _study_findings("paper-runs")(studies)
    learners = [name for name in registry.paper_learners() if name != "bc"]
    entries = {claim: f"{b}:{a}" for claim, a, b, _ in PAPER_FINDINGS if b is not None}
    entries |= {f"GA > {learner}": f"{learner}:ga" for learner in learners}
    compared = studies.compare("paper-runs", "paper-runs", list(entries.values()), final=True, runs=RUN_0)
    alone = dict(zip(entries, compared["agents"], strict=True))
    labels = {FINDING_LABELS.get(claim, claim): claim for claim in alone}
    ga = [row for claim, row in alone.items() if claim.startswith("GA > ")]
    for row in rows:
        if row[0].startswith("GA > every learner"):
            row.append(_run_0_verdict(min(ga, key=lambda c: c["mean_difference"])))
        else:
            row.append(_run_0_verdict(alone.get(labels.get(row[0], ""))))
    return [*header, "run 0 alone"], rows


def _question_1_convergence(studies: Studies) -> Rows:
    """Does PPOBC converge faster than PPO: the report's differences over runs of their learning
    curves (area under the curve, steps to the rule-based agent's eval return)."""
    training = studies.summary("paper-runs")["training"]
    rows = []
    for measure, runs_a, runs_b, point, interval in training["ppobc_vs_ppo"]:
        shown = "—" if np.isnan(point) else f"{point:+,.{0 if 'steps' in measure else 2}f}"
        rows.append([measure, f"{runs_a}, {runs_b}", shown, interval])
    threshold = f"{training['rule_based_eval_return']:.2f}"
    header = ["measure (rule-based eval return: " + threshold + ")", "runs (PPOBC, PPO)", "difference"]
    return [*header, f"{_confidence(studies, 'paper-runs')} CI"], rows


def _compare_cells(row: dict, runs: str) -> list[str]:
    return [runs, str(row["n"]), _signed(row["mean_difference"]), _ci(row), _p(row["adjusted_p"]), row["verdict"]]


def _question_2(studies: Studies) -> Rows:
    result = studies.compare(
        "paper-runs", "paper-horizon-termination", ["dqn", "dqnrb"], contrasts=[("dqnrb", "dqn")], final=True
    )
    runs = {side: {a: s["n_runs"] for a, s in result["summaries"][side].items()} for side in ("a", "b")}
    labels = {
        "a": ("DQNRB - DQN, horizon as a truncation (this project)", f"{runs['a']['dqnrb']}, {runs['a']['dqn']}"),
        "b": (
            "DQNRB - DQN, horizon as a termination (the published flags)",
            f"{runs['b']['dqnrb']}, {runs['b']['dqn']}",
        ),
        "b - a": (
            "how much the published flags change DQNRB - DQN",
            f"{runs['b']['dqnrb']}, {runs['b']['dqn']}, {runs['a']['dqnrb']}, {runs['a']['dqn']}",
        ),
    }
    rows = [[labels[r["in"]][0], *_compare_cells(r, labels[r["in"]][1])] for r in result["contrasts"]]
    for r in result["agents"]:
        rows.append(
            [f"{r['agent'].upper()}, termination - truncation", *_compare_cells(r, f"{r['runs_a']}, {r['runs_b']}")]
        )
    header = ["comparison", "runs", "seeds", "mean difference", f"{_confidence(studies, 'paper-runs')} CI"]
    return [*header, "Holm p", "verdict"], rows


QUESTION_3_BUDGETS = (
    (
        "each at its own budget: bcpi 10M plant steps, PPOBC 1M env steps",
        ("paper-runs", "paper-runs"),
    ),
    ("at equal simulated steps, 1M each", ("paper-runs", "paper-bcpi-1m")),
    ("at equal simulated steps, 3M each (PPOBC on the JAX backend)", ("paper-3m", "paper-3m")),
)
"""Question 3's comparisons of bcpi with PPOBC: label, (PPOBC's folder, bcpi's folder)."""


QUESTION_3_LEARNERS = ("ppobc", "bcpi")
"""The learners question 3's tables read: they wait only for these runs."""


def _probability(row: dict) -> str:
    return f"{row['probability_b_above_a']:.2f} [{row['probability_ci_low']:.2f}, {row['probability_ci_high']:.2f}]"


def _question_3(studies: Studies) -> Rows:
    """bcpi - PPOBC at three budgets (each compare its own Holm family), and at equal seconds of
    training from the report's learning curves."""
    rows = []
    for label, (a, b) in QUESTION_3_BUDGETS:
        row = studies.compare(a, b, ["ppobc:bcpi"], final=True)["agents"][0]
        cells = [f"{row['runs_a']}, {row['runs_b']}; {row['n']}", _signed(row["mean_difference"]), _ci(row)]
        command = f"`evodemo compare results/{a} results/{b} --agents ppobc:bcpi --final`"
        rows.append([label, *cells, _p(row["adjusted_p"]), _probability(row), row["verdict"], command])
    for pair in studies.summary("paper-runs").get("training", {}).get("equal_wall_clock", []):
        if pair[0] == "bcpi - ppobc":
            rows.append(
                [
                    f"at equal wall-clock seconds, {pair[1]:.0f} s of training (eval return)",
                    "eval seeds",
                    _signed(pair[4]),
                    pair[5],
                    "—",
                    "—",
                    "over runs",
                    "the training table of `evodemo report results/paper-runs`",
                ]
            )
    header = ["comparison", "runs (PPOBC, bcpi); seeds", "bcpi - PPOBC", f"{_confidence(studies, 'paper-runs')} CI"]
    return [*header, "Holm p", "P(bcpi > PPOBC) on a seed", "verdict", "command"], rows


QUESTION_3_STEPS = (
    ("PPOBC (JAX backend), 3M - 1M env steps", "ppobc", ("paper-runs-jax", "paper-3m")),
    ("bcpi, 3M - 1M plant steps", "bcpi", ("paper-bcpi-1m", "paper-3m")),
    ("bcpi, 10M - 3M plant steps", "bcpi", ("paper-3m", "paper-runs")),
)
"""What a learner gains from a larger budget: label, learner, (smaller budget's folder, larger's)."""


def _question_3_steps(studies: Studies) -> Rows:
    rows = []
    for label, learner, (a, b) in QUESTION_3_STEPS:
        row = studies.compare(a, b, [learner], final=True)["agents"][0]
        means = f"{row['mean_a']:.2f} → {row['mean_b']:.2f}"
        cells = _compare_cells(row, f"{row['runs_a']}, {row['runs_b']}")
        rows.append([label, means, *cells, f"`evodemo compare results/{a} results/{b} --agents {learner} --final`"])
    header = ["larger budget - smaller", "mean (smaller → larger)", "runs", "seeds", "difference"]
    return [*header, f"{_confidence(studies, 'paper-runs')} CI", "Holm p", "verdict", "command"], rows


QUESTION_4_PAIRS = (
    "dqnrb:dqn_sym",
    "ppobc:dqn_sym",
    "dqn:dqn_sym",
    "dqnrb:dqfd",
    "ppobc:dqfd",
    "dqn:dqfd",
    "ppobc:ppobc_kl",
)


QUESTION_4_LEARNERS = tuple(dict.fromkeys(name for pair in QUESTION_4_PAIRS for name in pair.split(":")))
"""The learners of QUESTION_4_PAIRS: the table waits only for their runs (its compare is their
Holm family, bcpi's runs are not in it)."""


def _question_4(studies: Studies) -> Rows:
    replicated = studies.compare("paper-runs", "paper-runs", list(QUESTION_4_PAIRS), final=True)["agents"]
    alone = studies.compare("paper-runs", "paper-runs", list(QUESTION_4_PAIRS), final=True, runs=RUN_0)["agents"]
    rows = []
    for row, once in zip(replicated, alone, strict=True):
        label = f"{row['agent_b']} vs {row['agent_a'].upper()}"
        rows.append([label, *_compare_cells(row, f"{row['runs_a']}, {row['runs_b']}"), _run_0_verdict(once)])
    header = ["comparison", "runs (a, b)", "seeds", "mean difference", f"{_confidence(studies, 'paper-runs')} CI"]
    return [*header, "Holm p", "verdict", "run 0 alone"], rows


QUESTION_5_LEARNERS = ("bc", "ppobc", "dqfd")
"""The students of question 5, each taught by the paper's GA (paper-runs) and the tuned GA."""
QUESTION_5_STUDIES = ("paper-runs", "paper-tuned-teacher")


def _question_5_students(studies: Studies) -> list[str]:
    """QUESTION_5_LEARNERS that both folders hold finished runs of (the others wait: the table
    is rebuilt when they come)."""
    held = [{run.learner_dir for run, _ in _finished_runs(studies.folder(name))} for name in QUESTION_5_STUDIES]
    return [learner for learner in QUESTION_5_LEARNERS if all(learner in names for names in held)]


def _question_5(studies: Studies) -> Rows:
    options = {"final": True, "differ_in": ("demonstrations",)}
    students = _question_5_students(studies)
    replicated = studies.compare(*QUESTION_5_STUDIES, students, **options)["agents"]
    alone = studies.compare(*QUESTION_5_STUDIES, students, **options, runs=RUN_0)
    by_agent = {r["agent"]: r for r in alone["agents"]}
    rows = []
    for row in replicated:
        cells = _compare_cells(row, f"{row['runs_a']}, {row['runs_b']}")
        rows.append([row["agent"], *cells[:5], _probability(row), cells[5], _run_0_verdict(by_agent.get(row["agent"]))])
    header = ["learner", "runs (paper GA, tuned GA)", "seeds", "tuned - paper teacher"]
    header += [f"{_confidence(studies, 'paper-runs')} CI", "Holm p", "P(tuned > paper)", "verdict", "run 0 alone"]
    return header, rows


def _question_6(studies: Studies) -> Rows:
    """Where the student stands: the best learner (chosen on the benchmark seeds) against the GA
    on the final seeds, and how much the GA's own luck moves it (the report's student section;
    the GA's spread with more than one GA run)."""
    student = studies.summary("paper-runs")["final"]["student"]
    gap, means, runs = student["gap"], student["ga_run_means"], student["ga_runs"]
    rows = [
        [
            f"GA - {student['best_learner']} (the best learner, chosen on the {student['chosen_on']} seeds; "
            f"{gap['n_runs_a']} and {gap['n_runs_b']} runs)",
            f"{_signed(gap['mean_difference'])} {_ci(gap)}, p {_p(gap['p_value'])} (its own test): {gap['verdict']}",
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


def _runs(count: int) -> str:
    return f"{count} run" if count == 1 else f"{count} runs"


def _question_5_teachers(studies: Studies) -> Rows:
    """The two teachers side by side: their demonstrations (demos.json), the GA on the final
    seeds (each study's report), and how faithfully BC imitates each (training_accuracy of the
    BC runs' metrics.json)."""
    rows = []
    for name, teacher in (("paper-runs", "the paper's GA"), ("paper-tuned-teacher", "the tuned GA")):
        demos = json.loads((studies.folder(name) / DEMO_SUMMARY_FILE).read_text())["summary"]
        agents = {r["agent"]: r for r in _headline(studies.summary(name))[0]["agents"]}
        accuracy = [m["training_accuracy"] for m in _run_metrics(studies.folder(name)) if m.get("learner") == "bc"]
        rows.append(
            [
                teacher,
                f"{demos['seeds_accepted']} of {demos['seeds_tried']}",
                f"{demos['mean_ga_return']:.2f}",
                f"{agents['ga']['mean']:.2f} ({_runs(agents['ga']['n_runs'])})" if "ga" in agents else "—",
                f"{min(accuracy):.2f} to {max(accuracy):.2f} ({_runs(len(accuracy))})" if accuracy else "—",
            ]
        )
    header = ["teacher", "demonstration seeds accepted", "their mean return", "the GA on the final seeds"]
    return [*header, "BC's training accuracy"], rows


BACKEND_LEARNERS = ("dqn", "dqnrb", "ppo", "ppobc")
"""The learners with a compiled backend, compared across the two backends' studies."""


def _backends_equivalence(studies: Studies) -> Rows:
    """Each compiled learner of results/paper-runs-jax against the same learner of
    results/paper-runs (stable-baselines3), on the final seeds, one Holm family."""
    result = studies.compare("paper-runs", "paper-runs-jax", list(BACKEND_LEARNERS), final=True)
    rows = []
    for row in result["agents"]:
        cells = _compare_cells(row, f"{row['runs_a']}, {row['runs_b']}")
        means = f"{row['mean_a']:.2f}, {row['mean_b']:.2f}"
        rows.append([row["agent"].upper(), means, *cells[:5], _p(row["adjusted_equivalence_p"]), cells[5]])
    header = ["learner", "mean: SB3, JAX", "runs (SB3, JAX)", "seeds", "JAX - SB3"]
    header += [f"{_confidence(studies, 'paper-runs')} CI", "Holm p (difference)", "Holm p (within +/-1)", "verdict"]
    return header, rows


def _question_1_backends(studies: Studies) -> Rows:
    """The paper's six findings on the final seeds with each backend's runs, side by side."""
    found = {}
    for name in ("paper-runs", "paper-runs-jax"):
        statistics, _ = _headline(studies.summary(name))
        found[name] = dict(_findings(statistics["comparisons"]))

    def cell(c: dict | None) -> str:
        return "—" if c is None else f"{_signed(c['mean_difference'])} {_ci(c)}: {c['verdict']}"

    def claim(label: str) -> str:
        return "GA > every learner" if label.startswith("GA > every learner") else label

    labels = list(dict.fromkeys([*found["paper-runs"], *found["paper-runs-jax"]]))
    by_claim = {name: {claim(label): c for label, c in found[name].items()} for name in found}
    rows = []
    for label in dict.fromkeys(claim(label) for label in labels):
        rows.append([label, *(cell(by_claim[name].get(label)) for name in ("paper-runs", "paper-runs-jax"))])
    level = _confidence(studies, "paper-runs")
    return ["finding", f"SB3: difference [{level} CI]: verdict", f"JAX: difference [{level} CI]: verdict"], rows


def _training_seconds(studies: Studies) -> Rows:
    """Per backend, the paper's five learners' training time summed over their runs (each run's
    wall_s in metrics.json), the RL learners' environment steps per second, and the compile time."""
    rows = []
    for name, backend in (("paper-runs", "SB3"), ("paper-runs-jax", "JAX")):
        runs = [m for m in _run_metrics(studies.folder(name)) if m.get("learner") in registry.paper_learners()]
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
    header = ["backend", "runs", "training s, summed over runs", "of it DQN, DQNRB, PPO, PPOBC"]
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
        for run, metrics in _finished_runs(studies.folder(name)):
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
        runs = [runs_of(name, learner) for name in ("paper-runs", "paper-runs-jax")]
        (early_a, late_a, kept_a, final_a), (early_b, late_b, kept_b, final_b) = (phases(r) for r in runs)
        n_a, n_b = (len(r) for r in runs)
        fisher = stats.fisher_exact([[kept_a, n_a - kept_a], [kept_b, n_b - kept_b]]).pvalue
        welch = stats.ttest_ind(final_a, final_b, equal_var=False).pvalue if min(n_a, n_b) > 1 else float("nan")
        rows.append(
            [
                learner.upper(),
                f"{early_a:.2f}, {early_b:.2f}",
                f"{late_a:.2f}, {late_b:.2f}",
                f"{kept_a} of {n_a}, {kept_b} of {n_b} (p = {_p(fisher)})",
                f"{np.mean(final_a):.2f}, {np.mean(final_b):.2f} (p = {_p(welch)})",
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


def _finished_runs(folder: Path) -> list[tuple[RunFolder, dict]]:
    """Every finished training run of a results folder or run directory (one with its
    metrics.json) and its metrics."""
    return [
        (run, json.loads((run.path / METRICS_FILE).read_text()))
        for run in run_folders(folder / MODELS_DIR)
        if (run.path / METRICS_FILE).is_file()
    ]


def _run_metrics(folder: Path) -> list[dict]:
    """The metrics.json of every finished training run of a results folder or run directory."""
    return [metrics for _, metrics in _finished_runs(folder)]


def _training_times(name: str, learners: tuple[str, ...] | None = None) -> Callable[[Studies], Rows]:
    """Per learner of a study (of `learners` only, when given): its finished runs, the wall-clock
    seconds one run took (wall_s of its metrics.json) and their sum."""

    def build(studies: Studies) -> Rows:
        walls: dict[str, list[float]] = {}
        for run, metrics in _finished_runs(studies.folder(name)):
            learner = metrics.get("learner", run.learner_dir)
            if (learners is None or learner in learners) and metrics.get("wall_s") is not None:
                walls.setdefault(learner, []).append(metrics["wall_s"])
        order = [learner for learner in (learners or sorted(walls)) if learner in walls]
        rows = [
            [
                learner,
                str(len(walls[learner])),
                f"{min(walls[learner]):,.0f} to {max(walls[learner]):,.0f}",
                f"{sum(walls[learner]):,.0f}",
            ]
            for learner in order
        ]
        return ["learner", "runs", "one run took, s", "summed, s"], rows

    return build


QUESTION_3_TRAINING = (
    ("PPOBC, 1M env steps, SB3", "paper-runs", "ppobc"),
    ("PPOBC, 1M env steps, JAX", "paper-runs-jax", "ppobc"),
    ("PPOBC, 3M env steps, JAX", "paper-3m", "ppobc"),
    ("bcpi, 1M plant steps", "paper-bcpi-1m", "bcpi"),
    ("bcpi, 3M plant steps", "paper-3m", "bcpi"),
    ("bcpi, 10M plant steps", "paper-runs", "bcpi"),
)
"""What question 3's runs cost: label, folder, learner (neither counts the BC run it starts from)."""


def _question_3_training(studies: Studies) -> Rows:
    rows = []
    for label, name, learner in QUESTION_3_TRAINING:
        header, found = _training_times(name, (learner,))(studies)
        rows.extend([label, f"`{name}`", *row[1:]] for row in found)
    return ["runs of", "results folder", *header[1:]], rows


def _results_folders(studies: Studies) -> Rows:
    """Each folder of results/: what it is, its runs finished of those its config plans (a
    tuning study's trials, a teachers study's horizons), when it was exported; and each folder
    a page table needs that is not there yet."""
    rows, present = [], set()
    for folder in sorted(p for p in studies.results.iterdir() if p.is_dir() and studies.has(p.name)):
        name = folder.name
        present.add(name)
        record = json.loads((folder / EXPORT_FILE).read_text()) if (folder / EXPORT_FILE).is_file() else {}
        exported_on = record.get("exported_at", "")[:10] or "—"
        if record.get("kind") == "tuning":
            trials = json.loads((folder / SUMMARY_FILE).read_text())["trials"]
            rows.append([f"`{name}`", "a GA or learner tuning study", f"{trials} trials", exported_on])
        elif not (folder / CONFIG_FILE).is_file():
            horizons = sorted(int(p.stem.removeprefix("teachers-T")) for p in folder.glob("teachers-T*.json"))
            rows.append([f"`{name}`", "teachers against the optimum", f"T = {', '.join(map(str, horizons))}", "—"])
        else:
            planned = sum(studies.config(name).run_plan().values())
            finished = planned - len(studies.unfinished(name))
            rows.append([f"`{name}`", "a study", f"{finished} of {planned} runs", exported_on])
    needed = sorted({need for table in TABLES.values() for need in table.needs} - present)
    rows += [[f"`{name}`", "not exported yet", "—", "—"] for name in needed]
    return ["results folder", "what", "finished", "exported"], rows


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
    study's budget (results/tune-ga: summary.json, held_out.json)."""
    from orchestrator.config import load_config

    folder = studies.folder("tune-ga")
    held_out = json.loads((folder / HELD_OUT_FILE).read_text())
    paper = load_config(ROOT / "configs" / "paper.yaml").ga.to_dict()
    # The settings a study did not tune are the paper's.
    best = {**paper, **json.loads((folder / SUMMARY_FILE).read_text())["best"]}
    difference = (
        f"{_signed(held_out['mean_difference'])} {_ci(held_out)}, p = {_p(held_out['p_value'])}: {held_out['verdict']}"
    )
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
    importance = json.loads((studies.folder("tune-ga") / SUMMARY_FILE).read_text())["parameter_importance"]
    ordered = sorted(importance.items(), key=lambda kv: -kv[1])
    return ["setting", "importance"], [[name, f"{value:.2f}"] for name, value in ordered]


def _teachers(studies: Studies) -> Rows:
    short, long = (json.loads((studies.folder("teachers") / f"teachers-T{t}.json").read_text()) for t in (20, 100))
    at_100 = {row["teacher"]: row for row in long["summary"]}
    rows = []
    for row in short["summary"]:
        other = at_100.get(row["teacher"])
        cells = (
            ["—"] * 3
            if other is None
            else [f"{other['mean_return']:.2f}", f"{other['mean_gap']:.2f}", _percent(other["share_at_reference"])]
        )
        label = "tuned (for T = 100)" if row["teacher"] == "tuned" else row["teacher"]
        rows.append([label, f"{row['mean_gap']:.3f}", _percent(row["share_at_reference"]), *cells])
    header = ["teacher", "T = 20: mean gap to the optimum", "at the optimum", "T = 100: mean return"]
    return [*header, "mean gap to the long GA", "at or above it"], rows


TABLES = {
    table.name: table
    for table in (
        PageTable(
            "results-folders",
            (),
            "the folders of results/ and their configs, and the folders the other tables need",
            _results_folders,
        ),
        PageTable(
            "quick-findings",
            ("quick",),
            "the paper's findings in `evodemo report results/quick` (final seeds)",
            _study_findings("quick"),
        ),
        PageTable(
            "quick-agents",
            ("quick",),
            "the agents table of `evodemo report results/quick` (final seeds)",
            _study_agents("quick"),
        ),
        PageTable(
            "question-1",
            ("paper-runs",),
            "the final seeds' paired comparisons of `evodemo report results/paper-runs`; the run-0 column from "
            "`evodemo compare results/paper-runs results/paper-runs --agents ... --final --runs 1`",
            _question_1,
            partial=True,
        ),
        PageTable(
            "question-1-agents",
            ("paper-runs",),
            "the agents table of `evodemo report results/paper-runs` (final seeds)",
            _study_agents("paper-runs"),
            partial=True,
        ),
        PageTable(
            "question-1-convergence",
            ("paper-runs",),
            "the PPOBC - PPO training table of `evodemo report results/paper-runs`",
            _question_1_convergence,
            learners=("ppo", "ppobc"),
        ),
        PageTable(
            "question-2-training",
            ("paper-horizon-termination",),
            "the runs' metrics.json (wall_s) in results/paper-horizon-termination",
            _training_times("paper-horizon-termination"),
        ),
        PageTable(
            "question-4-training",
            ("paper-runs",),
            "the runs' metrics.json (wall_s) in results/paper-runs",
            _training_times("paper-runs", ("dqn_sym", "dqfd", "ppobc_kl")),
            learners=("dqn_sym", "dqfd", "ppobc_kl"),
        ),
        PageTable(
            "question-5-training",
            ("paper-tuned-teacher",),
            "the runs' metrics.json (wall_s) in results/paper-tuned-teacher",
            _training_times("paper-tuned-teacher"),
        ),
        PageTable(
            "question-2",
            ("paper-runs", "paper-horizon-termination"),
            "`evodemo compare results/paper-runs results/paper-horizon-termination --agents dqn,dqnrb --contrast "
            "dqnrb-dqn --final`",
            _question_2,
            learners=("dqn", "dqnrb"),
        ),
        PageTable(
            "question-3",
            ("paper-runs", "paper-bcpi-1m", "paper-3m"),
            "`evodemo compare ... --agents ppobc:bcpi --final` at three budgets, and the equal-wall-clock row of "
            "results/paper-runs' report",
            _question_3,
            learners=QUESTION_3_LEARNERS,
        ),
        PageTable(
            "question-3-training",
            ("paper-runs", "paper-runs-jax", "paper-bcpi-1m", "paper-3m"),
            "the runs' metrics.json (wall_s) in the four results folders",
            _question_3_training,
            learners=QUESTION_3_LEARNERS,
        ),
        PageTable(
            "question-3-steps",
            ("paper-runs", "paper-runs-jax", "paper-bcpi-1m", "paper-3m"),
            "`evodemo compare` of one learner's runs at two budgets",
            _question_3_steps,
            learners=QUESTION_3_LEARNERS,
        ),
        PageTable(
            "question-4",
            ("paper-runs",),
            "`evodemo compare results/paper-runs results/paper-runs --agents ... --final`; the run-0 column with "
            "`--runs 1`",
            _question_4,
            learners=QUESTION_4_LEARNERS,
        ),
        PageTable(
            "question-5",
            ("paper-runs", "paper-tuned-teacher"),
            "`evodemo compare results/paper-runs results/paper-tuned-teacher --agents bc,ppobc,dqfd --final "
            "--differ-in demonstrations` (of the three, those both folders hold); the run-0 column with `--runs 1`",
            _question_5,
            partial=True,
        ),
        PageTable(
            "question-6",
            ("paper-runs",),
            "the student section of `evodemo report results/paper-runs` (final seeds)",
            _question_6,
            partial=True,
        ),
        PageTable(
            "question-5-teachers",
            ("paper-runs", "paper-tuned-teacher"),
            "demos.json, the reports' agents tables and the BC runs' metrics.json of results/paper-runs and "
            "results/paper-tuned-teacher",
            _question_5_teachers,
            learners=("bc",),
        ),
        PageTable(
            "backends-equivalence",
            ("paper-runs", "paper-runs-jax"),
            "`evodemo compare results/paper-runs results/paper-runs-jax --agents dqn,dqnrb,ppo,ppobc --final`",
            _backends_equivalence,
            partial=True,
        ),
        PageTable(
            "question-1-backends",
            ("paper-runs", "paper-runs-jax"),
            "the paper's findings of `evodemo report results/paper-runs` and `evodemo report results/paper-runs-jax`",
            _question_1_backends,
            partial=True,
        ),
        PageTable(
            "backends-kept-models",
            ("paper-runs", "paper-runs-jax"),
            "the runs' learning curves and metrics.json in results/paper-runs and results/paper-runs-jax",
            _backends_kept_models,
            partial=True,
        ),
        PageTable(
            "backends-training",
            ("paper-runs", "paper-runs-jax"),
            "the runs' metrics.json in results/paper-runs and results/paper-runs-jax",
            _training_seconds,
            partial=True,
        ),
        PageTable(
            "tuned-ga",
            ("tune-ga",),
            f"results/tune-ga/{SUMMARY_FILE} and {HELD_OUT_FILE} of `evodemo tune ga --config configs/tune-ga.yaml`",
            _tuned_ga,
        ),
        PageTable(
            "tuned-ga-importance",
            ("tune-ga",),
            f"the parameter importance in results/tune-ga/{SUMMARY_FILE}",
            _tuned_ga_importance,
        ),
        PageTable(
            "teachers",
            ("teachers",),
            "results/teachers/teachers-T20.json and teachers-T100.json of `evodemo teachers`",
            _teachers,
        ),
    )
}
"""Every table a page may hold, by the NAME of its markers."""


def _report_figure(folder: str, figure: str) -> Callable[[Studies, Path], None]:
    def draw(studies: Studies, path: Path) -> None:
        shutil.copyfile(studies.reported(folder) / FIGURES_DIR / f"{figure}.png", path)

    return draw


def _compare_figure(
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


FIGURES = {
    figure.file: figure
    for figure in (
        *(
            PageFigure(
                f"runs_{name}.png",
                ("paper-runs",),
                f"figures/{report}.png of results/paper-runs' report",
                _report_figure("paper-runs", report),
            )
            for name, report in (
                ("fig5_agents_final", "fig5_agents_final"),
                ("learning_curves", "fig_learning_curves"),
                ("learning_curves_seconds", "fig_learning_curves_seconds"),
                ("probability_of_improvement_final", "fig_probability_of_improvement_final"),
                ("performance_profile", "fig_performance_profile"),
            )
        ),
        PageFigure(
            "runs_learning_curves_3m.png",
            ("paper-3m",),
            "fig_learning_curves of results/paper-3m",
            _report_figure("paper-3m", "fig_learning_curves"),
        ),
        PageFigure(
            "runs_dqnrb_flags.png",
            ("paper-runs", "paper-horizon-termination"),
            "--figure of question 2's compare",
            _compare_figure(
                "paper-runs",
                "paper-horizon-termination",
                ["dqn", "dqnrb"],
                "conditions",
                contrasts=[("dqnrb", "dqn")],
                final=True,
            ),
            learners=("dqn", "dqnrb"),
        ),
        PageFigure(
            "runs_beyond_paper_improvement.png",
            ("paper-runs",),
            "--improvement-figure of question 4's compare",
            _compare_figure("paper-runs", "paper-runs", list(QUESTION_4_PAIRS), "improvement", final=True),
        ),
        *(
            PageFigure(
                f"runs_tuned_teacher{suffix}.png",
                QUESTION_5_STUDIES,
                f"{option} of question 5's compare",
                _compare_figure(
                    *QUESTION_5_STUDIES, _question_5_students, kind, final=True, differ_in=("demonstrations",)
                ),
                partial=True,
            )
            for suffix, kind, option in (
                ("", "conditions", "--figure"),
                ("_improvement", "improvement", "--improvement-figure"),
            )
        ),
        PageFigure(
            "backends_learning_curves.png",
            ("paper-runs", "paper-runs-jax"),
            "--curves-figure of the backends' compare",
            _compare_figure("paper-runs", "paper-runs-jax", list(BACKEND_LEARNERS), "curves", final=True),
            partial=True,
        ),
    )
}
"""Every figure of docs/figures/ that results folders rebuild, by file name."""


@dataclass
class PagesOutcome:
    written: list[str] = field(default_factory=list)
    skipped: list[tuple[str, str]] = field(default_factory=list)
    """(table or figure, the results folders it needs that are not there)."""
    differing: list[str] = field(default_factory=list)
    """page: table whose text differs from what the folders give."""


def markdown_table(rows: Rows) -> str:
    header, body = rows
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    return "\n".join(lines + ["| " + " | ".join(str(cell) for cell in row) + " |" for row in body]) + "\n"


def page_markers(root: Path = ROOT) -> list[tuple[str, str]]:
    """(page, table name) of every table marker on the pages."""
    return [
        (page, m["name"])
        for page in PAGES
        if (root / page).is_file()
        for m in MARKER.finditer((root / page).read_text())
    ]


def _missing(
    studies: Studies, needs: tuple[str, ...], partial: bool = False, learners: tuple[str, ...] | None = None
) -> str | None:
    """What of `needs` is not there yet: folders, or (unless `partial`) runs of their plans (of
    `learners` only, when given)."""
    absent = [f"results/{name}/" for name in needs if not studies.has(name)]
    if not absent and not partial:
        for name in needs:
            unfinished = studies.unfinished(name, learners)
            if unfinished:
                shown = ", ".join(unfinished[:3]) + (f" and {len(unfinished) - 3} more" if len(unfinished) > 3 else "")
                absent.append(f"results/{name}/ finished ({shown} not yet)")
    return ", ".join(absent) if absent else None


def build_tables(studies: Studies, outcome: PagesOutcome) -> dict[str, str]:
    """{table name: its Markdown} of every table whose results folders are there; the others
    noted as skipped in `outcome`."""
    built = {}
    for name, table in TABLES.items():
        missing = _missing(studies, table.needs, table.partial, table.learners)
        if missing is not None:
            outcome.skipped.append((f"table {name}", missing))
        else:
            built[name] = markdown_table(table.build(studies))
    return built


def refresh_pages(built: dict[str, str], outcome: PagesOutcome, *, write: bool, root: Path = ROOT) -> None:
    """Note in `outcome` each page table that differs from `built` (and, with `write`, replace it)."""
    unknown = [f"{page}: {name}" for page, name in page_markers(root) if name not in TABLES]
    if unknown:
        raise UserError(f"table markers without a generator: {', '.join(unknown)}; add them to TABLES in {__name__}")
    for page in PAGES:
        _refresh_page(root / page, page, built, outcome, write)


def regenerate(
    results: str | Path = "results", *, write: bool = True, figures: bool = True, root: Path = ROOT
) -> PagesOutcome:
    """Rebuild every page table (and, with `figures`, every figure) whose results folders are in
    `results`; with `write`, into the pages and docs/figures/, else only note the tables that
    differ. UserError for a marker no table of TABLES has."""
    studies, outcome = Studies(results, figures), PagesOutcome()
    try:
        refresh_pages(build_tables(studies, outcome), outcome, write=write, root=root)
        for file, figure in FIGURES.items() if figures else ():
            missing = _missing(studies, figure.needs, figure.partial, figure.learners)
            if missing is not None:
                outcome.skipped.append((f"figure {file}", missing))
            elif write:
                figure.draw(studies, root / FIGURES_OUT / file)
                outcome.written.append(f"{FIGURES_OUT}/{file}")
    finally:
        studies.close()
    return outcome


def _refresh_page(path: Path, page: str, built: dict[str, str], outcome: PagesOutcome, write: bool) -> None:
    if not path.is_file():
        return
    text = path.read_text()

    def replace(match: re.Match) -> str:
        name = match["name"]
        if name not in built:
            return match[0]
        if match["body"] != built[name]:
            outcome.differing.append(f"{page}: {name}")
        return match[1] + built[name] + match[4]

    new = MARKER.sub(replace, text)
    if write and new != text:
        path.write_text(new)
        outcome.written.append(page)


def check_pages(results: str | Path = "results", root: Path = ROOT) -> tuple[list[str], list[tuple[str, str]]]:
    """(page: table that differs from what results/ gives now, the tables skipped and what
    they need); nothing is written."""
    outcome = regenerate(results, write=False, figures=False, root=root)
    return outcome.differing, [s for s in outcome.skipped if s[0].startswith("table ")]


def write_pages(results: str | Path = "results", root: Path = ROOT) -> PagesOutcome:
    """Every page table and figure that results/ can give, written."""
    return regenerate(results, root=root)


def _main(argv: list[str]) -> int:
    """`python -m orchestrator.results_pages [--check]`: as `evodemo results tables`."""
    if "--check" in argv:
        differing, skipped = check_pages()
    else:
        outcome = write_pages()
        differing, skipped = [], outcome.skipped
        print("\n".join(f"wrote {line}" for line in outcome.written))
    print("\n".join(f"skipped {name}: needs {need}" for name, need in skipped))
    print("\n".join(f"differs: {where}" for where in differing), file=sys.stderr)
    return 1 if differing else 0


if __name__ == "__main__":
    sys.exit(_main(sys.argv[1:]))
