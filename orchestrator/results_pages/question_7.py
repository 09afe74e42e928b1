"""Question 7, do the findings survive when every learner is tuned as well as its teacher: what
each tuning study chose and what luck flattered, what the studies cost, the tuned settings
beside the paper's, each learner's trials as a distribution, and, once the tuned study is there,
the tuning gain, the six findings again and the gap to the GA (docs/results/question-7.md); and
the page's prose that quotes them (its answer, what the studies chose and cost, what tuning
changed), written from the same rows as the tables."""

from __future__ import annotations

import itertools
import json
from pathlib import Path

import numpy as np

from orchestrator.errors import UserError
from orchestrator.results_pages.cells import (
    FINDING_LABELS,
    compare_cells,
    compare_figures,
    confidence,
    findings,
    headline,
    interval,
    listed,
    number_word,
    ordinal_word,
    p_value,
    paragraph,
    percent,
    run_metrics,
    run_walls,
    signed,
    training_times,
)
from orchestrator.results_pages.engine import ROOT, PageFigure, PageTable, PageText, Rows, Studies
from orchestrator.results_pages.performance import BENCHMARKS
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
BC, DQN, DQNRB, PPO, PPOBC = (
    registry.BC,
    registry.named.dqn,
    registry.named.dqnrb,
    registry.named.ppo,
    registry.named.ppobc,
)
"""The learners the page's sentences name one by one."""


def study_folder(learner: str) -> str:
    """The results folder of a learner's tuning study (evodemo export runs/q7/tune-<learner>)."""
    return f"tune-{learner}-q7"


STUDY_FOLDERS = tuple(study_folder(learner) for learner in LEARNERS)


def rerun_folder(learner: str) -> str:
    """The results folder of a learner's tuning study run again from scratch, uninterrupted on an
    otherwise idle machine, to measure what a study costs (the exported study stays the one the
    tuned study's settings came from)."""
    return f"tune-{learner}-q7-rerun"


RERUN_FOLDERS = tuple(rerun_folder(learner) for learner in LEARNERS)


def trials_file(learner: str) -> str:
    """The figure of docs/figures/ that draws a learner's trial scores."""
    return f"question_7_trials_{learner}.png"


def _record(studies: Studies, learner: str, folder=study_folder) -> TuningRecord | None:
    """The learner's tuning study (or, with folder=rerun_folder, its rerun); None when not exported."""
    return TuningRecord.read(studies.folder(folder(learner))) if studies.has(folder(learner)) else None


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


def _study_wall(record: TuningRecord) -> float | None:
    """A study's seconds on its one worker, its trials and the re-training of its best (which
    run one after another); None for a study stopped and resumed, which knows only its last leg."""
    costs = record.costs()
    return (
        None
        if costs["fit_wall_s"] is None or costs["selection_s"] is None
        else costs["fit_wall_s"] + costs["selection_s"]
    )


def _reruns(studies: Studies) -> Rows:
    """Each study run again from scratch: its wall on one worker, where its time went, and how
    far it repeated the exported study (the trials ran alike, the settings chosen)."""
    rows = []
    for learner in LEARNERS:
        exported, rerun = _record(studies, learner), _record(studies, learner, rerun_folder)
        if rerun is None:
            rows.append([learner, "not run again yet", *["—"] * 6])
            continue
        costs = rerun.costs()
        chosen = rerun.chosen()
        if exported.same_choice(rerun):
            choice = f"the same settings ({chosen['mean']:.2f})"
        else:
            choice = f"other settings: {chosen['mean']:.2f} (exported {exported.chosen()['mean']:.2f})"
        rows.append(
            [
                learner,
                _minutes(_study_wall(rerun)),
                _minutes(costs["trials_wall_s"]),
                _minutes(costs["selection_s"]),
                _share(costs["overhead_share_median"]),
                _share(costs["fit_overhead_share"]),
                f"{exported.same_trials(rerun)} of {len(rerun.trials)}",
                choice,
            ]
        )
    header = ["learner", "study, wall minutes", "trials, minutes summed", "re-training the best, minutes"]
    header += ["not training, median trial", "not training, the study's worker time"]
    return [*header, "first trials as exported", "chosen: mean of new runs"], rows


def _value(value) -> str:
    if isinstance(value, float):
        return f"{value:.3g}"
    return str(list(value)) if isinstance(value, (list, tuple)) else str(value)


def _paper_and_tuned(studies: Studies) -> dict[str, dict[str, tuple]]:
    """{learner: {setting: (the paper's value, the tuned one)}} of each learner whose study is
    exported, its settings in the order of its search space."""
    pairs = {}
    for learner in LEARNERS:
        record = _record(studies, learner)
        if record is not None:
            paper = studies.config(PAPER_SETTINGS).train_for(learner).section(registry.get(learner).section)
            chosen = record.chosen()
            pairs[learner] = {name: (getattr(paper, name), chosen[f"param_{name}"]) for name in record.settings()}
    return pairs


def _settings(studies: Studies) -> Rows:
    """Each searched setting: the paper's value and each learner's tuned one."""
    pairs, rows = _paper_and_tuned(studies), []
    for learner in LEARNERS:
        if learner not in pairs:
            rows.append([learner, "—", "—", "not exported yet"])
        for name, (paper, tuned) in pairs.get(learner, {}).items():
            rows.append([learner, name, _value(paper), _value(tuned)])
    return ["learner", "setting", "the paper's", "tuned"], rows


def _gains(studies: Studies) -> dict[str, dict]:
    """{learner: its row of the compare of tuned against the paper's settings on the final
    seeds}, the five learners one Holm family."""
    return {row["agent"]: row for row in studies.compare(PAPER_SETTINGS, TUNED, list(LEARNERS), final=True)["agents"]}


def _gain(studies: Studies) -> Rows:
    """Tuned minus the paper's settings, learner by learner, on the final seeds: one Holm family."""
    rows = []
    for row in _gains(studies).values():
        means = f"{row['mean_a']:.2f} → {row['mean_b']:.2f}"
        rows.append([row["agent"], means, *compare_cells(row, f"{row['runs_a']}, {row['runs_b']}")])
    header = ["learner", "mean: paper's settings → tuned", "runs", "seeds", "tuned - paper's settings"]
    return [*header, f"{confidence(studies, TUNED)} CI", "Holm p", "verdict"], rows


EVERY_LEARNER = "GA > every learner"
"""The finding of the GA against the closest learner, whichever learner that is in a study."""


def _verdicts(studies: Studies, names: tuple[str, ...] = (REFERENCE, PAPER_SETTINGS, TUNED)) -> dict[str, dict]:
    """{study: {finding: its comparison}} of the six findings in the tuned study and in question
    1's two (SB3, and JAX with the paper's settings), or in `names`, the GA's under
    EVERY_LEARNER in each."""

    def claim(label: str) -> str:
        return EVERY_LEARNER if label.startswith(EVERY_LEARNER) else label

    return {
        name: {claim(label): c for label, c in findings(headline(studies.summary(name))[0]["comparisons"])}
        for name in names
    }


def _findings(studies: Studies) -> Rows:
    """The six findings with tuned learners beside question 1's verdicts (SB3, and JAX with the
    paper's settings)."""
    found = _verdicts(studies)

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
    PageTable(
        "question-7-reruns",
        STUDY_FOLDERS,
        f"the timings and trials in results/{rerun_folder('<learner>')} beside {TUNING_SOURCE}",
        _reruns,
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
            trials_file(learner),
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


LEAD = "PPOBC > PPO"
"""The finding that is the paper's case for GA demonstrations."""
PRELOADING = FINDING_LABELS["DQNRB vs DQN"]
"""The finding that preloading DQN's replay buffer with demonstrations does not help."""
Q_NETWORK_LEARNERS = (DQN, DQNRB)
"""The two learners whose studies searched Q-network widths, told of together."""
GOAL_HOURS = 3
"""Issue 40's goal for the whole question, tuning and the tuned study: hours on two cores (the
issue's, not a result)."""
CORES = 2
"""The cores the issue's goal is for: the machine CI and the suite run on."""
STARTS_FROM = {PPOBC: BC}
"""A study that needs another's result before it starts: PPOBC's starts from BC's tuned settings."""


def _borne_out(words: str, holds: bool) -> str:
    """`words`, which the page says of the results, where the results bear them out; else a
    UserError, so that the sentence is rewritten rather than left saying what results/ no
    longer gives."""
    if not holds:
        raise UserError(
            f"docs/results/question-7.md says {words!r}, which results/ no longer bears out: "
            f"rewrite that sentence in {Path(__file__).relative_to(ROOT)}"
        )
    return words


def _alike(values, words: str):
    """The one value all of `values` are, which `words` say they share; UserError as _borne_out
    when they differ."""
    distinct = set(values)
    _borne_out(words, len(distinct) == 1)
    return distinct.pop()


def _name(learner: str) -> str:
    return learner.upper()


def _names(learners, possessive: bool = False) -> str:
    return listed([_name(learner) + ("'s" if possessive else "") for learner in learners])


def _changed(found: dict[str, dict]) -> list[str]:
    """The findings whose verdict in the tuned study is not question 1's (SB3)."""
    return [label for label, c in found[TUNED].items() if c["verdict"] != found[REFERENCE].get(label, c)["verdict"]]


def _seeds(gains: dict[str, dict]) -> int:
    """The final seeds the gain table compares on."""
    return next(iter(gains.values()))["n"]


def _margins_double(found: dict[str, dict]) -> str:
    """How the tuned learners' findings over the rule-based agent compare with question 1's on
    both backends."""
    labels = [label for label in found[TUNED] if label.endswith(" > rule-based")]
    ratios = [
        found[TUNED][label]["mean_difference"] / found[study][label]["mean_difference"]
        for label in labels
        for study in (REFERENCE, PAPER_SETTINGS)
    ]
    names = listed([f"{label.split(' > ')[0]}'s" for label in labels])
    return f"{names} margins over the rule-based agent {_borne_out('more than double', min(ratios) > 2)}"


def _held_gains(gains: dict[str, dict]) -> list[dict]:
    """The learners whose tuning gain holds, the largest first."""
    return sorted((r for r in gains.values() if r["verdict"] == "holds"), key=lambda r: -r["mean_difference"])


def _lead_shrinks(found: dict[str, dict]) -> str:
    """ "shrinks", where tuning shrank "PPOBC > PPO" from question 1 on JAX."""
    return _borne_out("shrinks", found[TUNED][LEAD]["mean_difference"] < found[PAPER_SETTINGS][LEAD]["mean_difference"])


def _answer(studies: Studies) -> str:
    """The page's answer: what tuning gained each learner, and the findings that changed."""
    gains, found = _gains(studies), _verdicts(studies)
    tuned, sb3, jax = found[TUNED], found[REFERENCE], found[PAPER_SETTINGS]
    gained = _held_gains(gains)
    said = [f"{_name(r['agent'])} {signed(r['mean_difference'])}" for r in gained]
    said[0] += f" {interval(gained[0])}"
    flat = [
        f"{_name(r['agent'])} {_borne_out('nothing', r['verdict'] == 'no difference')} "
        f"({signed(r['mean_difference'])} {interval(r)}, {r['verdict']})"
        for r in gains.values()
        if r["verdict"] != "holds"
    ]
    changed = _changed(found)

    lead, lead_before = tuned[LEAD], jax[LEAD]
    shrinks = _lead_shrinks(found)
    held = _borne_out("held in both backends", sb3[LEAD]["verdict"] == lead_before["verdict"] == "holds")
    under_one = _borne_out("well under one", lead["mean_difference"] < 1)
    ga, ga_before = tuned[EVERY_LEARNER], jax[EVERY_LEARNER]
    still = _borne_out("still holds", ga["verdict"] == ga_before["verdict"] == "holds")
    falls = _borne_out("falls", ga["mean_difference"] < ga_before["mean_difference"])
    preloaded, preloaded_sb3 = tuned[PRELOADING], sb3[PRELOADING]
    undecided = _borne_out("stays undecided", preloaded["verdict"] == jax[PRELOADING]["verdict"] == "inconclusive")
    return paragraph(
        f"**The answer.** Tuned as well as their teacher, {number_word(len(gained))} of the "
        f"{number_word(len(gains))} learners gain a lot and {number_word(len(changed))} of the paper's "
        f"{number_word(len(tuned))} findings change.",
        f"On the {_seeds(gains)} final seeds, tuning gained {listed(said)}"
        + (f", and {listed(flat)}." if flat else "."),
        f'"{LEAD}", the paper\'s case for GA demonstrations, {shrinks} from {signed(lead_before["mean_difference"])}'
        f" (question 1 on JAX) to {signed(lead['mean_difference'])} {interval(lead)}: its raw p is "
        f"{p_value(lead['p_value'])}, Holm's over the report's family {p_value(lead['adjusted_p'])}, so by the "
        f"fixed plan it is {lead['verdict']}, where with the paper's settings it {held}.",
        f"The demonstrations that bought PPO {number_word(round(lead_before['mean_difference']))} points of return "
        f"with the paper's settings buy it {under_one} once PPO is tuned.",
        f'"{EVERY_LEARNER}" {still}, but the gap to the best learner {falls} from '
        f"{signed(ga_before['mean_difference'])} (to {_name(ga_before['b'])}) to {signed(ga['mean_difference'])} "
        f"{interval(ga)} (to tuned {_name(ga['b'])}).",
        f'"{PRELOADING.split(" (")[0]}" {undecided} ({signed(preloaded["mean_difference"])} {interval(preloaded)}, '
        f"{preloaded['verdict']}; question 1's SB3 verdict, {preloaded_sb3['verdict']}, needed "
        f"{preloaded_sb3['n_runs_a']} and {preloaded_sb3['n_runs_b']} runs), and {_margins_double(found)}.",
        "Each test was run once, on run counts fixed in the config before any run trained.",
    )


def _changed_findings(studies: Studies) -> str:
    """How many of the paper's findings the tuned study gives another verdict than question 1's (SB3)."""
    changed = len(_changed(_verdicts(studies, (REFERENCE, TUNED))))
    return f"{number_word(changed)} {'finding changes' if changed == 1 else 'findings change'}"


def _index_answer(studies: Studies) -> str:
    """Question 7's answer in the results index's table cell (one line)."""
    gains, found = _gains(studies), _verdicts(studies)
    gained = _held_gains(gains)
    flat = [_name(r["agent"]) for r in gains.values() if r["verdict"] == "no difference"]
    lead, lead_before = found[TUNED][LEAD], found[PAPER_SETTINGS][LEAD]
    ga, ga_before = found[TUNED][EVERY_LEARNER], found[PAPER_SETTINGS][EVERY_LEARNER]
    said = [f"{_name(r['agent'])} {r['mean_difference']:+.1f}" for r in gained] + [f"{listed(flat)} nothing"] * bool(
        flat
    )
    return (
        f"{'partly' if _changed(found) else 'yes'}: tuning gains {listed(said)}; "
        f'"{LEAD}" {_lead_shrinks(found)} from {lead_before["mean_difference"]:+.1f} to '
        f"{signed(lead['mean_difference'])}, "
        f"{lead['verdict']} after Holm; the GA's lead over the best learner from "
        f"{ga_before['mean_difference']:+.1f} to {ga['mean_difference']:+.1f}"
    )


def _lead_before_tuning(studies: Studies) -> str:
    """Question 1's (SB3) difference in "PPOBC > PPO", to the point."""
    (found,) = _verdicts(studies, (REFERENCE,)).values()
    return f"{found[LEAD]['mean_difference']:.0f}"


def _learning_rates(pairs: dict[str, dict[str, tuple]], learners) -> str:
    ratios = [pairs[learner]["learning_rate"][1] / pairs[learner]["learning_rate"][0] for learner in learners]
    return f"a learning rate {min(ratios):.0f}-{max(ratios):.0f} times the paper's"


def _discounts(pairs: dict[str, dict[str, tuple]], learners) -> str:
    """The learners' chosen discounts, those that chose alike together, shortest first."""
    by_value: dict[float, list[str]] = {}
    for learner in learners:
        by_value.setdefault(pairs[learner]["gamma"][1], []).append(learner)
    return ", ".join(f"{_names(names)} {_value(value)}" for value, names in sorted(by_value.items()))


def _studies_chose(studies: Studies) -> str:
    """What every RL learner's study chose against the paper's settings."""
    pairs = _paper_and_tuned(studies)
    discounted = [learner for learner in LEARNERS if "gamma" in pairs[learner]]
    paper = _alike((pairs[learner]["gamma"][0] for learner in discounted), "the paper's discount")
    shorter = _borne_out("a shorter discount", all(pairs[learner]["gamma"][1] < paper for learner in discounted))
    return paragraph(
        f"**How the studies went.** All {number_word(len(pairs))} tuning studies and the tuned study finished and "
        f"are exported. Every chosen RL setting has {shorter} than the paper's {_value(paper)} "
        f"({_discounts(pairs, discounted)}) and {_learning_rates(pairs, discounted)}."
    )


def _dqn_round(studies: Studies) -> str:
    """The compiled DQN round of a [256, 256] Q-network, env steps a second, to two figures."""
    rate = json.loads((BENCHMARKS / "dqn_round.json").read_text())["widths"]["256x256"]["env_steps_per_s"]
    return f"{float(f'{rate:.2g}'):,.0f}"


def _trial_figure(record: TuningRecord, learner: str) -> str:
    alt = f"{_name(learner)}'s {len(record.trials)} trials: the empirical CDF of their scores on the tuning seeds"
    return f"![{alt}, the paper's settings marked](../figures/{trials_file(learner)})"


def _q_networks(studies: Studies, records: dict[str, TuningRecord]) -> str:
    """What DQN's and DQNRB's studies did with the Q-network's width, and what else they chose."""
    pairs = _paper_and_tuned(studies)
    studied = [records[learner] for learner in Q_NETWORK_LEARNERS]
    trials = _alike((len(record.trials) for record in studied), "trials each")
    wide = _alike((tuple(record.chosen()["param_net_arch"]) for record in studied), "both studies chose one")
    first = _alike((tuple(record.trials[0]["param_net_arch"]) for record in studied), "the first (a ... network)")
    later = [trial for record in studied for trial in record.trials[1:]]
    whole = first != wide and all(record.trials[0]["status"] == "finished" for record in studied)
    whole = whole and all(tuple(t["param_net_arch"]) == wide for t in later if t["status"] == "finished")
    every = _borne_out("Every trial that trained the whole budget but the first", whole)
    stopped = _borne_out(
        "stopped at a rung", all(t["status"] == "stopped early" for t in later if t["param_net_arch"] != list(wide))
    )
    paper_width = _alike((tuple(pairs[learner]["net_arch"][0]) for learner in Q_NETWORK_LEARNERS), "the paper's")
    narrower = sorted({tuple(t["param_net_arch"]) for record in studied for t in record.trials} - {wide}, key=len)
    narrow = " or of ".join(f"the paper's {list(w)}" if w == paper_width else str(list(w)) for w in narrower)
    on_wide = _alike(
        (sum(tuple(t["param_net_arch"]) == wide for t in record.trials) for record in studied),
        "of each study's trials on the wider network",
    )

    short = _borne_out(
        "a short discount again", all(pairs[q]["gamma"][1] < pairs[q]["gamma"][0] for q in Q_NETWORK_LEARNERS)
    )
    paper_start, start = _alike((pairs[q]["learning_starts"] for q in Q_NETWORK_LEARNERS), "learning from the first")
    dqn, dqnrb = (record.summary["selection"] for record in studied)
    flattered = _borne_out("flattered", dqn["flattering"] > 0 and dqnrb["flattering"] > 0)
    reordered = _borne_out("is not its best single trial", dqnrb["trial_id"] != dqnrb["best_single_trial"])
    return paragraph(
        f"{_names(Q_NETWORK_LEARNERS, possessive=True)} studies ({trials} trials each).",
        f"{every} (a {list(first)} network) has a {list(wide)} Q-network, and both studies chose one: every trial of "
        f"{narrow} after the first {stopped}, and TPE spent {on_wide} of each study's {trials} trials on the wider "
        "network.",
        f"Both chose {short} ({_discounts(pairs, Q_NETWORK_LEARNERS)}), learning from the first {start:,} steps "
        f"instead of the paper's {paper_start:,}, and {_learning_rates(pairs, Q_NETWORK_LEARNERS)}.",
        f"DQN's best single trial was {flattered} by {dqn['flattering']:.2f} ({dqn['best_single_score']:.2f} on its "
        f"seed, {dqn['best_single_retrained_mean']:.2f} over {number_word(dqn['runs'])} new runs); DQNRB's by "
        f"{dqnrb['flattering']:.2f}, and its choice, trial `{dqnrb['trial_id']}`, {reordered} (the re-training "
        f"reordered the {number_word(dqnrb['candidates'])}):",
    )


def _trial_figures(studies: Studies) -> str:
    """Each study's trial-score figure, told of in the page's order: BC's, PPO's and PPOBC's,
    DQN's and DQNRB's."""
    records = {learner: _record(studies, learner) for learner in LEARNERS}
    ppo, ppobc = (len(records[learner].trials) for learner in (PPO, PPOBC))
    return "\n\n".join(
        [
            _trial_figure(records[BC], BC),
            paragraph(
                f"PPO's study ({ppo} trials) and PPOBC's ({ppobc} trials), drawn the same way; a trial ASHA stopped "
                "at a rung is drawn with the score it had there:"
            ),
            _trial_figure(records[PPO], PPO),
            _trial_figure(records[PPOBC], PPOBC),
            _q_networks(studies, records),
            *(_trial_figure(records[learner], learner) for learner in Q_NETWORK_LEARNERS),
        ]
    )


def _studies_cost(studies: Studies) -> str:
    """What the five studies took, summed, against the issue's goal, and where the time went."""
    records = {learner: _record(studies, learner) for learner in LEARNERS}
    costs = {learner: record.costs() for learner, record in records.items()}
    trials_s = sum(cost["trials_wall_s"] for cost in costs.values())
    retraining = [cost["selection_s"] for cost in costs.values()]
    _borne_out("the re-training of the best", None not in retraining)  # timed in every study
    hours = (trials_s + sum(retraining)) / 3600
    whole = float(np.nansum([t["wall_s"] for r in records.values() for t in r.trials if t["status"] == "finished"]))
    most = _borne_out("Most", whole / trials_s > 0.5)
    chosen = records[DQN].chosen()
    shape = (chosen["param_net_arch"], chosen["param_batch_size"])
    shaped = [
        t["wall_s"]
        for t in records[DQN].trials
        if t["status"] == "finished" and (t["param_net_arch"], t["param_batch_size"]) == shape
    ]
    share = {learner: _share(cost["overhead_share_median"]) for learner, cost in costs.items()}
    if share[DQN] == share[DQNRB]:
        q_networks = f"{_names(Q_NETWORK_LEARNERS, possessive=True)} trials spent {share[DQN]}"
    else:
        q_networks = f"DQN's trials spent {share[DQN]} and DQNRB's {share[DQNRB]}"
    return paragraph(
        f"**What the studies cost.** Summed over the {number_word(len(records))} studies, the trials took "
        f"{trials_s / 60:,.0f} minutes of one worker (Ray's clock) and the re-training of the best "
        f"{sum(retraining) / 60:,.0f} more: about {hours:.1f} hours of one core, about {hours / CORES:.1f} hours of "
        f"{number_word(CORES)}, on a machine that other work shared.",
        f"{most} of the trials' minutes, {percent(whole / trials_s)}, went to the trials that trained the whole "
        f"budget; a DQN trial of {shape[0]} and batches of {shape[1]} took {min(shaped):.0f}-{max(shaped):.0f} s.",
        f"{q_networks} of their time not training at the median (compiling their shapes, most trials' own); PPO's "
        f"{share[PPO]} and PPOBC's {share[PPOBC]} were compilation, at commits before the float settings became "
        "the programs' arguments.",
    )


TRIAL_OVERHEAD_GOAL = 0.10
"""The issue's bound on the share of a trial not training."""


def _trial_overhead(studies: Studies) -> str:
    """What reusing Ray Tune's workers saved the first trials of a study, and what is left
    (benchmarks/results/tuning_overhead.json)."""
    figures = json.loads((BENCHMARKS / "tuning_overhead.json").read_text())
    reused, new = figures["reused workers"], figures["a new worker a trial"]
    faster = _borne_out("took", reused["fit_wall_s"] < new["fit_wall_s"])
    compiled = sorted(reused["compile_s"][1:])
    median = reused["trial_overhead_share_median"]
    return paragraph(
        f"**Trial overhead, measured again** (`python benchmarks/bench_tuning_overhead.py`, the first "
        f"{number_word(figures['trials'])} trials of {_name(figures['learner'])}'s study, the same settings as its "
        f"trials had, each way on an empty compilation cache, one trial at a time, the machine's load "
        f"{_loads(reused, new)}): with Ray Tune "
        f"reusing its workers across trials (`tune.reuse_workers`, the default now) they {faster} "
        f"{reused['fit_wall_s']:.0f} s, against {new['fit_wall_s']:.0f} s with a new worker a trial, with the same "
        f"scores; the worker's time not training fell from {percent(new['fit_overhead_share'])} to "
        f"{percent(reused['fit_overhead_share'])}, and a trial's at the median from "
        f"{percent(new['trial_overhead_share_median'])} to {percent(median)} (at most "
        f"{percent(reused['trial_overhead_share_max'])}), every trial counted, those ASHA stopped too.",
        f"What is left is compiling: after the first, each trial compiled for {compiled[0]:.1f}-{compiled[-1]:.1f} s "
        "the programs of its shapes (rollout length, batch size, epochs, widths), which no trial before it had, "
        f"so in a study's first trials a trial's share not training is "
        f"{'under' if median < TRIAL_OVERHEAD_GOAL else 'over'} the issue's {percent(TRIAL_OVERHEAD_GOAL)}.",
    )


def _loads(*ways: dict) -> str:
    """The one-minute load averages before and after each way's study, as a range."""
    loads = [load[0] for way in ways for load in way["loadavg"]]
    return f"{min(loads):.1f}-{max(loads):.1f}"


def _two_cores(walls: dict[str, float], starts_from: dict[str, str]) -> tuple[float, list[list[str]]]:
    """The shortest wall of the studies on two cores, each study on one core and started when a
    core is free and the study it starts from has ended: (seconds, each core's studies in
    order), the best of every order of starting them."""
    best: tuple[float, list[list[str]]] | None = None
    for order in itertools.permutations(walls):
        if any(order.index(need) > order.index(study) for study, need in starts_from.items() if need in walls):
            continue
        free, ended, cores = [0.0] * CORES, {}, [[] for _ in range(CORES)]
        for study in order:
            core = min(range(CORES), key=free.__getitem__)
            start = max(free[core], ended.get(starts_from.get(study), 0.0))
            ended[study] = free[core] = start + walls[study]
            cores[core].append(study)
        if best is None or max(free) < best[0]:
            best = (max(free), cores)
    return best


def _question_cost(studies: Studies) -> str:
    """What the whole question costs on two cores, from the studies run again and the tuned
    study's runs, against the issue's goal; where the studies' time not training went."""
    exported = {learner: _record(studies, learner) for learner in LEARNERS}
    reruns = {learner: _record(studies, learner, rerun_folder) for learner in LEARNERS}
    walls = {learner: _study_wall(record) for learner, record in reruns.items()}
    _borne_out("run again from scratch without a stop", None not in walls.values())
    packed, cores = _two_cores(walls, STARTS_FROM)
    tuned = sum(sum(seconds) for seconds in run_walls(studies, TUNED, LEARNERS).values())
    hours = (packed + tuned / CORES) / 3600
    longest = max(walls, key=walls.get)
    ran = "; ".join(f"core {k + 1}: {', then '.join(map(_name, core))}" for k, core in enumerate(cores))
    differ = [learner for learner in LEARNERS if not exported[learner].same_choice(reruns[learner])]
    return paragraph(
        f"**What the question costs, measured again.** Run again from scratch without a stop, the "
        f"{number_word(len(walls))} studies took {sum(walls.values()) / 60:,.0f} minutes of one core, trials and "
        f"re-training, against {sum(map(_study_seconds, exported.values())) / 60:,.0f} as exported from a shared "
        f"machine; the longest, {_name(longest)}'s, {walls[longest] / 60:.0f} minutes.",
        f"On {number_word(CORES)} cores, a study on each and {_name(BC)}'s before {_name(PPOBC)}'s (which starts "
        f"from {_name(BC)}'s settings), they take {packed / 60:.0f} minutes ({ran}), and the tuned study's runs, "
        f"{tuned:,.0f} s of one core, {number_word(CORES)} at a time, about {tuned / CORES / 60:.0f} more: the "
        f"whole question about {hours:.1f} hours on {number_word(CORES)} cores, so the issue's goal of "
        f"{GOAL_HOURS} hours is {'met' if hours <= GOAL_HOURS else 'not met'}.",
        _reruns_overhead(reruns),
        (
            f"{_names(differ)} chose other settings when run again ({_differs(exported, reruns, differ)}); the "
            "tuned study keeps the exported choice, since its tests are run once."
            if differ
            else "Every study run again chose the settings it had chosen before."
        ),
    )


def _study_seconds(record: TuningRecord) -> float:
    """A study's trials and re-training, summed (Ray's clock and each run's own)."""
    costs = record.costs()
    return costs["trials_wall_s"] + costs["selection_s"]


def _percents(shares) -> str:
    """Shares as a range of percentages ("7-15 %"), or one ("0 %")."""
    low, high = (f"{share:.0%}".removesuffix("%") for share in (min(shares), max(shares)))
    return f"{low} %" if low == high else f"{low}-{high} %"


def _reruns_overhead(reruns: dict[str, TuningRecord]) -> str:
    """The share of the reruns' worker time and of their median trial that was not training,
    and why the median trial compiles little: its shapes were compiled by a trial before."""
    costs = {learner: record.costs() for learner, record in reruns.items()}
    shares = {learner: cost["fit_overhead_share"] for learner, cost in costs.items()}
    medians = [cost["overhead_share_median"] for cost in costs.values()]
    over = [learner for learner, share in shares.items() if share > TRIAL_OVERHEAD_GOAL]
    compiling = [record.trials for record in reruns.values() if any(t["compile_s"] > 0 for t in record.trials)]
    first_later = [
        (
            np.median([t["compile_s"] for t in trials[: len(trials) // 2]]),
            np.median([t["compile_s"] for t in trials[len(trials) // 2 :]]),
        )
        for trials in compiling
    ]
    less = _borne_out("compile less", all(later < first for first, later in first_later))
    return (
        f"Not training was {_percents(shares.values())} of a study's worker time "
        f"({', '.join(f'{_name(learner)} {percent(share)}' for learner, share in shares.items())})"
        + (f", over the issue's {percent(TRIAL_OVERHEAD_GOAL)} for {_names(over)}" if over else "")
        + f", and {_percents(medians)} of the median trial: the second half of a compiled learner's trials {less} "
        "than the first (the median trial's compile seconds), since TPE comes back to shapes that an earlier trial "
        "compiled and the reused workers and the compilation cache keep, while the first trials each compile their "
        "own (the benchmark above)."
    )


def _differs(exported: dict[str, TuningRecord], reruns: dict[str, TuningRecord], learners: list[str]) -> str:
    """Each of `learners`' rerun choice's mean over its new runs against the exported choice's."""
    said = [
        f"{reruns[learner].chosen()['mean']:.2f} over its new runs against the exported choice's "
        f"{exported[learner].chosen()['mean']:.2f}"
        for learner in learners
    ]
    if len(learners) == 1:
        return f"a mean of {said[0]}"
    return "; ".join(f"{_name(learner)}'s {words}" for learner, words in zip(learners, said, strict=True))


def _tuned_study(studies: Studies) -> str:
    """How the tuned study trained and what it is compared with."""
    plan = studies.config(TUNED).run_plan()
    runs = _alike((plan[learner] for learner in LEARNERS), "Each learner trained ... runs")
    five = number_word(len(LEARNERS))
    return paragraph(
        f"Each learner trained {runs} runs with its study's settings on the compiled backend (config "
        f"`configs/{TUNED}.yaml` with the settings `evodemo config tuned` printed from the {five} studies; "
        f"`results/{TUNED}`), benchmarked on the {_seeds(_gains(studies))} final seeds.",
        f"Against the same learners with the paper's settings on the same backend (`results/{PAPER_SETTINGS}`, "
        f"question 1 on JAX), one Holm family of {five}:",
    )


def _what_changed(studies: Studies) -> str:
    """What tuning changed of the findings, and why "PPOBC > PPO" is not one any more."""
    gains, found = _gains(studies), _verdicts(studies)
    least = _borne_out("gain least", gains[PPOBC]["mean_difference"] < gains[PPO]["mean_difference"])
    catches = _borne_out("nearly catches", gains[PPO]["mean_b"] < gains[PPOBC]["mean_b"])

    lead = found[TUNED][LEAD]
    comparisons = headline(studies.summary(TUNED))[0]["comparisons"]
    family = [c["p_value"] for c in comparisons] + [c["equivalence_p"] for c in comparisons]
    place = sum(p < lead["p_value"] for p in family) + 1
    above = _borne_out("lies above zero", lead["ci_low"] > 0)
    not_one = _borne_out("not a finding", lead["verdict"] != "holds")

    bc = _record(studies, BC).chosen()
    carried = _borne_out("did not carry over", gains[BC]["verdict"] != "holds")

    preloaded = found[TUNED][PRELOADING]
    margin = preloaded["equivalence_margin"]
    nothing = _borne_out("still buys DQN nothing", preloaded["verdict"] in ("no difference", "inconclusive"))
    below = _borne_out("below", preloaded["mean_difference"] < 0)
    both = _borne_out("holds both zero and", preloaded["ci_low"] < -margin and preloaded["ci_high"] > 0)
    side = _alike((preloaded["n_runs_a"], preloaded["n_runs_b"]), "runs a side")
    return paragraph(
        f"Tuning changed what the demonstrations are worth, not whether learning works: {_margins_double(found)}, "
        f"and the learners the GA's demonstrations helped most with the paper's settings {least} from tuning (PPOBC "
        f"{signed(gains[PPOBC]['mean_difference'])} against PPO's {signed(gains[PPO]['mean_difference'])}), so "
        f"tuned PPO {catches} tuned PPOBC ({gains[PPO]['mean_b']:.2f} against {gains[PPOBC]['mean_b']:.2f}).",
        f'The "{LEAD}" interval, {interval(lead)}, {above}, but the report corrects its '
        f"{number_word(len(comparisons))} claims' difference tests and their {number_word(len(comparisons))} "
        f"equivalence tests as one Holm family of {number_word(len(family))} p-values, and "
        f"{p_value(lead['p_value'])} is the {ordinal_word(place)} smallest, so it is adjusted to "
        f"{p_value(lead['adjusted_p'])}: by the plan fixed before the runs, {not_one}.",
        f"BC's tuning {carried}: its settings scored {bc['mean']:.2f} on the tuning seeds over "
        f"{number_word(bc['runs'])} new runs and {gains[BC]['mean_b']:.2f} on the final seeds, the paper's BC "
        f"{gains[BC]['mean_a']:.2f}.",
        f"Preloading the replay buffer with demonstrations (DQNRB) {nothing}; tuned, it is "
        f"{-preloaded['mean_difference']:.2f} {below} DQN, with an interval, {interval(preloaded)}, that {both} "
        f"{-margin:g} (the equivalence margin) with {number_word(side)} runs a side.",
    )


def _run_share(studies: Studies) -> str:
    """How much of the tuned study's training the Q-network learners took."""
    walls = run_walls(studies, TUNED, LEARNERS)
    total = sum(sum(seconds) for seconds in walls.values())
    wide = sum(sum(walls[learner]) for learner in Q_NETWORK_LEARNERS)
    most = _borne_out("most of the training", wide / total > 0.5)
    return paragraph(
        f"The wide {_names(Q_NETWORK_LEARNERS)} Q-networks the studies chose are {most}: {wide:,.0f} of the "
        f"{total:,.0f} s the runs took, summed:"
    )


GAIN_SOURCE = f"the compare of results/{PAPER_SETTINGS} and results/{TUNED} (the gain table)"
FINDINGS_SOURCE = f"the findings table's reports of results/{TUNED}, results/{REFERENCE} and results/{PAPER_SETTINGS}"

TEXTS = (
    PageText("question-7-answer", (REFERENCE, PAPER_SETTINGS, TUNED), f"{GAIN_SOURCE} and {FINDINGS_SOURCE}", _answer),
    PageText(
        "question-7-changed-findings",
        (REFERENCE, TUNED),
        f"the verdicts of the findings table's reports of results/{TUNED} and results/{REFERENCE}",
        _changed_findings,
    ),
    PageText(
        "question-7-index-answer",
        (REFERENCE, PAPER_SETTINGS, TUNED),
        f"{GAIN_SOURCE} and {FINDINGS_SOURCE}",
        _index_answer,
    ),
    PageText(
        "question-7-lead-before-tuning",
        (REFERENCE,),
        f'"{LEAD}" in the report of results/{REFERENCE}',
        _lead_before_tuning,
    ),
    PageText("question-7-studies-chose", (*STUDY_FOLDERS, PAPER_SETTINGS, TUNED), "the settings table", _studies_chose),
    PageText(
        "question-7-dqn-round", (), "benchmarks/results/dqn_round.json, as the performance page has it", _dqn_round
    ),
    PageText(
        "question-7-trial-figures",
        (*STUDY_FOLDERS, PAPER_SETTINGS),
        f"{TUNING_SOURCE}, and the settings table",
        _trial_figures,
    ),
    PageText("question-7-studies-cost", STUDY_FOLDERS, f"the timings in {TUNING_SOURCE}", _studies_cost),
    PageText(
        "question-7-trial-overhead",
        (),
        "benchmarks/results/tuning_overhead.json (benchmarks/bench_tuning_overhead.py)",
        _trial_overhead,
    ),
    PageText(
        "question-7-question-cost",
        (*STUDY_FOLDERS, *RERUN_FOLDERS, TUNED),
        f"the rerun table, {TUNING_SOURCE}, and wall_s of each run's metrics.json in results/{TUNED}",
        _question_cost,
    ),
    PageText(
        "question-7-tuned-study", (PAPER_SETTINGS, TUNED), f"results/{TUNED}'s config and {GAIN_SOURCE}", _tuned_study
    ),
    PageText(
        "question-7-what-changed",
        (REFERENCE, PAPER_SETTINGS, TUNED, study_folder(BC)),
        f"{GAIN_SOURCE}, {FINDINGS_SOURCE} and the tuning table",
        _what_changed,
    ),
    PageText(
        "question-7-run-share",
        (TUNED,),
        f"wall_s of each run's metrics.json in results/{TUNED} (the training-times table)",
        _run_share,
    ),
)
"""The page's sentences that quote results, written from the rows its tables show."""
