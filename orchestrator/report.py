"""The study's report, rebuilt from the stores of a run directory without recomputing anything:
figures (PNG and SVG), report.md, a self-contained report.html and summary.json."""

from __future__ import annotations

import base64
import html
import json
import shutil
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq

from orchestrator.benchmark_runs import BENCHMARK, FINAL, SHORT_HORIZON, current_fingerprints, latest_results
from orchestrator.config import BenchmarkSettings, ExperimentConfig, load_config
from orchestrator.errors import UserError, output_directory
from orchestrator.run_lease import hold_lease
from orchestrator.run_storage import RemoteDir
from orchestrator.store import DemoStore, ResultsStore, StoreError
from orchestrator.store.files import printable
from workloads.baselines import RuleBasedPolicy
from workloads.evaluation import figures, run_figures
from workloads.evaluation.benchmark import BASELINES
from workloads.evaluation.episodes import replay_trace
from workloads.evaluation.run_statistics import (
    apply_holm,
    area_under_curve,
    compare_runs_paired,
    contrast,
    curve_band,
    difference_of_means_ci,
    performance_profile,
    probability_of_improvement,
    steps_to_reach,
    summarise_runs,
    value_at,
)
from workloads.learners import registry
from workloads.learners.common import evaluate

PAPER_FINDINGS = [
    ("random < rule-based", "rule_based", "random", "The rule-based agent beats random sensor modes."),
    ("DQN > rule-based", "dqn", "rule_based", "DQN learns to beat the rule-based agent."),
    ("PPO > rule-based", "ppo", "rule_based", "PPO learns to beat the rule-based agent."),
    ("DQNRB vs DQN", "dqnrb", "dqn", "Preloading DQN's replay buffer with GA demonstrations does not help."),
    ("PPOBC > PPO", "ppobc", "ppo", "PPO warm-started from BC on GA demonstrations beats PPO from scratch."),
    ("GA > every learner", "ga", None, "The GA, planning with oracle knowledge, beats every learner."),
]


class Report:
    """Blocks of the report, rendered to Markdown and to self-contained HTML."""

    def __init__(self, run_dir: Path) -> None:
        self.run_dir = run_dir
        self.blocks: list[tuple] = []

    def heading(self, text: str, level: int = 2) -> None:
        self.blocks.append(("heading", level, text))

    def paragraph(self, text: str) -> None:
        self.blocks.append(("paragraph", text))

    def table(self, header: list[str], rows: list[list]) -> None:
        self.blocks.append(("table", header, rows))

    def figure(self, figure, name: str, caption: str) -> None:
        figures.save_figure(figure, self.run_dir / "figures" / name)
        self.blocks.append(("figure", f"figures/{name}.png", caption))

    def markdown(self) -> str:
        out = []
        for block in self.blocks:
            kind = block[0]
            if kind == "heading":
                out.append("#" * block[1] + " " + block[2])
            elif kind == "paragraph":
                out.append(block[1])
            elif kind == "table":
                header, rows = block[1], block[2]
                out.append("| " + " | ".join(header) + " |")
                out.append("|" + "---|" * len(header))
                out += ["| " + " | ".join(_cell(c) for c in row) + " |" for row in rows]
            else:
                out.append(f"![{block[2]}]({block[1]})\n\n*{block[2]}*")
            out.append("")
        return "\n".join(out)

    def html(self) -> str:
        parts = [
            "<!doctype html><html><head><meta charset='utf-8'><title>evodemo report</title><style>"
            "body{font-family:sans-serif;max-width:1100px;margin:2em auto;padding:0 1em}"
            "table{border-collapse:collapse}td,th{border:1px solid #ccc;padding:3px 8px;text-align:right}"
            "img{max-width:100%}figcaption{font-style:italic;margin-bottom:1.5em}</style></head><body>"
        ]
        for block in self.blocks:
            kind = block[0]
            if kind == "heading":
                parts.append(f"<h{block[1]}>{html.escape(block[2])}</h{block[1]}>")
            elif kind == "paragraph":
                parts.append(f"<p>{html.escape(block[1])}</p>")
            elif kind == "table":
                head = "".join(f"<th>{html.escape(h)}</th>" for h in block[1])
                body = "".join(
                    "<tr>" + "".join(f"<td>{html.escape(_cell(c))}</td>" for c in row) + "</tr>" for row in block[2]
                )
                parts.append(f"<table><tr>{head}</tr>{body}</table>")
            else:
                data = base64.b64encode((self.run_dir / block[1]).read_bytes()).decode()
                parts.append(
                    f"<figure><img src='data:image/png;base64,{data}' alt='{html.escape(block[2])}'>"
                    f"<figcaption>{html.escape(block[2])}</figcaption></figure>"
                )
        parts.append("</body></html>")
        return "\n".join(parts)


def _cell(value) -> str:
    if isinstance(value, float):
        return "—" if np.isnan(value) else f"{value:.3g}" if abs(value) < 1e-3 and value else f"{value:.2f}"
    return str(value)


def _returns_by_agent(table) -> dict[str, dict[int, float]]:
    """agent -> {seed: return}, runs averaged (what single-run comparisons pair)."""
    by_agent: dict[str, dict[int, list[float]]] = {}
    for agent, seed, value in zip(
        table["agent"].to_pylist(), table["seed"].to_pylist(), table["return"].to_pylist(), strict=True
    ):
        by_agent.setdefault(agent, {}).setdefault(seed, []).append(value)
    return {agent: {seed: float(np.mean(v)) for seed, v in seeds.items()} for agent, seeds in by_agent.items()}


def _paired(by_agent, a: str, b: str):
    seeds = sorted(set(by_agent[a]) & set(by_agent[b]))
    return [by_agent[a][s] for s in seeds], [by_agent[b][s] for s in seeds]


def _runs_of_agents(table) -> dict[str, dict[int | None, dict[int, float]]]:
    """agent -> run -> {seed: return}; a run benchmarked on fewer seeds than the agent's other
    runs (an interrupted benchmark) is left out, not padded."""
    cells: dict[str, dict[int | None, dict[int, float]]] = {}
    for agent, run, seed, value in zip(
        table["agent"].to_pylist(),
        table["run"].to_pylist(),
        table["seed"].to_pylist(),
        table["return"].to_pylist(),
        strict=True,
    ):
        cells.setdefault(agent, {}).setdefault(run, {})[seed] = value
    return {
        agent: {run: seeds for run, seeds in runs.items() if len(seeds) == max(len(v) for v in runs.values())}
        for agent, runs in cells.items()
    }


def _matrix(runs: dict[int | None, dict[int, float]], seeds: list[int]) -> np.ndarray:
    """runs x seeds, runs in order (None, an agent without training runs, first)."""
    return np.array([[runs[run][seed] for seed in seeds] for run in sorted(runs, key=lambda r: -1 if r is None else r)])


def _seeds_of(runs: dict[int | None, dict[int, float]]) -> set[int]:
    """The seeds every run of an agent was benchmarked on."""
    return set.intersection(*(set(seeds) for seeds in runs.values()))


def score_matrices(table) -> tuple[dict[str, np.ndarray], list[int]]:
    """agent -> runs x seeds matrix over the seeds every agent was benchmarked on (runs in
    order; an agent without training runs has one row), and those seeds."""
    complete = _runs_of_agents(table)
    order = sorted(set.intersection(*(_seeds_of(runs) for runs in complete.values())))
    return {agent: _matrix(runs, order) for agent, runs in complete.items()}, order


REPORT_FILES = ["report.md", "report.html", "summary.json", "figures"]


def build_report(run_dir: str | Path, config: ExperimentConfig) -> Path | str:
    """(Re)build report.md, report.html, summary.json and figures/ of a run directory; its
    report.md (a URI's credentials masked). A run directory on object storage is read there (its
    models pulled into this node's cache, its stores read in place) and the report is pushed back
    to it."""
    remote = RemoteDir.parse(run_dir)
    if remote is None:
        run_dir = output_directory(run_dir)
        if not run_dir.is_dir():
            raise UserError(f"run directory {str(run_dir)!r} does not exist; run evodemo run --config ... first")
        results = run_dir / "benchmark" if (run_dir / "benchmark").is_dir() else None
        with hold_lease(run_dir, command="evodemo report"):
            return _build_report(run_dir, config, run_dir / "demos", results, str(run_dir))
    if not remote.exists():
        raise UserError(
            f"run directory {remote.shown!r} does not exist; run evodemo run --config ... --out there first"
        )
    with hold_lease(remote, command="evodemo report"):
        local = remote.local
        shutil.rmtree(local / "figures", ignore_errors=True)
        local.mkdir(parents=True, exist_ok=True)
        if remote.exists("models"):
            remote.child("models").pull(exact=True)
        results = remote.child("benchmark").text if remote.exists("benchmark") else None
        _build_report(local, config, remote.child("demos").text, results, remote.shown)
        remote.push(REPORT_FILES)
    return remote.child("report.md").shown


def _build_report(run_dir: Path, config: ExperimentConfig, demos, results_location, shown: str) -> Path:
    """The report of a run directory on this node's disk, with its stores at `demos` and
    `results_location` (paths or URIs; None: no benchmark results)."""
    (run_dir / "figures").mkdir(exist_ok=True)
    bench = config.benchmark
    report = Report(run_dir)
    summary: dict = {"config": config.name}
    report.heading(f"evodemo report: {config.name}", 1)
    report.paragraph(
        f"Run directory {shown}. Horizon {config.horizon}; GA population {config.ga.population_size} x "
        f"{config.ga.generations} generations; {config.train.runs} training run(s) per learner. The benchmark "
        f"seeds served as a validation set during development; the final seeds decided nothing."
    )

    _demonstration_section(report, demos, config, summary)
    results = ResultsStore(str(results_location)) if results_location is not None else None
    # Only rows of the agents as they are now: an older model's rows are never mixed in.
    fingerprints = current_fingerprints(config, run_dir / "models")
    short = latest_results(results, SHORT_HORIZON, fingerprints) if results else None
    if short is not None:
        by_agent = _returns_by_agent(short)
        report.heading(f"Short horizon ({bench.short_horizon_steps} steps): the GA against the exact optimum")
        report.figure(
            figures.returns_boxplot_figure(
                {a: np.array(list(v.values())) for a, v in by_agent.items()},
                f"{bench.short_horizon_steps}-step returns on {len(by_agent['random'])} seeds",
            ),
            "fig3_short_horizon",
            "Figure 3 (right): returns over the short-horizon seeds, means marked.",
        )
        if "optimum" in by_agent and "ga" in by_agent:
            ga, optimum = _paired(by_agent, "ga", "optimum")
            gap = np.asarray(optimum) - np.asarray(ga)
            solved = float(np.mean(gap <= 1e-12))
            summary["short_horizon"] = {"mean_gap": float(gap.mean()), "share_solved_exactly": solved}
            averaged = "" if bench.ga_runs == 1 else f" (a seed's return averaged over the GA's {bench.ga_runs} runs)"
            report.paragraph(
                f"GA optimality gap{averaged}: mean {gap.mean():.3f}, the GA finds the optimum on {solved:.0%} of "
                "the seeds."
            )

    table = latest_results(results, BENCHMARK, fingerprints) if results else None
    if table is not None:
        _benchmark_section(report, run_dir, config, table, summary)
    final = latest_results(results, FINAL, fingerprints) if results else None
    if final is not None:
        _final_section(report, config, final, summary)
    _learning_curves_section(report, run_dir, config, summary)

    (run_dir / "report.md").write_text(report.markdown())
    (run_dir / "report.html").write_text(report.html())
    (run_dir / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    return run_dir / "report.md"


def _demonstration_section(report: Report, demos, config: ExperimentConfig, summary: dict) -> None:
    try:
        store = DemoStore(demos)
    except StoreError:
        return
    import pyarrow.compute as pc

    episodes = store.episodes(pc.field("settings_id") == config.demo_settings_id()).sort_by("seed")
    if episodes.num_rows == 0:
        return
    demo = store.summary(config.demo_settings_id())
    summary["demonstrations"] = demo
    report.heading("Demonstrations")
    report.paragraph(
        f"{demo['seeds_tried']} demonstration seeds, {demo['seeds_accepted']} accepted "
        f"({demo['acceptance_rate']:.0%}) at a margin of {config.demos.min_margin:.0%} over the rule-based agent; "
        f"mean returns: GA {demo['mean_ga_return']:.2f}, rule-based {demo['mean_rule_based_return']:.2f}, "
        f"random {demo['mean_random_return']:.2f}."
    )
    first = episodes.slice(0, 1).to_pylist()[0]
    history = np.stack([first["history_max"], first["history_mean"], first["history_min"]], axis=1)
    report.figure(
        figures.ga_fitness_figure(history, f"GA fitness on demonstration seed {first['seed']}"),
        "fig3_ga_fitness",
        "Figure 3 (left): GA fitness over generations (max, mean, min; best marked).",
    )
    report.figure(
        figures.demonstration_study_figure(
            episodes["seed"].to_numpy(),
            {
                "random": episodes["random_return"].to_numpy(),
                "rule_based": episodes["rule_based_return"].to_numpy(),
                "ga": episodes["ga_return"].to_numpy(),
            },
            "returns on the demonstration seeds",
        ),
        "fig4_demonstrations",
        "Figure 4: per-seed returns of random, rule-based and GA on the demonstration seeds, and their boxplots.",
    )


def _claims(names: list[str]) -> list[tuple[str, str, str]]:
    """(claim, a, b) of the paper's findings present among `names`, then every learner beyond
    the paper against the paper learner it extends and against ppobc: the family the report
    corrects with Holm."""
    learners = [n for n in names if n not in BASELINES]
    claims = []
    for claim, a, b, _ in PAPER_FINDINGS:
        pairs = [(a, learner) for learner in learners] if b is None else [(a, b)]
        for first, second in pairs:
            if first in names and second in names:
                claims.append((claim if b is not None else f"GA > {second}", first, second))
    paper = registry.paper_learners()
    for learner in learners:
        if learner in paper:
            continue
        extends = registry.get(learner).extends if learner in registry.names() else None
        for other in dict.fromkeys(o for o in (extends, "ppobc") if o is not None):
            if other in names:
                claims.append((f"{learner} > {other}", learner, other))
    return claims


def _statistics(matrices: dict[str, np.ndarray], config: ExperimentConfig) -> tuple[list[dict], list]:
    """Per-agent summaries over runs and seeds, and the Holm-corrected family of claims."""
    bench = config.benchmark
    rows = [
        {"agent": agent, **summarise_runs(matrices[agent], bench.bootstrap_samples, bench.confidence)}
        for agent in figures.agent_order(matrices)
    ]
    comparisons = [
        compare_runs_paired(
            claim, a, b, matrices[a], matrices[b], samples=bench.bootstrap_samples, confidence=bench.confidence
        )
        for claim, a, b in _claims(list(matrices))
    ]
    return rows, apply_holm(comparisons, bench.confidence) if comparisons else []


def _agents_table(report: Report, rows: list[dict], confidence: float) -> None:
    report.table(
        ["agent", "runs", "seeds", "mean", f"mean {confidence:.0%} CI", "IQM", f"IQM {confidence:.0%} CI", "run means"],
        [
            [
                r["agent"],
                r["n_runs"],
                r["n_seeds"],
                r["mean"],
                f"[{r['mean_ci_low']:.2f}, {r['mean_ci_high']:.2f}]",
                r["iqm"],
                f"[{r['iqm_ci_low']:.2f}, {r['iqm_ci_high']:.2f}]",
                ", ".join(f"{m:.2f}" for m in r["run_means"]) if r["n_runs"] > 1 else "",
            ]
            for r in rows
        ],
    )


def _comparisons_table(report: Report, comparisons: list) -> None:
    report.table(
        ["claim", "runs (a, b)", "seeds", "mean difference", "CI", "p", "Holm p", "verdict"],
        [
            [
                c.claim,
                f"{c.n_runs_a}, {c.n_runs_b}",
                c.n_seeds,
                c.mean_difference,
                f"[{c.ci_low:.2f}, {c.ci_high:.2f}]",
                f"{c.p_value:.2g}",  # p-values in two significant digits: 0.0024, not 0.00
                f"{c.adjusted_p:.2g}",
                c.verdict,
            ]
            for c in comparisons
        ],
    )


def _benchmark_section(report: Report, run_dir: Path, config: ExperimentConfig, table, summary: dict) -> None:
    bench = config.benchmark
    matrices, seeds = score_matrices(table)
    rows, comparisons = _statistics(matrices, config)
    summary["agents"] = rows
    summary["benchmark_seeds_used"] = len(seeds)
    report.heading(f"Benchmark on {len(seeds)} held-out seeds (a validation set during development)")
    report.paragraph(
        "Scores form a runs x seeds matrix per agent. Means and interquartile means pool every run on "
        f"every seed; their {bench.confidence:.0%} intervals come from a bootstrap that resamples whole "
        f"training runs and, independently, seeds (rliable's estimators; the baselines have one run, the GA "
        f"{_ga_runs_text(bench.ga_runs)})."
    )
    _agents_table(report, rows, bench.confidence)
    report.figure(
        run_figures.agents_over_runs_figure(rows, bench.confidence, "agents on the benchmark seeds"),
        "fig5_agents",
        "Figure 5: mean and IQM per agent over runs and seeds with bootstrap CIs; each dot is one run's mean.",
    )
    taus = np.linspace(min(m.min() for m in matrices.values()), max(m.max() for m in matrices.values()), 61)
    profiles = performance_profile(
        {a: matrices[a] for a in figures.agent_order(matrices)}, taus, bench.bootstrap_samples, bench.confidence
    )
    report.figure(
        run_figures.performance_profile_figure(taus, profiles, "performance profiles"),
        "fig_performance_profile",
        "Performance profiles: the share of an agent's (run, seed) returns above each threshold, with bootstrap bands.",
    )

    summary["comparisons"] = [c.__dict__ for c in comparisons]
    summary["probability_of_improvement"] = _improvements(report, matrices, comparisons, bench, "")
    margin = comparisons[0].equivalence_margin if comparisons else 1.0
    report.heading("Paired comparisons over runs and seeds")
    report.paragraph(
        "Each row tests 'a > b': the paired difference of mean returns (averaged over each agent's runs, "
        f"seed by seed), its {bench.confidence:.0%} two-level bootstrap CI (runs of each agent resampled, "
        "seeds resampled jointly), and a two-sided p-value of the same bootstrap. The whole family is "
        f"Holm-corrected. 'holds' and 'reversed' need the CI on one side of 0 and a Holm p below "
        f"{1 - bench.confidence:.2f}; 'no difference' needs an equivalence test (two one-sided tests at "
        f"+/-{margin:g} return) to pass; everything else is 'inconclusive'."
    )
    _comparisons_table(report, comparisons)
    report.heading("The paper's findings next to this run")
    findings = []
    for claim, _, b, paper_text in PAPER_FINDINGS:
        relevant = [c for c in comparisons if (c.claim == claim) or (b is None and c.claim.startswith("GA > "))]
        if not relevant:
            found = "not measured in this run"
        elif claim == "DQNRB vs DQN":
            found = {
                "holds": "DQNRB is better than DQN here",
                "reversed": "DQNRB is worse than DQN here",
                "no difference": "no difference here (as the paper says)",
            }.get(relevant[0].verdict, "inconclusive here")
        elif b is None:
            verdicts = {c.b: c.verdict for c in relevant}
            found = (
                "holds against every learner"
                if set(verdicts.values()) == {"holds"}
                else "; ".join(f"{k}: {v}" for k, v in verdicts.items())
            )
        else:
            found = relevant[0].verdict
        findings.append([claim, paper_text, found])
    summary["findings"] = findings
    report.table(["finding", "the paper", "this run"], findings)
    student = _student_section(report, matrices, config, None)
    if student is not None:
        summary["student"] = student

    seed = int(seeds[0])
    episodes = {}
    for agent in figures.agent_order(matrices):
        actions = _actions_of(table, agent, seed)
        if actions is not None:
            observations, trace = replay_trace(seed, actions, config.plant)
            episodes[agent] = (observations, trace, actions)
    if episodes:
        report.figure(
            figures.agent_episodes_figure(seed, episodes, config.plant),
            "fig6_episodes",
            f"Figure 6: one episode of each agent on benchmark seed {seed} (run 0 of each learner).",
        )


def _final_section(report: Report, config: ExperimentConfig, table, summary: dict) -> None:
    matrices, seeds = score_matrices(table)
    rows, comparisons = _statistics(matrices, config)
    summary["final"] = {"seeds_used": len(seeds), "agents": rows, "comparisons": [c.__dict__ for c in comparisons]}
    report.heading(f"Final test set: {len(seeds)} seeds that decided nothing")
    report.paragraph(
        "These seeds (final_seeds) were used by no choice of this project: only by evodemo benchmark --final "
        "and this table. Headline claims are quoted from here."
    )
    bench = config.benchmark
    _agents_table(report, rows, bench.confidence)
    report.figure(
        run_figures.agents_over_runs_figure(rows, bench.confidence, f"agents on the {len(seeds)} final seeds"),
        "fig5_agents_final",
        "Figure 5 on the final seeds: mean and IQM per agent over runs and seeds with bootstrap CIs; each dot is "
        "one run's mean.",
    )
    _comparisons_table(report, comparisons)
    summary["final"]["probability_of_improvement"] = _improvements(report, matrices, comparisons, bench, "_final")
    validation = {row["agent"]: row["mean"] for row in summary.get("agents", [])}
    student = _student_section(report, matrices, config, validation)
    if student is not None:
        summary["final"]["student"] = student


def _improvements(report: Report, matrices, comparisons: list, bench: BenchmarkSettings, suffix: str) -> list[dict]:
    """The probability of improvement of each claim's pair, and its figure (fig_probability_of_improvement
    + suffix); the rows, for summary.json."""
    improvements = []
    for c in comparisons:
        point, low, high = probability_of_improvement(
            matrices[c.a], matrices[c.b], bench.bootstrap_samples, bench.confidence
        )
        improvements.append({"a": c.a, "b": c.b, "probability": point, "ci_low": low, "ci_high": high})
    if improvements:
        seeds = "final seeds" if suffix else "benchmark seeds"
        report.figure(
            run_figures.probability_of_improvement_figure(improvements, f"probability of improvement, {seeds}"),
            f"fig_probability_of_improvement{suffix}",
            f"Probability of improvement P(a > b) for each claim's pair on the {seeds}, over runs and seeds, with "
            "bootstrap CIs.",
        )
    return improvements


def _ga_runs_text(runs: int) -> str:
    return "one run" if runs == 1 else f"{runs} runs, GA seeds ga_seed + 0..{runs - 1}"


def _student_section(
    report: Report, matrices: dict[str, np.ndarray], config: ExperimentConfig, chosen_on: dict | None
) -> dict | None:
    """The best learner's gap to the GA over runs and seeds, beside the GA's own spread over
    its seeds; the best learner is the one with the highest mean in `chosen_on` (the
    validation set's means) when given, else on these seeds."""
    learners = [a for a in figures.agent_order(matrices) if a not in BASELINES]
    if "ga" not in matrices or not learners:
        return None
    bench = config.benchmark
    ranked = [a for a in learners if chosen_on and a in chosen_on]
    best = max(ranked, key=lambda a: chosen_on[a]) if ranked else max(learners, key=lambda a: float(matrices[a].mean()))
    where = "chosen on the benchmark seeds" if ranked else "chosen on these seeds, so the gap is an optimistic estimate"
    gap = compare_runs_paired(
        f"GA > {best}",
        "ga",
        best,
        matrices["ga"],
        matrices[best],
        samples=bench.bootstrap_samples,
        confidence=bench.confidence,
    )
    ga = matrices["ga"]
    run_means = ga.mean(axis=1)
    student = {
        "best_learner": best,
        "chosen_on": "benchmark" if ranked else "these seeds",
        "gap": gap.__dict__,
        "ga_runs": int(ga.shape[0]),
        "ga_run_means": [float(m) for m in run_means],
    }
    rows = [
        [f"best learner: {best} ({where})", matrices[best].shape[0], float(matrices[best].mean()), ""],
        ["GA", ga.shape[0], float(ga.mean()), ""],
        [f"gap GA - {best}", "", gap.mean_difference, f"[{gap.ci_low:.2f}, {gap.ci_high:.2f}], p {gap.p_value:.3g}"],
    ]
    if ga.shape[0] > 1:
        student |= {
            "ga_run_mean_sd": float(run_means.std(ddof=1)),
            "ga_per_seed_range": float((ga.max(axis=0) - ga.min(axis=0)).mean()),
            "ga_best_of_runs_mean": float(ga.max(axis=0).mean()),
        }
        rows += [
            [
                "GA run means (min to max, sd)",
                ga.shape[0],
                float(run_means.mean()),
                f"{run_means.min():.2f} to {run_means.max():.2f}, sd {student['ga_run_mean_sd']:.2f}",
            ],
            [
                "GA spread on a seed: best minus worst run, mean over seeds",
                ga.shape[0],
                student["ga_per_seed_range"],
                "",
            ],
            ["GA, best of its runs on each seed", ga.shape[0], student["ga_best_of_runs_mean"], ""],
        ]
    report.heading("Where the student stands", 3)
    luck = (
        f"The GA ran {ga.shape[0]} times per seed (GA seeds {bench.ga_seed}..{bench.ga_seed + ga.shape[0] - 1}); "
        "the interval of the gap resamples those runs as it resamples a learner's training runs, so the GA's "
        "luck is in it. How far one GA run's mean moves with its seed (the sd of its run means) and how much a "
        "seed's return varies between GA runs are beside it."
        if ga.shape[0] > 1
        else "The GA ran once per seed (benchmark.ga_runs: 1), so this interval leaves out the GA's own luck; "
        "set ga_runs to see it."
    )
    report.paragraph(
        f"The GA plans with oracle knowledge of each scenario; the best policy of the observation lies between "
        f"the best learner and it. {luck}"
    )
    report.table(["", "runs", "mean", f"{bench.confidence:.0%} CI / spread"], rows)
    return student


def _actions_of(table, agent: str, seed: int):
    """The actions of the agent's first run (or its only one) on `seed`."""
    for a, run, s, actions in zip(
        table["agent"].to_pylist(),
        table["run"].to_pylist(),
        table["seed"].to_pylist(),
        table["actions"].to_pylist(),
        strict=True,
    ):
        if a == agent and s == seed and run in (None, 0):
            return np.asarray(actions, dtype=np.int64)
    return None


def _run_dirs(models_dir: Path) -> dict[str, list[Path]]:
    """learner -> its run directories that hold a learning curve (the layout before runs too)."""
    found: dict[str, list[Path]] = {}
    for curve_path in sorted(models_dir.glob("*/learning_curve.parquet")) + sorted(
        models_dir.glob("*/run-*/learning_curve.parquet"), key=lambda p: (p.parent.parent.name, _run_number(p.parent))
    ):
        learner = curve_path.parent.name if curve_path.parent.parent == models_dir else curve_path.parent.parent.name
        found.setdefault(learner, []).append(curve_path.parent)
    return found


def _run_number(run_dir: Path) -> int:
    suffix = run_dir.name.removeprefix("run-")
    return int(suffix) if suffix.isdigit() else 0


def _learning_curves_section(report: Report, run_dir: Path, config: ExperimentConfig, summary: dict) -> None:
    runs_of = _run_dirs(run_dir / "models")
    if not runs_of:
        return
    bench = config.benchmark
    # The paper's convergence claim: how soon a learner's eval return first reaches the
    # rule-based agent's on the same eval seeds, and the area under its curve.
    threshold = float(np.mean(evaluate(RuleBasedPolicy(), config.eval_seeds, config.plant)))
    bands, rows, per_run, timed = {}, [], {}, {}
    for learner in figures.agent_order(runs_of):
        curves, kept, walls, areas, reached = [], [], [], [], []
        for directory in runs_of[learner]:
            table = pq.read_table(directory / "learning_curve.parquet")
            if table.num_rows == 0:
                continue
            steps, values = table["timesteps"].to_numpy(), table["eval_mean"].to_numpy()
            curves.append((steps, values))
            if "wall_s" in table.column_names:
                timed.setdefault(learner, []).append((table["wall_s"].to_numpy(), values))
            areas.append(area_under_curve(steps, values) if len(steps) > 1 else float(values[0]))
            reached.append(steps_to_reach(steps, values, threshold))
            if (directory / "metrics.json").is_file():
                m = json.loads((directory / "metrics.json").read_text())
                kept.append(m.get("kept_eval_return", float("nan")))
                walls.append(m.get("wall_s", float("nan")))
        if not curves:
            continue
        bands[learner] = curve_band(curves, bench.confidence)
        per_run[learner] = {"auc": areas, "steps_to_rule_based": reached}
        hit = [r for r in reached if r is not None]
        rows.append(
            [
                learner,
                len(curves),
                float(np.mean(kept)) if kept else float("nan"),
                float(np.mean(areas)),
                f"{len(hit)}/{len(reached)}" + (f", median {np.median(hit):.0f}" if hit else ""),
                float(np.mean(walls)) if walls else float("nan"),
            ]
        )
    summary["training"] = {"rule_based_eval_return": threshold, "runs": per_run}
    report.heading("Training")
    report.paragraph(
        f"Per learner over its runs: the kept model's eval return, the area under the learning curve (mean eval "
        f"return over the run), and how many runs reached the rule-based agent's eval return ({threshold:.2f}) "
        "and after how many steps."
    )
    report.table(["learner", "runs", "kept eval return", "curve area", "reached rule-based", "wall s"], rows)
    if "ppobc" in per_run and "ppo" in per_run:
        claims = []
        for measure, label in (("auc", "curve area"), ("steps_to_rule_based", "steps to the rule-based return")):
            a, b = per_run["ppobc"][measure], per_run["ppo"][measure]
            if all(v is not None for v in (*a, *b)):
                point, low, high = difference_of_means_ci(a, b, bench.bootstrap_samples, bench.confidence)
                claims.append([f"PPOBC - PPO, {label}", len(a), len(b), point, f"[{low:.2f}, {high:.2f}]"])
            else:
                never = sum(v is None for v in b)
                claims.append(
                    [f"PPOBC - PPO, {label}", len(a), len(b), float("nan"), f"{never} PPO run(s) never reached it"]
                )
        summary["training"]["ppobc_vs_ppo"] = claims
        report.paragraph("Does PPOBC converge faster than PPO (the paper's claim)? Differences over runs:")
        report.table(["measure", "ppobc runs", "ppo runs", "difference", f"{bench.confidence:.0%} CI"], claims)
    report.figure(
        run_figures.learning_curve_bands_figure(bands, "learning curves over runs"),
        "fig_learning_curves",
        "Learning curves: eval return during training, the mean over runs with a CI band, against simulated steps.",
    )
    if timed:
        _equal_wall_clock(report, timed, bench, summary)


def _equal_wall_clock(report: Report, timed: dict[str, list], bench: BenchmarkSettings, summary: dict) -> None:
    """Learning curves against wall-clock seconds, and each learner beyond the paper against
    ppobc at the same training time: the shorter of the two learners' median training times."""
    bands = {}
    for learner, curves in timed.items():
        try:
            bands[learner] = curve_band(curves, bench.confidence)
        except ValueError:  # runs whose training times do not overlap (one far slower): no band
            continue
    if bands:
        report.figure(
            run_figures.learning_curve_bands_figure(
                bands, "learning curves over runs", "wall-clock seconds of training"
            ),
            "fig_learning_curves_seconds",
            "Learning curves against the wall-clock seconds of training (the same evaluations as above; seconds "
            "depend on the machine and on what ran beside each run).",
        )
    paper = registry.paper_learners()
    rows = []
    for learner in timed:
        if learner in paper or "ppobc" not in timed:
            continue
        at = min(float(np.median([wall[-1] for wall, _ in timed[name]])) for name in (learner, "ppobc"))
        values = {name: [value_at(wall, curve, at) for wall, curve in timed[name]] for name in (learner, "ppobc")}
        x, y = values[learner], values["ppobc"]
        if any(v is None for v in (*x, *y)):
            late = sum(v is None for v in (*x, *y))
            rows.append(
                [
                    f"{learner} - ppobc",
                    at,
                    float("nan"),
                    float("nan"),
                    float("nan"),
                    f"{late} run(s) had no evaluation yet",
                ]
            )
            continue
        point, low, high = difference_of_means_ci(x, y, bench.bootstrap_samples, bench.confidence)
        rows.append([f"{learner} - ppobc", at, float(np.mean(x)), float(np.mean(y)), point, f"[{low:.2f}, {high:.2f}]"])
    if rows:
        summary.setdefault("training", {})["equal_wall_clock"] = rows
        report.paragraph(
            "At equal wall-clock seconds: each learner beyond the paper against PPOBC at the shorter of the two "
            "median training times, each run's eval return at its last evaluation by then; differences over runs. "
            "Seconds are this machine's, with whatever trained beside each run; a learner that starts from BC "
            "(ppobc, bcpi, ppobc_kl) does not count the BC run it starts from."
        )
        report.table(["pair", "at seconds", "learner", "ppobc", "difference", f"{bench.confidence:.0%} CI"], rows)


def compare_runs(
    run_a: str | Path,
    run_b: str | Path,
    agents: list[str] | None = None,
    *,
    contrasts: list[tuple[str, str]] | None = None,
    final: bool = False,
) -> dict:
    """Agents of two run directories paired over their common seeds, over their training runs.

    An entry of `agents` is an agent of both runs, or "x:y" for agent x of run A against agent
    y of run B (e.g. ppobc:bcpi); by default every agent both runs have. Each row tests "b > a"
    with compare_runs_paired (both agents' runs redrawn, the seeds paired) and gives the
    probability that b scores above a on a seed, with its interval. A contrast (x, y)
    adds three rows: x - y in run A, x - y in run B, and how much B changes it, (x - y)_B -
    (x - y)_A, the part of a difference that the condition B differs by explains. Every row of
    one call is a family for Holm. `final` compares the final test set. Returns {"study",
    "agents": [...], "contrasts": [...], "summaries": {"a": {...}, "b": {...}}} (an agents row
    names its entry as "agent" and its two sides as "agent_a" and "agent_b"; summaries:
    summarise_runs of each agent compared, for the figure)."""
    study = FINAL if final else BENCHMARK
    runs_by = []
    for run in (run_a, run_b):
        remote = RemoteDir.parse(run)
        if remote is not None:
            results = remote.child("benchmark").text if remote.exists("benchmark") else None
        else:
            results = Path(run) / "benchmark" if (Path(run) / "benchmark").is_dir() else None
        table = latest_results(ResultsStore(str(results)), study) if results is not None else None
        if table is None:
            command = "evodemo benchmark --final" if final else "evodemo run or evodemo benchmark"
            raise UserError(f"{printable(run)}: no {study} results; run {command} there first")
        runs_by.append(_runs_of_agents(table))
    by_a, by_b = runs_by
    common = [a for a in figures.agent_order(by_a) if a in by_b]
    pairs = [tuple(entry.split(":", 1)) if ":" in entry else (entry, entry) for entry in (agents or common)]
    wanted = [
        (agent, run, present)
        for in_a, in_b in pairs
        for agent, run, present in ((in_a, run_a, by_a), (in_b, run_b, by_b))
    ]
    wanted += [
        (agent, run, present)
        for pair in contrasts or []
        for agent in pair
        for run, present in ((run_a, by_a), (run_b, by_b))
    ]
    for agent, run, present in wanted:
        if agent not in present:
            raise UserError(
                f"agent {agent!r} is not benchmarked in {run}; it has: {', '.join(figures.agent_order(present))}"
            )
    bench = config_for_statistics(run_a)

    def compared(claim: str, terms: list[tuple[float, str, dict]]):
        """The contrast over the seeds every run of every term has, and its matrices."""
        seeds = sorted(set.intersection(*(_seeds_of(runs) for _, _, runs in terms)))
        if not seeds:
            raise UserError(f"{claim}: the two runs share no {study} seed")
        matrices = [(weight, name, _matrix(runs, seeds)) for weight, name, runs in terms]
        return contrast(claim, matrices, samples=bench.bootstrap_samples, confidence=bench.confidence), matrices

    rows, found = [], []
    for in_a, in_b in pairs:
        name = in_a if in_a == in_b else f"{in_a}:{in_b}"
        c, matrices = compared(f"{name}: b > a", [(1.0, "b", by_b[in_b]), (-1.0, "a", by_a[in_a])])
        (_, _, b_matrix), (_, _, a_matrix) = matrices
        improvement, improvement_low, improvement_high = probability_of_improvement(
            b_matrix, a_matrix, bench.bootstrap_samples, bench.confidence
        )
        rows.append(
            {
                "agent": name,
                "agent_a": in_a,
                "agent_b": in_b,
                "mean_a": float(a_matrix.mean()),
                "mean_b": float(b_matrix.mean()),
                "runs_a": int(a_matrix.shape[0]),
                "runs_b": int(b_matrix.shape[0]),
                "n": c.n_seeds,
                "probability_b_above_a": improvement,
                "probability_ci_low": improvement_low,
                "probability_ci_high": improvement_high,
            }
        )
        found.append(c)
    for x, y in contrasts or []:
        for label, present in (("a", by_a), ("b", by_b)):
            c, _ = compared(
                f"{x} - {y} in {label}",
                [(1.0, f"{x} ({label})", present[x]), (-1.0, f"{y} ({label})", present[y])],
            )
            rows.append({"contrast": f"{x} - {y}", "in": label, "n": c.n_seeds})
            found.append(c)
        terms = [
            (1.0, f"{x} (b)", by_b[x]),
            (-1.0, f"{y} (b)", by_b[y]),
            (-1.0, f"{x} (a)", by_a[x]),
            (1.0, f"{y} (a)", by_a[y]),
        ]
        c, _ = compared(f"({x} - {y}) in b minus in a", terms)
        rows.append({"contrast": f"{x} - {y}", "in": "b - a", "n": c.n_seeds})
        found.append(c)
    adjusted = apply_holm(found, bench.confidence) if found else []
    stats = (
        "estimate",
        "ci_low",
        "ci_high",
        "p_value",
        "adjusted_p",
        "equivalence_p",
        "adjusted_equivalence_p",
        "verdict",
    )
    for row, c in zip(rows, adjusted, strict=True):
        row |= {("mean_difference" if k == "estimate" else k): getattr(c, k) for k in stats}
    summaries = {}
    for label, present in (("a", by_a), ("b", by_b)):
        names = dict.fromkeys(
            [*(p[0 if label == "a" else 1] for p in pairs), *(n for pair in contrasts or [] for n in pair)]
        )
        summaries[label] = {
            name: summarise_runs(
                _matrix(present[name], sorted(_seeds_of(present[name]))), bench.bootstrap_samples, bench.confidence
            )
            for name in names
        }
    return {
        "study": study,
        "agents": [r for r in rows if "agent" in r],
        "contrasts": [r for r in rows if "contrast" in r],
        "summaries": summaries,
    }


def config_for_statistics(run_dir: str | Path):
    """The benchmark settings of a run directory (defaults when it has no config.yaml)."""
    remote = RemoteDir.parse(run_dir)
    if remote is not None:
        path = remote.fetch("config.yaml")
        return load_config(path).benchmark if path is not None else BenchmarkSettings()
    path = Path(run_dir) / "config.yaml"
    return load_config(path).benchmark if path.is_file() else BenchmarkSettings()
