"""Benchmark results as runs x seeds score matrices, and two run directories compared agent by
agent over their training runs (`evodemo compare`). The report shapes its statistics with the
same matrices."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from orchestrator.benchmark_runs import BENCHMARK, FINAL, latest_results
from orchestrator.config import BenchmarkSettings
from orchestrator.errors import UserError
from orchestrator.results_export import demonstration_fingerprints, judge_folder
from orchestrator.run_dir import RunDir
from orchestrator.seeds import format_seeds
from orchestrator.store import ResultsStore
from workloads.artifacts import read_json
from workloads.evaluation import figures
from workloads.evaluation.run_statistics import (
    apply_holm,
    contrast,
    curve_band,
    probability_of_improvement,
    summarise_runs,
)
from workloads.run_layout import LEARNING_CURVE_FILE, METRICS_FILE, run_number

Runs = dict[int | None, dict[int, float]]
"""run -> {seed: return} of one agent (run None: an agent without training runs)."""

STATISTICS = (
    "estimate",
    "ci_low",
    "ci_high",
    "p_value",
    "adjusted_p",
    "equivalence_p",
    "adjusted_equivalence_p",
    "verdict",
)

# The public API (docs/reference/api-*.md renders it from the docstrings).
__all__ = [
    "COMPARABLE",
    "check_comparable",
    "compare_runs",
    "comparison_figure",
    "curves_figure",
    "improvement_figure",
    "score_matrices",
]

"""The fields of a contrast that a row of compare_runs carries."""


def runs_of_agents(table) -> dict[str, Runs]:
    """agent -> run -> {seed: return}; a run benchmarked on fewer seeds than the agent's other
    runs (an interrupted benchmark) is left out, not padded."""
    cells: dict[str, Runs] = {}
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


def score_matrix(runs: Runs, seeds: list[int]) -> np.ndarray:
    """runs x seeds, runs in order (None, an agent without training runs, first)."""
    return np.array([[runs[run][seed] for seed in seeds] for run in sorted(runs, key=lambda r: -1 if r is None else r)])


def seeds_of(runs: Runs) -> set[int]:
    """The seeds every run of an agent was benchmarked on."""
    return set.intersection(*(set(seeds) for seeds in runs.values()))


def score_matrices(table) -> tuple[dict[str, np.ndarray], list[int]]:
    """agent -> runs x seeds matrix over the seeds every agent was benchmarked on (runs in
    order; an agent without training runs has one row), and those seeds."""
    complete = runs_of_agents(table)
    order = sorted(set.intersection(*(seeds_of(runs) for runs in complete.values())))
    return {agent: score_matrix(runs, order) for agent, runs in complete.items()}, order


def benchmark_settings_of(run_dir: str | Path | RunDir) -> BenchmarkSettings:
    """The benchmark settings of a run directory (defaults when it has no config.yaml)."""
    config = RunDir.named(run_dir).config()
    return config.benchmark if config is not None else BenchmarkSettings()


def compare_runs(
    run_a: str | Path,
    run_b: str | Path,
    agents: list[str] | None = None,
    *,
    contrasts: list[tuple[str, str]] | None = None,
    final: bool = False,
    differ_in: tuple[str, ...] = (),
    runs: int | None = None,
    force: bool = False,
) -> dict:
    """Agents of two run directories paired over their common seeds, over their training runs.

    An entry of `agents` is an agent of both runs, or "x:y" for agent x of run A against agent
    y of run B (e.g. ppobc:bcpi); by default every agent both runs have. Each row tests "b > a"
    with compare_runs_paired (both agents' runs redrawn, the seeds paired) and gives the
    probability that b scores above a on a seed, with its interval. A contrast (x, y)
    adds three rows: x - y in run A, x - y in run B, and how much B changes it, (x - y)_B -
    (x - y)_A, the part of a difference that the condition B differs by explains. Every row of
    one call is a family for Holm. `final` compares the final test set. The two studies must
    share what the comparison rests on (`check_comparable`), but for what `differ_in` names.
    `runs` keeps only the first `runs` training runs of each agent that has runs (e.g. 1: what one
    run per learner, as in the paper, would have said); UserError when an agent compared has none
    of them. Run directories and results folders (orchestrator.results_export) are read alike. Returns {"study",
    "agents": [...], "contrasts": [...], "summaries": {"a": {...}, "b": {...}}} (an agents row
    names its entry as "agent" and its two sides as "agent_a" and "agent_b"; summaries:
    summarise_runs of each agent compared, for the figure; numerics: numerics_differences, the
    agents whose runs trained under different numerics). `force`: a folder judge_folder doubts
    is read as it assumes (a side without its config.yaml is not checked for its plant and
    seeds), each assumption said on stderr."""
    study = FINAL if final else BENCHMARK
    # The judgement the report makes of each folder: whole, with its config, and its rows those
    # of its agents' fingerprints.
    judged = [judge_folder(run, force=force) for run in (run_a, run_b)]
    for judgement in judged:
        judgement.say_assumptions()
    check_comparable(run_a, run_b, final=final, differ_in=differ_in)
    by_a, by_b = (
        _benchmarked(run, study, final, j.fingerprints) for run, j in zip((run_a, run_b), judged, strict=True)
    )
    common = [a for a in figures.agent_order(by_a) if a in by_b]
    pairs = [tuple(entry.split(":", 1)) if ":" in entry else (entry, entry) for entry in (agents or common)]
    _check_agents(pairs, contrasts or [], (run_a, by_a), (run_b, by_b))
    if runs is not None:
        _check_runs(pairs, contrasts or [], runs, (run_a, by_a), (run_b, by_b))
        by_a, by_b = _only_runs(by_a, runs), _only_runs(by_b, runs)
    comparing = _Comparing(study, benchmark_settings_of(run_a))
    rows = [comparing.agents(in_a, in_b, by_a[in_a], by_b[in_b]) for in_a, in_b in pairs]
    for x, y in contrasts or []:
        rows += comparing.contrasts(x, y, by_a, by_b)
    found = [contrast_of for _, contrast_of in rows]
    adjusted = apply_holm(found, comparing.bench.confidence) if found else []
    for (row, _), c in zip(rows, adjusted, strict=True):
        row |= {("mean_difference" if k == "estimate" else k): getattr(c, k) for k in STATISTICS}
    plain = [row for row, _ in rows]
    return {
        "study": study,
        "runs": runs,
        "agents": [r for r in plain if "agent" in r],
        "contrasts": [r for r in plain if "contrast" in r],
        "summaries": _summaries(pairs, contrasts or [], by_a, by_b, comparing.bench),
        "numerics": numerics_differences(run_a, run_b, pairs),
    }


def numerics_of(run: str | Path | RunDir, learner: str) -> dict[int, str]:
    """{run: numerics} of the training runs of `learner` in a run directory or results folder
    that have a metrics.json: the train.numerics they trained under, 'native' for a run
    recorded before the setting existed."""
    models = RunDir.named(run).models
    found = {}
    for relative in models.files(learner):
        folder, _, name = relative.rpartition("/")
        number = run_number(folder) if folder else 0
        if name != METRICS_FILE or number is None or "/" in folder:
            continue
        metrics = read_json(models.fetch(f"{learner}/{relative}")) or {}
        found[number] = (metrics.get("numerics") or {}).get("setting", "native")
    return dict(sorted(found.items()))


def numerics_differences(run_a, run_b, pairs) -> list[dict]:
    """The agents compared whose runs trained under other numerics in a than in b, or under
    several within one side: {"agent", "a": [numerics...], "b": [...]} (sorted, distinct)."""
    notes = []
    for in_a, in_b in pairs:
        a, b = sorted(set(numerics_of(run_a, in_a).values())), sorted(set(numerics_of(run_b, in_b).values()))
        if a and b and (a != b or len(a) > 1):
            notes.append({"agent": in_a if in_a == in_b else f"{in_a}:{in_b}", "a": a, "b": b})
    return notes


COMPARABLE = ("plant", "seeds", "demonstrations")
"""What two studies compared must share (what `--differ-in` may set free): the plant and the
horizon, the seed set compared (final_seeds or benchmark_seeds), the demonstrations the
learners read (by fingerprint)."""


def check_comparable(run_a, run_b, *, final: bool = False, differ_in: tuple[str, ...] = ()) -> None:
    """UserError naming what two studies (run directories or results folders) differ in, of
    the plant, the seeds compared and the demonstrations their learners read, unless
    `differ_in` names it (the condition a comparison is about, e.g. the teacher's
    demonstrations); a study without a config.yaml is checked for its demonstrations only
    (compare_runs refuses one before: orchestrator.folder_judgement)."""
    unknown = [what for what in differ_in if what not in COMPARABLE]
    if unknown:
        raise UserError(f"--differ-in: {', '.join(unknown)} is none of {', '.join(COMPARABLE)}")
    place_a, place_b = RunDir.named(run_a), RunDir.named(run_b)
    differences = []
    config_a, config_b = place_a.config(), place_b.config()
    if config_a is not None and config_b is not None:
        if "plant" not in differ_in:
            differences += _plant_differences(config_a, config_b)
        if "seeds" not in differ_in:
            role = "final_seeds" if final else "benchmark_seeds"
            seeds_a, seeds_b = getattr(config_a, role), getattr(config_b, role)
            if tuple(seeds_a) != tuple(seeds_b):
                differences.append(f"{role}: {_seeds_text(seeds_a)} in a, {_seeds_text(seeds_b)} in b")
    if "demonstrations" not in differ_in:
        demos_a, demos_b = demonstration_fingerprints(place_a), demonstration_fingerprints(place_b)
        if demos_a and demos_b and set(demos_a) != set(demos_b):
            differences.append(
                f"the demonstrations the learners read: {_demos_text(demos_a)} in a, {_demos_text(demos_b)} in b"
            )
    if differences:
        raise UserError(
            f"{place_a} (a) and {place_b} (b) are not comparable: they differ in "
            + "; ".join(differences)
            + ". Compare studies of the same plant, seeds and demonstrations, or name the difference the "
            "comparison is about with --differ-in " + ",".join(what for what in COMPARABLE if what not in differ_in)
        )


def _plant_differences(config_a, config_b) -> list[str]:
    found = []
    if config_a.horizon != config_b.horizon:
        found.append(f"horizon: {config_a.horizon} in a, {config_b.horizon} in b")
    plant_a, plant_b = config_a.plant.to_dict(), config_b.plant.to_dict()
    for name in plant_a:
        if plant_a[name] != plant_b.get(name):
            found.append(f"plant.{name}: {plant_a[name]!r} in a, {plant_b.get(name)!r} in b")
    return found


def _seeds_text(seeds) -> str:
    return f"{format_seeds(seeds)} ({len(seeds)} seeds)"


def _demos_text(fingerprints: dict[str, dict]) -> str:
    return " and ".join(
        f"sha256 {digest[:12]} ({len(record.get('seeds', []))} seeds, {record.get('rows')} transitions)"
        for digest, record in sorted(fingerprints.items())
    )


def _benchmarked(run: str | Path, study: str, final: bool, fingerprints: dict[tuple, str] | None) -> dict[str, Runs]:
    """The agents of a run directory's results of `study`, only rows of `fingerprints` (the
    agents as the folder's judgement says they are); UserError when it has none."""
    place = RunDir.named(run)
    results = place.results_location()
    table = latest_results(ResultsStore(results), study, fingerprints) if results is not None else None
    if table is None:
        command = "evodemo benchmark --final" if final else "evodemo run or evodemo benchmark"
        raise UserError(f"{place}: no {study} results; run {command} there first")
    return runs_of_agents(table)


def _only_runs(present: dict[str, Runs], runs: int) -> dict[str, Runs]:
    """Each agent's first `runs` runs; an agent without training runs (run None) as it is."""
    return {
        agent: agent_runs if None in agent_runs else {r: s for r, s in agent_runs.items() if r < runs}
        for agent, agent_runs in present.items()
    }


def _check_runs(pairs, contrasts, runs: int, *sides: tuple[str | Path, dict[str, Runs]]) -> None:
    """UserError naming an agent compared (with training runs) that has none of its first `runs`."""
    for agent, run, present in _agents_asked(pairs, contrasts, *sides):
        has = present[agent]
        if None not in has and not any(r < runs for r in has):
            raise UserError(
                f"--runs {runs}: agent {agent!r} of {run} has no benchmarked run among its first {runs}; it has "
                f"runs {format_seeds(sorted(has))}"
            )


def _agents_asked(pairs, contrasts, *sides: tuple[str | Path, dict[str, Runs]]) -> list[tuple]:
    """(agent, run directory, its agents) of every agent a comparison reads, side by side."""
    side_a, side_b = sides
    wanted = [(agent, *side) for in_a, in_b in pairs for agent, side in ((in_a, side_a), (in_b, side_b))]
    return wanted + [(agent, run, present) for pair in contrasts for agent in pair for run, present in sides]


def _check_agents(pairs, contrasts, *sides: tuple[str | Path, dict[str, Runs]]) -> None:
    """UserError naming an agent asked for that a run directory has not benchmarked."""
    for agent, run, present in _agents_asked(pairs, contrasts, *sides):
        if agent not in present:
            raise UserError(
                f"agent {agent!r} is not benchmarked in {run}; it has: {', '.join(figures.agent_order(present))}"
            )


class _Comparing:
    """The rows of one compare_runs call, each with the contrast Holm corrects."""

    def __init__(self, study: str, bench: BenchmarkSettings) -> None:
        self.study, self.bench = study, bench

    def compared(self, claim: str, terms: list[tuple[float, str, Runs]]):
        """The contrast over the seeds every run of every term has, and its matrices."""
        seeds = sorted(set.intersection(*(seeds_of(runs) for _, _, runs in terms)))
        if not seeds:
            raise UserError(f"{claim}: the two runs share no {self.study} seed")
        matrices = [(weight, name, score_matrix(runs, seeds)) for weight, name, runs in terms]
        bench = self.bench
        return contrast(claim, matrices, samples=bench.bootstrap_samples, confidence=bench.confidence), matrices

    def agents(self, in_a: str, in_b: str, runs_a: Runs, runs_b: Runs) -> tuple[dict, object]:
        """Agent `in_b` of run B against agent `in_a` of run A."""
        name = in_a if in_a == in_b else f"{in_a}:{in_b}"
        c, matrices = self.compared(f"{name}: b > a", [(1.0, "b", runs_b), (-1.0, "a", runs_a)])
        (_, _, b_matrix), (_, _, a_matrix) = matrices
        improvement, low, high = probability_of_improvement(
            b_matrix, a_matrix, self.bench.bootstrap_samples, self.bench.confidence
        )
        row = {
            "agent": name,
            "agent_a": in_a,
            "agent_b": in_b,
            "mean_a": float(a_matrix.mean()),
            "mean_b": float(b_matrix.mean()),
            "runs_a": int(a_matrix.shape[0]),
            "runs_b": int(b_matrix.shape[0]),
            "n": c.n_seeds,
            "probability_b_above_a": improvement,
            "probability_ci_low": low,
            "probability_ci_high": high,
        }
        return row, c

    def contrasts(self, x: str, y: str, by_a: dict[str, Runs], by_b: dict[str, Runs]) -> list[tuple[dict, object]]:
        """x - y in run A, in run B, and how much B changes it."""
        rows = []
        for label, present in (("a", by_a), ("b", by_b)):
            c, _ = self.compared(
                f"{x} - {y} in {label}",
                [(1.0, f"{x} ({label})", present[x]), (-1.0, f"{y} ({label})", present[y])],
            )
            rows.append(({"contrast": f"{x} - {y}", "in": label, "n": c.n_seeds}, c))
        terms = [
            (1.0, f"{x} (b)", by_b[x]),
            (-1.0, f"{y} (b)", by_b[y]),
            (-1.0, f"{x} (a)", by_a[x]),
            (1.0, f"{y} (a)", by_a[y]),
        ]
        c, _ = self.compared(f"({x} - {y}) in b minus in a", terms)
        rows.append(({"contrast": f"{x} - {y}", "in": "b - a", "n": c.n_seeds}, c))
        return rows


def _summaries(pairs, contrasts, by_a: dict[str, Runs], by_b: dict[str, Runs], bench: BenchmarkSettings) -> dict:
    """summarise_runs of every agent compared, per side."""
    summaries = {}
    for label, present in (("a", by_a), ("b", by_b)):
        names = dict.fromkeys([*(p[0 if label == "a" else 1] for p in pairs), *(n for pair in contrasts for n in pair)])
        summaries[label] = {
            name: summarise_runs(
                score_matrix(present[name], sorted(seeds_of(present[name]))), bench.bootstrap_samples, bench.confidence
            )
            for name in names
        }
    return summaries


def comparison_figure(result: dict, run_a, run_b):
    """The agents of a compare_runs result under both runs, and its contrasts, as a Figure."""
    from workloads.evaluation.run_figures import conditions_figure

    seeds = "final seeds" if result["study"] == FINAL else "benchmark seeds"
    summaries = {f"a: {run_a}": result["summaries"]["a"], f"b: {run_b}": result["summaries"]["b"]}
    contrast_rows = [
        {
            "label": f"{row['contrast']} " + ("change (b - a)" if row["in"] == "b - a" else f"in {row['in']}"),
            **{k: row[k] for k in ("mean_difference", "ci_low", "ci_high")},
        }
        for row in result["contrasts"]
    ]
    return conditions_figure(summaries, title=f"the same agents in two runs, {seeds}", contrasts=contrast_rows)


def learning_curves(
    run: str | Path | RunDir, learner: str, runs: int | None = None
) -> list[tuple[np.ndarray, np.ndarray]]:
    """(timesteps, eval returns) of every training run of `learner` (of its first `runs` only,
    when given) in a run directory or a results folder that holds a learning curve, in run order."""
    import pyarrow.parquet as pq

    models = RunDir.named(run).models
    found = []
    for relative in models.files(learner):
        folder, _, name = relative.rpartition("/")
        number = run_number(folder) if folder else 0
        if name != LEARNING_CURVE_FILE or number is None or "/" in folder or (runs is not None and number >= runs):
            continue
        table = pq.read_table(models.fetch(f"{learner}/{relative}"))
        if table.num_rows:
            found.append((number, table["timesteps"].to_numpy(), table["eval_mean"].to_numpy()))
    return [(steps, values) for _, steps, values in sorted(found, key=lambda r: r[0])]


def curves_figure(result: dict, run_a, run_b, shown: tuple[str, str] | None = None):
    """Per agent pair of a compare_runs result that trained with a learning curve in both runs,
    one panel with its curves over runs under a and under b, as a Figure; UserError when no
    compared agent has curves in both. `shown` names the two runs in the legend (default:
    as given)."""
    from workloads.evaluation.run_figures import curves_per_learner_figure

    confidence = benchmark_settings_of(run_a).confidence
    shown_a, shown_b = shown or (run_a, run_b)
    panels = {}
    for row in result["agents"]:
        kept = result.get("runs")
        a, b = learning_curves(run_a, row["agent_a"], kept), learning_curves(run_b, row["agent_b"], kept)
        if a and b:
            # One colour per side across the panels; each panel says how many runs it averages.
            panels[f"{row['agent']}: {len(a)} runs in a, {len(b)} in b"] = {
                f"a: {shown_a}": curve_band(a, confidence),
                f"b: {shown_b}": curve_band(b, confidence),
            }
    if not panels:
        raise UserError(
            f"--curves-figure: none of the agents compared ({', '.join(r['agent'] for r in result['agents'])}) "
            f"has learning curves in both {shown_a} and {shown_b}"
        )
    return curves_per_learner_figure(panels, f"learning curves over runs, {confidence:.0%} band of the mean")


def improvement_figure(result: dict, run_a, run_b):
    """Per agent pair of a compare_runs result, the probability that run B's agent scores above
    run A's on a seed, as a Figure."""
    from workloads.evaluation.run_figures import probability_of_improvement_figure

    seeds = "final seeds" if result["study"] == FINAL else "benchmark seeds"
    pairs = [
        {
            "a": f"{row['agent_b']} (b)",
            "b": f"{row['agent_a']} (a)",
            "probability": row["probability_b_above_a"],
            "ci_low": row["probability_ci_low"],
            "ci_high": row["probability_ci_high"],
        }
        for row in result["agents"]
    ]
    title = f"probability of improvement, {seeds}\na = {run_a}, b = {run_b}"
    return probability_of_improvement_figure(pairs, title)
