"""The study's report, rebuilt from the stores of a run directory without recomputing anything:
figures (PNG and SVG), report.md, a self-contained report.html and summary.json."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq

from orchestrator.benchmark_runs import (
    BENCHMARK,
    FINAL,
    SHORT_HORIZON,
    latest_results,
    training_reference,
)
from orchestrator.comparison import score_matrices
from orchestrator.config import BenchmarkSettings, ExperimentConfig
from orchestrator.errors import UserError
from orchestrator.report_blocks import Report
from orchestrator.results_export import Judgement, demonstration_episodes, judge_folder
from orchestrator.run_dir import RunDir
from orchestrator.run_lease import hold_lease
from orchestrator.store import ResultsStore
from workloads.artifacts import read_json
from workloads.baselines import RuleBasedPolicy
from workloads.evaluation import figures, run_figures
from workloads.evaluation.benchmark import BASELINES
from workloads.evaluation.episodes import replay_trace
from workloads.evaluation.run_statistics import (
    apply_holm,
    area_under_curve,
    compare_runs_paired,
    curve_band,
    difference_of_means_ci,
    performance_profile,
    probability_of_improvement,
    steps_to_reach,
    summarise_runs,
    value_at,
)
from workloads.folder_files import check_plain, write_text_whole
from workloads.learners import registry
from workloads.learners.shared.keep_best import evaluate
from workloads.run_layout import (
    FIGURES_DIR,
    LEARNING_CURVE_FILE,
    METRICS_FILE,
    MODELS_DIR,
    REPORT_FILES,
    REPORT_HTML,
    REPORT_MARKDOWN,
    SUMMARY_FILE,
    run_folders,
)

# The paper's learners its findings are about, named through the registry; PPOBC, the paper's
# best, is also what every learner beyond the paper is held against.
DQN, DQNRB, PPO, PPOBC = registry.named.dqn, registry.named.dqnrb, registry.named.ppo, registry.named.ppobc

PAPER_FINDINGS = [
    ("random < rule-based", "rule_based", "random", "The rule-based agent beats random sensor modes."),
    ("DQN > rule-based", DQN, "rule_based", "DQN learns to beat the rule-based agent."),
    ("PPO > rule-based", PPO, "rule_based", "PPO learns to beat the rule-based agent."),
    ("DQNRB vs DQN", DQNRB, DQN, "Preloading DQN's replay buffer with GA demonstrations does not help."),
    ("PPOBC > PPO", PPOBC, PPO, "PPO warm-started from BC on GA demonstrations beats PPO from scratch."),
    ("GA > every learner", "ga", None, "The GA, planning with oracle knowledge, beats every learner."),
]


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


def build_report(
    run_dir: str | Path, config: ExperimentConfig, *, draw_figures: bool = True, force: bool = False
) -> Path | str:
    """(Re)build report.md, report.html, summary.json and figures/ of a run directory or of a
    results folder (orchestrator.results_export: read alike, without weights); its report.md
    (a URI's credentials masked). A run directory on object storage is read there (its models
    pulled into this node's cache, its stores read in place) and the report is pushed back to it.
    draw_figures=False: a report without its figures, for its numbers (drawing them is most of the
    time). `force`: a folder judge_folder doubts is read as it assumes, each assumption said on
    stderr."""
    place = RunDir.at(run_dir, "run directory")
    if not place.exists():
        raise UserError(f"run directory {place.shown!r} does not exist; run evodemo run --config ... --out there first")
    # Before anything is written: a damaged record is said now, not after the figures are drawn.
    judged = judge_folder(place, config, force=force)
    judged.say_assumptions()
    with hold_lease(place, command="evodemo report"):
        place.drop_cached(FIGURES_DIR)  # a figure of an earlier report must not be pushed again
        place.here.mkdir(parents=True, exist_ok=True)
        if place.exists(MODELS_DIR):
            place.models.pull(exact=True)
        _build_report(place, config, judged, draw_figures)
        place.push(REPORT_FILES)
    return place.located(REPORT_MARKDOWN)


def runs_per_learner(config: ExperimentConfig) -> str:
    """The training runs of each learner the study plans (config.run_plan()), learners of the same
    count together, most runs first: '5 (mylearner), 3 (bc, ppobc)'."""
    by_count: dict[int, list[str]] = {}
    for learner, runs in config.run_plan().items():
        by_count.setdefault(runs, []).append(learner)
    return ", ".join(f"{runs} ({', '.join(names)})" for runs, names in sorted(by_count.items(), reverse=True))


def _build_report(place: RunDir, config: ExperimentConfig, judged: Judgement, draw_figures: bool = True) -> Path:
    """The report of a run directory (or results folder), built in this node's copy of it, its
    models there already, of what judge_folder found it holds (`judged`)."""
    run_dir = place.here
    check_plain(run_dir / FIGURES_DIR, run_dir)  # a figures/ link would send the figures elsewhere
    (run_dir / FIGURES_DIR).mkdir(exist_ok=True)
    report = Report(run_dir, draw_figures)
    summary: dict = {"config": config.name}
    report.heading(f"evodemo report: {config.name}", 1)
    report.paragraph(
        f"Run directory {place.shown}. Horizon {config.horizon}; GA population {config.ga.population_size} x "
        f"{config.ga.generations} generations; training runs per learner: {runs_per_learner(config)}. The benchmark "
        f"seeds served as a validation set during development; the final seeds decided nothing."
    )

    _demonstration_section(report, place, config, summary)
    results_location = place.results_location()
    results = ResultsStore(str(results_location)) if results_location is not None else None
    # Only rows of the agents as they are now: an older model's rows are never mixed in.
    fingerprints = judged.fingerprints
    short = latest_results(results, SHORT_HORIZON, fingerprints) if results else None
    if short is not None:
        _short_horizon_section(report, config, short, summary)
    table = latest_results(results, BENCHMARK, fingerprints) if results else None
    if table is not None:
        _benchmark_section(report, run_dir, config, table, summary)
    final = latest_results(results, FINAL, fingerprints) if results else None
    if final is not None:
        _final_section(report, config, final, summary)
    _learning_curves_section(report, run_dir, config, summary, results, judged.models.left_out)

    # Each whole under a temporary name and renamed: a link in a report's place is replaced.
    write_text_whole(run_dir / REPORT_MARKDOWN, report.markdown(), run_dir)
    write_text_whole(run_dir / REPORT_HTML, report.html(), run_dir)
    write_text_whole(run_dir / SUMMARY_FILE, json.dumps(summary, indent=2) + "\n", run_dir)
    return run_dir / REPORT_MARKDOWN


def _short_horizon_section(report: Report, config: ExperimentConfig, short, summary: dict) -> None:
    """Figure 3 (right), and the GA's gap to the exact optimum."""
    bench = config.benchmark
    by_agent = _returns_by_agent(short)
    report.heading(f"Short horizon ({bench.short_horizon_steps} steps): the GA against the exact optimum")
    report.figure(
        lambda: figures.returns_boxplot_figure(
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


def _demonstration_section(report: Report, place: RunDir, config: ExperimentConfig, summary: dict) -> None:
    found = demonstration_episodes(place, config.demo_settings_id())
    if found is None:
        return
    demo, episodes = found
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
        lambda: figures.ga_fitness_figure(history, f"GA fitness on demonstration seed {first['seed']}"),
        "fig3_ga_fitness",
        "Figure 3 (left): GA fitness over generations (max, mean, min; best marked).",
    )
    report.figure(
        lambda: figures.demonstration_study_figure(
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
        for other in dict.fromkeys(o for o in (extends, PPOBC) if o is not None):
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
        lambda: run_figures.agents_over_runs_figure(rows, bench.confidence, "agents on the benchmark seeds"),
        "fig5_agents",
        "Figure 5: mean and IQM per agent over runs and seeds with bootstrap CIs; each dot is one run's mean.",
    )

    def profiles_figure():
        taus = np.linspace(min(m.min() for m in matrices.values()), max(m.max() for m in matrices.values()), 61)
        profiles = performance_profile(
            {a: matrices[a] for a in figures.agent_order(matrices)}, taus, bench.bootstrap_samples, bench.confidence
        )
        return run_figures.performance_profile_figure(taus, profiles, "performance profiles")

    report.figure(
        profiles_figure,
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
    findings = _findings(comparisons)
    summary["findings"] = findings
    report.table(["finding", "the paper", "this run"], findings)
    student = _student_section(report, matrices, config, None)
    if student is not None:
        summary["student"] = student
    _episodes_figure(report, table, matrices, int(seeds[0]), config)


def _findings(comparisons: list) -> list[list[str]]:
    """[finding, what the paper says, what this run says] of each of the paper's findings."""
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
    return findings


def _episodes_figure(report: Report, table, matrices: dict, seed: int, config: ExperimentConfig) -> None:
    """Figure 6: the stored actions of each agent's first run on `seed`, replayed for their trace."""

    def draw():
        episodes = {}
        for agent in figures.agent_order(matrices):
            actions = _actions_of(table, agent, seed)
            if actions is not None:
                episodes[agent] = (*replay_trace(seed, actions, config.plant), actions)
        return figures.agent_episodes_figure(seed, episodes, config.plant) if episodes else None

    report.figure(
        draw, "fig6_episodes", f"Figure 6: one episode of each agent on benchmark seed {seed} (run 0 of each learner)."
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
        lambda: run_figures.agents_over_runs_figure(rows, bench.confidence, f"agents on the {len(seeds)} final seeds"),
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
            lambda: run_figures.probability_of_improvement_figure(improvements, f"probability of improvement, {seeds}"),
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


def _curve_runs(models_dir: Path, left_out: tuple[str, ...] = ()) -> dict[str, list[Path]]:
    """learner folder -> its runs that hold a learning curve (the layout before runs too), but
    the run folders `left_out` (a second claim of a run, read with --force)."""
    found: dict[str, list[Path]] = {}
    for folder in run_folders(models_dir):
        if (folder.path / LEARNING_CURVE_FILE).is_file() and folder.path.relative_to(
            models_dir
        ).as_posix() not in left_out:
            found.setdefault(folder.learner_dir, []).append(folder.path)
    return found


def rule_based_eval_return(results: ResultsStore | None, config: ExperimentConfig) -> float:
    """The rule-based agent's mean return on the eval seeds, which the learning curves are
    measured against: as the benchmark recorded it, or, for a run directory whose benchmark
    did not (written before it did so, or never benchmarked), played here once."""
    recorded = training_reference(results, config)
    if recorded is not None:
        return recorded
    return float(np.mean(evaluate(RuleBasedPolicy(), config.eval_seeds, config.plant)))


def _learning_curves_section(
    report: Report,
    run_dir: Path,
    config: ExperimentConfig,
    summary: dict,
    results: ResultsStore | None,
    left_out: tuple[str, ...] = (),
) -> None:
    runs_of = _curve_runs(run_dir / MODELS_DIR, left_out)
    if not runs_of:
        return
    bench = config.benchmark
    # The paper's convergence claim: how soon a learner's eval return first reaches the
    # rule-based agent's on the same eval seeds, and the area under its curve.
    threshold = rule_based_eval_return(results, config)
    bands, rows, per_run, timed, numerics = {}, [], {}, {}, {}
    for learner in figures.agent_order(runs_of):
        curves = _learner_curves(runs_of[learner], threshold)
        if not curves["curves"]:
            continue
        numerics[learner] = {setting: curves["numerics"].count(setting) for setting in sorted(set(curves["numerics"]))}
        if curves["timed"]:
            timed[learner] = curves["timed"]
        bands[learner] = curve_band(curves["curves"], bench.confidence)
        per_run[learner] = {"auc": curves["areas"], "steps_to_rule_based": curves["reached"]}
        rows.append(_training_row(learner, curves))
    summary["training"] = {"rule_based_eval_return": threshold, "runs": per_run}
    report.heading("Training")
    report.paragraph(
        f"Per learner over its runs: the kept model's eval return, the area under the learning curve (mean eval "
        f"return over the run), and how many runs reached the rule-based agent's eval return ({threshold:.2f}) "
        "and after how many steps."
    )
    report.table(["learner", "runs", "kept eval return", "curve area", "reached rule-based", "wall s"], rows)
    _numerics_note(report, numerics, summary)
    if PPOBC in per_run and PPO in per_run:
        _ppobc_converges_faster(report, per_run, bench, summary)
    report.figure(
        lambda: run_figures.learning_curve_bands_figure(bands, "learning curves over runs"),
        "fig_learning_curves",
        "Learning curves: eval return during training, the mean over runs with a CI band, against simulated steps.",
    )
    if timed:
        _equal_wall_clock(report, timed, bench, summary)


def _learner_curves(directories: list[Path], threshold: float) -> dict[str, list]:
    """The learning curves of a learner's runs, (wall seconds, values) of those that timed
    them, each run's curve area and steps to `threshold`, and its metrics' kept eval return
    and wall time, and the numerics it trained under (of the runs that finished)."""
    found = {"curves": [], "timed": [], "areas": [], "reached": [], "kept": [], "walls": [], "numerics": []}
    for directory in directories:
        table = pq.read_table(directory / LEARNING_CURVE_FILE)
        if table.num_rows == 0:
            continue
        steps, values = table["timesteps"].to_numpy(), table["eval_mean"].to_numpy()
        found["curves"].append((steps, values))
        if "wall_s" in table.column_names:
            found["timed"].append((table["wall_s"].to_numpy(), values))
        found["areas"].append(area_under_curve(steps, values) if len(steps) > 1 else float(values[0]))
        found["reached"].append(steps_to_reach(steps, values, threshold))
        metrics = read_json(directory / METRICS_FILE)
        if metrics is not None:
            found["kept"].append(metrics.get("kept_eval_return", float("nan")))
            found["walls"].append(metrics.get("wall_s", float("nan")))
            found["numerics"].append((metrics.get("numerics") or {}).get("setting", "native"))
    return found


def _numerics_note(report: Report, numerics: dict[str, dict[str, int]], summary: dict) -> None:
    """Under which numerics the learners' runs trained, said only when not all were native."""
    if all(set(counts) <= {"native"} for counts in numerics.values()):
        return
    summary["training"]["numerics"] = numerics
    said = "; ".join(
        f"{learner}: " + ", ".join(f"{n} {setting}" for setting, n in counts.items())
        for learner, counts in numerics.items()
    )
    report.paragraph(
        f"Numerics the runs trained under (train.numerics): {said}. A native run repeats bit for bit only on the "
        "machine that trained it; a portable one pins what the libraries choose by CPU, so that it repeats on other "
        "x86-64 machines with AVX2 (what is measured of that: docs/reproducibility.md)."
    )


def _training_row(learner: str, curves: dict[str, list]) -> list:
    kept, walls, reached = curves["kept"], curves["walls"], curves["reached"]
    hit = [r for r in reached if r is not None]
    return [
        learner,
        len(curves["curves"]),
        float(np.mean(kept)) if kept else float("nan"),
        float(np.mean(curves["areas"])),
        f"{len(hit)}/{len(reached)}" + (f", median {np.median(hit):.0f}" if hit else ""),
        float(np.mean(walls)) if walls else float("nan"),
    ]


TRAINING_ROWS = {
    "ppobc_vs_ppo": ("measure", "runs_ppobc", "runs_ppo", "difference", "interval"),
    "equal_wall_clock": ("pair", "at_seconds", "learner_mean", "ppobc_mean", "difference", "interval"),
}
"""The fields, in order, of the rows summary.json's `training` holds under each key (written
below as lists, the report's table rows; read by name with `training_rows`)."""


def training_rows(summary: dict, key: str) -> list[dict]:
    """summary.json's `training.<key>` rows as {field: value} (none when the study has none)."""
    fields = TRAINING_ROWS[key]
    return [dict(zip(fields, row, strict=True)) for row in summary.get("training", {}).get(key, [])]


def _ppobc_converges_faster(report: Report, per_run: dict, bench: BenchmarkSettings, summary: dict) -> None:
    claims = []
    for measure, label in (("auc", "curve area"), ("steps_to_rule_based", "steps to the rule-based return")):
        a, b = per_run[PPOBC][measure], per_run[PPO][measure]
        if all(v is not None for v in (*a, *b)):
            point, low, high = difference_of_means_ci(a, b, bench.bootstrap_samples, bench.confidence)
            shown = ",.0f" if measure == "steps_to_rule_based" else ".2f"
            claims.append([f"PPOBC - PPO, {label}", len(a), len(b), point, f"[{low:{shown}}, {high:{shown}}]"])
        else:
            never = sum(v is None for v in b)
            claims.append(
                [f"PPOBC - PPO, {label}", len(a), len(b), float("nan"), f"{never} PPO run(s) never reached it"]
            )
    summary["training"]["ppobc_vs_ppo"] = claims
    report.paragraph("Does PPOBC converge faster than PPO (the paper's claim)? Differences over runs:")
    report.table(["measure", "ppobc runs", "ppo runs", "difference", f"{bench.confidence:.0%} CI"], claims)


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
            lambda: run_figures.learning_curve_bands_figure(
                bands, "learning curves over runs", "wall-clock seconds of training"
            ),
            "fig_learning_curves_seconds",
            "Learning curves against the wall-clock seconds of training (the same evaluations as above; seconds "
            "depend on the machine and on what ran beside each run).",
        )
    paper = registry.paper_learners()
    rows = []
    for learner in timed:
        if learner in paper or PPOBC not in timed:
            continue
        at = min(float(np.median([wall[-1] for wall, _ in timed[name]])) for name in (learner, PPOBC))
        values = {name: [value_at(wall, curve, at) for wall, curve in timed[name]] for name in (learner, PPOBC)}
        x, y = values[learner], values[PPOBC]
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
        report.table(["pair", "at seconds", "learner", PPOBC, "difference", f"{bench.confidence:.0%} CI"], rows)
