"""The `evodemo` command line."""

from __future__ import annotations

import argparse
import contextlib
import math
import os
import signal
import sys
from dataclasses import replace

from envs.settings import EvodemoError
from orchestrator.errors import UserError, environment_refusal

INTERNAL_ERROR = 3
USER_ERROR = 2
MAX_ROWS_PER_FILE = 1_000_000
"""Transitions per file of `demos compact` at most: compaction sorts each new file's rows in
memory (about 300 bytes a transition, twice over while sorting)."""


# The command line's help imports only what builds the parser: the heavy libraries (numba, torch,
# JAX, SB3, Ray, pyarrow) are imported by the handler that uses them (tests/test_cli_help.py).


def _redact(text: str) -> str:
    from orchestrator.store.files import redact

    return redact(text)


def _printable(text: str) -> str:
    from orchestrator.store.files import printable

    return printable(text)


class _Parser(argparse.ArgumentParser):
    """argparse that reports a bad argument in one line instead of usage plus error."""

    def error(self, message: str):
        raise UserError(f"{self.prog}: {message} (see '{self.prog} --help')")


def _non_negative_int(text: str) -> int:
    digits = text.strip().removeprefix("-").removeprefix("+")
    if len(digits) > 30 and digits.isdigit():  # int() of a long digit string is slow; no count is that long
        raise argparse.ArgumentTypeError(f"expected a number of at most 30 digits, got {len(digits)} digits")
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text[:40]!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"expected a non-negative number, got {value}")
    return value


def _positive_int(text: str) -> int:
    value = _non_negative_int(text)
    if value == 0:
        raise argparse.ArgumentTypeError("expected a number of at least 1, got 0")
    return value


def _count(maximum: int, minimum: int = 1):
    """An argument type: a whole number in minimum..maximum, refused in the settings' words
    ('must be at most N, got M') before anything is built from it."""

    def count(text: str) -> int:
        digits = text.strip().removeprefix("+")
        if digits.isdigit() and len(digits) > len(str(maximum)):  # refused before int() converts it
            raise argparse.ArgumentTypeError(f"must be at most {maximum}, got a number of {len(digits)} digits")
        value = _non_negative_int(text) if minimum == 0 else _positive_int(text)
        if value > maximum:
            raise argparse.ArgumentTypeError(f"must be at most {maximum}, got {value}")
        return value

    count.__name__ = f"number in {minimum}..{maximum}"
    return count


def _seed(text: str) -> int:
    from orchestrator.seeds import MAX_SEED

    return _count(MAX_SEED, minimum=0)(text)


def _finite_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text[:40]!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"expected a finite number, got {text[:40]!r}")
    return value


def _workers(text: str) -> int:
    # A local Ray runs one worker process per CPU it is given: more than the machine has only
    # adds processes that compete for the same cores (and their memory).
    cpus = os.cpu_count() or 1
    value = _positive_int(text)
    if value > cpus:
        raise argparse.ArgumentTypeError(f"must be at most {cpus} (the CPUs of this machine), got {value}")
    return value


def _add_env_commands(commands) -> None:
    from orchestrator.limits import MAX_HORIZON

    env = commands.add_parser("env", help="run and plot single episodes of the sorting plant")
    env_commands = env.add_subparsers(dest="env_command", required=True, parser_class=_Parser)
    for name, helptext in (("rollout", "print one episode step by step"), ("plot", "draw one episode")):
        sub = env_commands.add_parser(name, help=helptext)
        sub.add_argument("--seed", type=_seed, required=True, help="scenario seed, a whole number (e.g. 10108)")
        sub.add_argument("--policy", choices=["rule-based", "random"], default="rule-based")
        sub.add_argument("--policy-seed", type=_seed, default=0, help="seed of the random policy")
        sub.add_argument(
            "--steps",
            type=_count(MAX_HORIZON),
            default=100,
            help=f"episode length (default 100, at most {MAX_HORIZON})",
        )
        if name == "plot":
            sub.add_argument("-o", "--output", required=True, help="image file to write (.png, .svg, .pdf)")
        sub.set_defaults(handler=_env_rollout if name == "rollout" else _env_plot)


def _env_rollout(args) -> int:
    import numpy as np

    from envs.params import PlantParams
    from workloads.baselines import make_baseline
    from workloads.evaluation.episodes import play

    episode = play(make_baseline(args.policy, args.policy_seed), args.seed, steps=args.steps)
    thresholds = np.asarray(PlantParams().thresholds)
    print(f"scenario {args.seed}, policy {args.policy}, {args.steps} steps")
    print(f"{'step':>4} {'mode':>4} {'input A  B  C  D':>17} {'reward':>7}  purity A    B    C    D")
    for t in range(args.steps):
        batch = np.rint(episode.observations[t + 1, 0:4] * 1000).astype(int)
        purities = np.round(episode.observations[t + 1, 20:24] + thresholds, 2)
        print(
            f"{t + 1:>4} {episode.actions[t]:>4}   {batch[0]:>3} {batch[1]:>3} {batch[2]:>3} {batch[3]:>3}"
            f" {episode.rewards[t]:>7.2f}  " + " ".join(f"{p:.2f}" for p in purities)
        )
    print(f"return {episode.episode_return:.2f}")
    return 0


def _env_plot(args) -> int:
    from workloads.baselines import make_baseline
    from workloads.evaluation.episodes import play, replay_trace
    from workloads.evaluation.figures import episode_figure, save_figure_as

    _check_output_file(args.output, "-o", figure=True)
    episode = play(make_baseline(args.policy, args.policy_seed), args.seed, steps=args.steps)
    observations, trace = replay_trace(args.seed, episode.actions)
    figure = episode_figure(
        observations, trace, episode.rewards, episode.actions, title=f"scenario {args.seed}, {args.policy}"
    )
    save_figure_as(figure, args.output)
    print(f"wrote {args.output} (return {episode.episode_return:.2f})")
    return 0


def _check_output_file(path: str | None, option: str, figure: bool = False) -> None:
    """UserError, before any work, when a file this command is to write cannot be written
    there: its directory is missing or is a file, or the path is a directory; for a `figure`,
    also when its suffix names no format matplotlib writes."""
    if path is None:
        return
    from pathlib import Path

    target = Path(path)
    if target.is_dir():
        raise UserError(f"{option}: cannot write {path!r}: it is a directory; give a file name")
    parent = target.parent
    if not parent.is_dir():
        reason = "is a file" if parent.exists() else "does not exist"
        raise UserError(
            f"{option}: cannot write {path!r}: the directory {str(parent)!r} {reason}; create it or give another path"
        )
    if figure:
        from matplotlib.figure import Figure

        formats = Figure().canvas.get_supported_filetypes()
        if target.suffix.lower().removeprefix(".") not in formats:
            raise UserError(
                f"{option}: cannot write a figure to {path!r}: end its name with the format, e.g. .png, .svg or "
                f".pdf (matplotlib writes {', '.join(sorted(formats))})"
            )


def _seed_spec(text: str):
    from orchestrator.seeds import parse_seeds

    try:
        return parse_seeds(text, "--seeds")
    except ValueError as error:
        raise argparse.ArgumentTypeError(str(error).removeprefix("--seeds: ")) from None


def _add_config_option(parser) -> None:
    parser.add_argument(
        "--config",
        action="append",
        required=True,
        metavar="YAML",
        help="experiment config, a YAML file such as configs/quick.yaml; give several to merge them (later files "
        "override earlier ones)",
    )


def _add_cluster_options(parser) -> None:
    parser.add_argument(
        "--address", help="Ray cluster to join: the HOST:PORT of its head, or 'auto' for the one this machine is in"
    )
    parser.add_argument(
        "--workers", type=_workers, help="CPUs of the local Ray started without --address (at most this machine's)"
    )
    parser.add_argument("--no-ray", action="store_true", help="run serially in this process (for debugging)")


_RESULTS_REMEDY = "give a run directory (runs/<name>) or a results folder (e.g. results/quick)"
# Options that name something to read, by argparse dest: how the message names it, what to do.
_INPUTS = {
    "store": ("--store", "generate demonstrations first (evodemo demos generate), or give an existing store"),
    "models": ("--models", "give a directory of trained learners, e.g. runs/quick/models"),
    "from_results": ("--from", "give a results folder of this study, e.g. results/quick"),
    "run_dir": ("RUN_DIR", _RESULTS_REMEDY),
    "run_a": ("RUN_A", _RESULTS_REMEDY),
    "run_b": ("RUN_B", _RESULTS_REMEDY),
    "tuned": ("--tuned", "give the best.yaml of a GA study (evodemo tune ga)"),
}


def _check_inputs(args, *dests: str) -> None:
    """UserError, before any work, naming the first of these options whose local path does not
    exist, with the existing name it is closest to where one is close (a mistyped folder)."""
    for dest in dests:
        value = getattr(args, dest, None)
        if value:
            label, remedy = _INPUTS[dest]
            _check_exists(value, f"{label}: {value!r}", remedy)


def _check_exists(path: str, what: str, remedy: str) -> None:
    """UserError '<what> does not exist (did you mean ...?); <remedy>' for a missing local path;
    a URI (scheme://) is left to the store or run directory that opens it."""
    if "://" in path or os.path.exists(path):
        return
    nearest = _nearest_existing(path)
    hint = f" (did you mean {nearest!r}?)" if nearest else ""
    raise UserError(f"{what} does not exist{hint}; {remedy}")


def _nearest_existing(path: str) -> str | None:
    """The existing path closest to `path`, each missing part replaced by the most similar name
    beside it (difflib), or None when a part has no name close to it."""
    import difflib
    import itertools
    from pathlib import Path

    target = Path(path)
    found = Path(target.anchor) if target.is_absolute() else Path()
    for part in target.parts[1:] if target.is_absolute() else target.parts:
        if not (found / part).exists():
            if not found.is_dir() or part in (".", ".."):
                return None
            with os.scandir(found) as entries:  # at most 10,000 names: a huge folder is not searched whole
                names = [entry.name for entry in itertools.islice(entries, 10_000)]
            close = difflib.get_close_matches(part, names, n=1, cutoff=0.6)
            if not close:
                return None
            part = close[0]
        found = found / part
    return str(found)


def _load_config(args):
    from orchestrator.config import load_config

    for path in args.config:
        _check_exists(path, f"config file {path!r}", "give a YAML config, e.g. configs/quick.yaml")
    config = load_config(args.config)
    if getattr(args, "backend", None) is not None:
        config = replace(config, train=replace(config.train, backend=args.backend))
    return config


def _add_backend_option(parser) -> None:
    from workloads.learners import registry

    backends = [registry.backend(name) for name in registry.backend_names()]
    parser.add_argument(
        "--backend",
        choices=[backend.name for backend in backends],
        help="train the learners that have it on this backend (overrides train.backend): "
        + "; ".join(f"{backend.name}, {backend.summary}" for backend in backends),
    )


def _store_location(args, config) -> str:
    return args.store or config.demos.store or f"runs/{config.name}/demos"


def _add_demo_commands(commands) -> None:
    demos = commands.add_parser("demos", help="generate, query and summarise GA demonstrations")
    sub = demos.add_subparsers(dest="demos_command", required=True, parser_class=_Parser)

    generate = sub.add_parser("generate", help="run the GA on scenario seeds and store the demonstrations")
    _add_config_option(generate)
    generate.add_argument("--seeds", type=_seed_spec, help="seeds like 10108-10347 or 1,5,9-12 (default: demo_seeds)")
    generate.add_argument("--store", help="store path or URI (default: demos.store, else runs/<name>/demos)")
    _add_cluster_options(generate)
    generate.set_defaults(handler=_demos_generate)

    query = sub.add_parser("query", help="print or export stored demonstrations")
    query.add_argument("--store", required=True, help="a demonstration store: a directory or an object-storage URI")
    query.add_argument("--table", choices=["episodes", "transitions"], default="episodes")
    query.add_argument("--seeds", type=_seed_spec, help="only these scenario seeds")
    query.add_argument("--min-margin", type=_finite_float, help="only demonstrations at least this much better than RB")
    query.add_argument("--accepted", action="store_true", help="only accepted episodes")
    query.add_argument(
        "--columns", help="comma-separated columns of the table to show, e.g. seed,ga_return,margin (default: all)"
    )
    query.add_argument("--format", choices=["table", "csv", "parquet"], default="table")
    query.add_argument("-o", "--output", help="file to write (required for parquet)")
    query.set_defaults(handler=_demos_query)

    verify = sub.add_parser("verify", help="check every file of a store; --repair moves bad files aside")
    verify.add_argument("--store", required=True, help="a demonstration store: a directory or an object-storage URI")
    verify.add_argument("--repair", action="store_true", help="move damaged and orphaned files to STORE/_quarantine")
    verify.set_defaults(handler=_demos_verify)

    compact = sub.add_parser("compact", help="rewrite many small parts as few large ones")
    compact.add_argument("--store", required=True, help="a demonstration store: a directory or an object-storage URI")
    compact.add_argument(
        "--rows-per-file",
        type=_count(MAX_ROWS_PER_FILE),
        default=250_000,
        help=f"transitions per file (default 250000, at most {MAX_ROWS_PER_FILE})",
    )
    compact.set_defaults(handler=_demos_compact)

    export = sub.add_parser("export", help="write the accepted demonstrations as a Minari dataset")
    export.add_argument("--store", required=True, help="a demonstration store: a directory or an object-storage URI")
    export.add_argument("--format", choices=["minari"], default="minari", help="dataset format (minari 0.5, Arrow)")
    export.add_argument(
        "--dataset-id", required=True, help="Minari id NAMESPACE/NAME-vN, e.g. sortingplant/ga-paper-v0"
    )
    export.add_argument("--seeds", type=_seed_spec, help="only these scenario seeds")
    export.add_argument("--settings-id", help="demonstration settings id (needed when the store holds several)")
    export.add_argument(
        "--min-margin", type=_finite_float, help="only demonstrations at least this much better than RB"
    )
    export.add_argument("--minari-root", help="datasets directory (default: MINARI_DATASETS_PATH, else ~/.minari)")
    export.add_argument("--overwrite", action="store_true", help="replace a dataset of the same id")
    export.set_defaults(handler=_demos_export)

    summary = sub.add_parser("summary", help="seeds tried and accepted, mean returns and margin")
    summary.add_argument("--store", required=True, help="a demonstration store: a directory or an object-storage URI")
    summary.add_argument("--json", action="store_true", help="print JSON")
    summary.set_defaults(handler=_demos_summary)


def _demos_generate(args) -> int:
    from orchestrator.demo_sweep import generate
    from orchestrator.store import DemoStore

    config = _load_config(args)
    location = _store_location(args, config)
    # Join a cluster before the store is created, so that a join that fails leaves no empty
    # store behind (the sweep then uses this session; a local Ray is started only when needed).
    if args.address and not args.no_ray:
        from orchestrator.ray_session import ray_session

        session = ray_session(args.address, args.workers)
    else:
        session = contextlib.nullcontext()
    with session:
        store = DemoStore(location, create=True)
        report = generate(
            config, store, args.seeds, address=args.address, workers=args.workers, use_ray=not args.no_ray
        )
    print(
        f"{report.requested} seeds requested: {report.skipped} already stored, {report.written} written now "
        f"({report.accepted} accepted), {len(report.failed)} failed, {report.wall_s:.1f} s; "
        f"store {_printable(location)}"
    )
    for seed, error in sorted(report.failed.items()):
        print(f"  seed {seed} failed: {_redact(error)}", file=sys.stderr)
    return 1 if report.failed else 0


def _demos_query(args) -> int:
    from orchestrator.store import DemoStore, episode_filter

    _check_output_file(args.output, "-o")
    columns = [c.strip() for c in args.columns.split(",")] if args.columns else None
    if columns is not None:
        repeated = sorted({c for c in columns if columns.count(c) > 1})
        if repeated or "" in columns:
            what = f"{repeated[0]!r} is given twice" if repeated else "an empty column name is given"
            raise UserError(f"--columns {args.columns!r}: {what}; name each column once")
    _check_inputs(args, "store")
    store = DemoStore(args.store)
    if args.table == "transitions":
        table = store.transitions(seeds=args.seeds, min_margin=args.min_margin, columns=columns)
    else:
        expression = episode_filter(args.seeds, args.min_margin, accepted=args.accepted)
        default = ["seed", "ga_return", "rule_based_return", "random_return", "margin", "accepted"]
        table = store.episodes(expression, columns=columns or default).sort_by("seed")
    if args.format == "parquet":
        if not args.output:
            raise UserError("evodemo demos query: --format parquet needs -o FILE")
        import pyarrow.parquet as pq

        pq.write_table(table, args.output)
        print(f"wrote {table.num_rows} rows to {args.output}")
        return 0
    frame = table.to_pandas()
    text = frame.to_csv(index=False) if args.format == "csv" else frame.to_string(index=False)
    if args.output:
        with open(args.output, "w") as handle:
            handle.write(text)
        print(f"wrote {table.num_rows} rows to {args.output}")
    else:
        print(text)
    return 0


def _demos_verify(args) -> int:
    from orchestrator.store import DemoStore, maintenance

    _check_inputs(args, "store")
    store = DemoStore(args.store)
    problems = maintenance.verify(store)
    if not problems:
        print(f"store {_printable(args.store)}: every file is complete and readable")
        return 0
    for problem in problems:
        print(f"{problem['file']}: {problem['problem']} (repair: {problem['repair']})")
    if args.repair:
        for source, target in maintenance.repair(store, problems):
            print(f"moved {source} -> {target}")
        remaining = [p for p in maintenance.verify(store) if p["repair"] == "move aside"]
        print(f"{len(problems) - len(remaining)} problem(s) repaired; nothing was deleted")
        return 1 if remaining else 0
    print(f"{len(problems)} problem(s); rerun with --repair to move the bad files aside (nothing is deleted)")
    return 1


def _demos_compact(args) -> int:
    from orchestrator.store import DemoStore, maintenance

    _check_inputs(args, "store")
    outcome = maintenance.compact(DemoStore(args.store), args.rows_per_file)
    print(
        f"{outcome['files_before']} files rewritten as {outcome['files_after']}; "
        f"the old files are in {outcome['moved_to']} (delete them when you no longer need them)"
    )
    return 0


def _demos_export(args) -> int:
    from orchestrator.minari_export import export_minari
    from orchestrator.store import DemoStore

    outcome = export_minari(
        DemoStore(args.store),
        args.dataset_id,
        seeds=args.seeds,
        settings_id=args.settings_id,
        min_margin=args.min_margin,
        root=args.minari_root,
        overwrite=args.overwrite,
    )
    print(
        f"wrote Minari dataset {outcome['dataset_id']}: {outcome['episodes']} episodes, {outcome['steps']} steps "
        f"(settings id {outcome['settings_id']}) -> {outcome['path']}"
    )
    return 0


def _demos_summary(args) -> int:
    import json

    from orchestrator.store import DemoStore

    _check_inputs(args, "store")
    summary = DemoStore(args.store).summary()
    if args.json:
        print(json.dumps(summary, indent=2))
        return 0
    for key, value in summary.items():
        print(f"{key:>24}: {value:.3f}" if isinstance(value, float) else f"{key:>24}: {value}")
    return 0


def _add_search_commands(commands) -> None:
    from orchestrator.limits import MAX_HORIZON

    search = commands.add_parser("search", help="plan the best action sequence of one scenario")
    sub = search.add_subparsers(dest="search_command", required=True, parser_class=_Parser)
    exhaustive = sub.add_parser("exhaustive", help="exact optimum by depth-first search (short horizons)")
    exhaustive.add_argument("--seed", type=_seed, required=True, help="scenario seed, a whole number (e.g. 10108)")
    exhaustive.add_argument("--steps", type=_positive_int, default=15, help="horizon (default 15, at most 30)")
    exhaustive.set_defaults(handler=_search_exhaustive)
    ga = sub.add_parser("ga", help="the paper's GA on one scenario")
    ga.add_argument("--seed", type=_seed, required=True, help="scenario seed, a whole number (e.g. 10108)")
    ga.add_argument(
        "--steps", type=_count(MAX_HORIZON), default=100, help=f"horizon (default 100, at most {MAX_HORIZON})"
    )
    ga.add_argument("--ga-seed", type=_seed, default=0, help="seed of the GA's generator")
    ga.add_argument("--config", action="append", metavar="YAML", help="take GA settings from these configs")
    ga.add_argument("--plot", metavar="FILE", help="write the fitness-over-generations figure")
    ga.set_defaults(handler=_search_ga)


def _print_sequence(actions, value: float, label: str) -> None:
    print(f"{label}: return {value:.2f}")
    print("sequence: " + "".join(str(int(a)) for a in actions))


def _search_exhaustive(args) -> int:
    from workloads.search.exhaustive import best_sequence

    result = best_sequence(args.seed, args.steps, progress=None)
    _print_sequence(
        result.best_actions, result.best_return, f"exhaustive optimum, scenario {args.seed}, {args.steps} steps"
    )
    print(f"{result.plant_steps} plant-steps in {result.wall_s:.3f} s")
    return 0


def _search_ga(args) -> int:
    from envs.settings import SettingError
    from workloads.search.ga import GAConfig, check_ga_budget, run_ga

    _check_output_file(args.plot, "--plot", figure=True)
    config = _load_config(args) if args.config else None
    ga_config = config.ga if config else GAConfig()
    params = config.plant if config else None
    try:
        check_ga_budget(ga_config, args.steps)
    except SettingError as error:
        raise UserError(f"evodemo search ga --steps {args.steps}: {error}; lower --steps or the GA's sizes") from None
    rule_based = None
    if ga_config.seed_with_rule_based:
        from workloads.baselines import RuleBasedPolicy
        from workloads.evaluation.episodes import play

        rule_based = play(RuleBasedPolicy(), args.seed, args.steps, params).actions
    result = run_ga(
        args.seed, ga_config, horizon=args.steps, seed=args.ga_seed, params=params, rule_based_actions=rule_based
    )
    _print_sequence(result.best_actions, result.best_return, f"GA best, scenario {args.seed}, {args.steps} steps")
    print(
        f"{result.evaluations} evaluations in {result.wall_s:.3f} s, best found in generation {result.best_generation}"
    )
    if args.plot:
        from workloads.evaluation.figures import ga_fitness_figure, save_figure_as

        save_figure_as(ga_fitness_figure(result.history, title=f"GA on scenario {args.seed}"), args.plot)
        print(f"wrote {args.plot}")
    return 0


def _add_train_command(commands) -> None:
    train = commands.add_parser("train", help="train learners from the demonstration store")
    _add_config_option(train)
    from workloads.learners import registry
    from workloads.learners.shared.train_settings import MAX_RUNS, MAX_TIMESTEPS

    train.add_argument(
        "--algo",
        default="all",
        help="a learner or a comma list of learners: "
        + "; ".join(f"{spec.name}: {spec.summary}" for spec in registry.specs())
        + "; or all (the paper's five, default)",
    )
    train.add_argument("--store", help="demonstration store (default: demos.store, else runs/<name>/demos)")
    train.add_argument(
        "--timesteps", type=_count(MAX_TIMESTEPS), help="RL budget per learner (overrides train.timesteps)"
    )
    train.add_argument(
        "--runs", type=_count(MAX_RUNS), help="independent runs per learner (overrides train.runs and learners)"
    )
    train.add_argument("--out", help="directory of the learners' run directories (default runs/<name>/models)")
    _add_backend_option(train)
    _add_cluster_options(train)
    train.set_defaults(handler=_train)


def _train(args) -> int:
    from orchestrator.run_dir import RunDir
    from orchestrator.train_runs import parse_algos, train

    config = _load_config(args)
    algos = parse_algos(args.algo)
    out = args.out or f"runs/{config.name}/models"
    report = train(
        config,
        algos,
        out,
        _store_location(args, config),
        timesteps=args.timesteps,
        runs=args.runs,
        # A config's `learners` plan counts here as in `evodemo run`; --runs overrides every count.
        runs_of=config.learners if args.runs is None else None,
        address=args.address,
        workers=args.workers,
        use_ray=not args.no_ray,
    )
    if report.skipped:
        print(f"{len(report.skipped)} run(s) already trained with these settings, skipped: {', '.join(report.skipped)}")
    for key, metrics in report.metrics.items():
        where = RunDir.named(out).child(*key.split("/"))
        print(
            f"{key:>14}: eval return {metrics.get('kept_eval_return', float('nan')):.2f} "
            f"(kept the {metrics.get('kept')} model), {metrics['wall_s']:.0f} s -> {where}"
        )
    for key, error in report.failed.items():
        print(f"{key:>14}: FAILED: {_redact(error)}", file=sys.stderr)
    print(f"training took {report.wall_s:.0f} s")
    return 1 if report.failed else 0


_DOUBTS = "its export.json names a fingerprint no row carries, or two of its run folders claim one (learner, run)"
_DOUBTS_WITH_CONFIG = (
    "a folder lacks its config.yaml, its export.json names a fingerprint no row carries, or two of its run folders "
    "claim one (learner, run)"
)


def _add_force_option(parser, reads: str, doubts: str = _DOUBTS) -> None:
    """--force: accept knowingly what the one judgement of a folder doubts (orchestrator.folder_judgement)."""
    parser.add_argument(
        "--force",
        action="store_true",
        help=f"read {reads} even when {doubts}: say on stderr, one line each, what it assumed (otherwise refused)",
    )


def _add_study_commands(commands) -> None:
    from workloads.learners.shared.train_settings import MAX_RUNS

    benchmark = commands.add_parser("benchmark", help="every agent on the held-out benchmark seeds")
    _add_config_option(benchmark)
    benchmark.add_argument(
        "--models", help="directory of trained learners (e.g. runs/quick/models); without it, the baselines and the GA"
    )
    benchmark.add_argument("--seeds", type=_seed_spec, help="benchmark seeds (default: benchmark_seeds)")
    benchmark.add_argument("--final", action="store_true", help="benchmark on the final test seeds (final_seeds)")
    benchmark.add_argument(
        "--runs", type=_count(MAX_RUNS), help="benchmark the first RUNS runs of each learner (default: all)"
    )
    benchmark.add_argument(
        "--out", help="results directory (default: RUN/benchmark when --models is RUN/models of a run directory)"
    )
    _add_force_option(benchmark, "the models directory", "two of its run folders claim one (learner, run)")
    _add_cluster_options(benchmark)
    benchmark.set_defaults(handler=_benchmark)

    run = commands.add_parser("run", help="the whole study: demonstrations, training, benchmark, report")
    _add_config_option(run)
    run.add_argument("--out", help="run directory (default runs/<name>)")
    run.add_argument(
        "--runs", type=_count(MAX_RUNS), help="independent runs per learner (overrides train.runs and learners)"
    )
    run.add_argument(
        "--final", action="store_true", help="also benchmark on the final test seeds (final_seeds), for the headline"
    )
    run.add_argument(
        "--from",
        dest="from_results",
        metavar="RESULTS",
        help="a results folder of this study (evodemo export): its runs and rows are taken over, only the others train",
    )
    _add_force_option(run, "the --from folder and the run directory", _DOUBTS_WITH_CONFIG)
    _add_backend_option(run)
    _add_cluster_options(run)
    run.set_defaults(handler=_run)

    report = commands.add_parser("report", help="rebuild report.md and report.html of a run directory")
    report.add_argument(
        "run_dir",
        metavar="RUN_DIR",
        help="a run directory (runs/<name>, of evodemo run) or a results folder (results/<study>), a path or a URI",
    )
    report.add_argument("--config", action="append", metavar="YAML", help="config (default: RUN_DIR/config.yaml)")
    _add_force_option(report, "RUN_DIR", _DOUBTS + " (a missing config.yaml: --config)")
    report.set_defaults(handler=_report)


def _benchmark(args) -> int:
    from orchestrator.benchmark_runs import run_benchmark

    _check_inputs(args, "models")
    config = _load_config(args)
    report = run_benchmark(
        config,
        args.models,
        args.out,
        args.seeds,
        runs=args.runs,
        final=args.final,
        address=args.address,
        workers=args.workers,
        use_ray=not args.no_ray,
        force=args.force,
    )
    print(
        f"{report.rows_written} rows written, {report.rows_skipped} already stored, "
        f"{report.wall_s:.0f} s -> {report.out}"
    )
    for what, error in report.failed.items():
        print(f"  {what} failed: {_redact(error)}", file=sys.stderr)
    return 1 if report.failed else 0


def _run(args) -> int:
    from orchestrator.pipeline import run_stages

    _check_inputs(args, "from_results")
    outcome = run_stages(
        _load_config(args),
        args.out,
        runs=args.runs,
        final=args.final,
        address=args.address,
        workers=args.workers,
        use_ray=not args.no_ray,
        restore_from=args.from_results,
        force=args.force,
    )
    timings = outcome["timings"]
    failures = {**outcome["demonstrations"].failed, **outcome["training"].failed, **outcome["benchmark"].failed}
    print(
        f"done in {timings['total_s']:.0f} s (demonstrations {timings['demonstrations_s']:.0f} s, training "
        f"{timings['training_s']:.0f} s, benchmark {timings['benchmark_s']:.0f} s, report {timings['report_s']:.0f} s)"
    )
    print(f"report: {outcome['report']} (and report.html beside it)")
    for what, error in failures.items():
        print(f"  {what} failed: {_redact(error)}", file=sys.stderr)
    return 1 if failures else 0


def _report(args) -> int:
    from orchestrator.pipeline import config_of_run
    from orchestrator.report import build_report

    _check_inputs(args, "run_dir")
    path = build_report(args.run_dir, config_of_run(args.run_dir, args.config), force=args.force)
    print(f"report: {path} (and report.html beside it)")
    return 0


def _tune_targets() -> list[str]:
    """What `evodemo tune` can study, as orchestrator.tuning.targets() says (the GA, then every
    tunable learner), read from the registry alone so that the help imports no tuning code."""
    from workloads.learners import registry

    return ["ga", *registry.tuning_targets()]


def _add_tune_command(commands) -> None:
    tune = commands.add_parser("tune", help="hyperparameter study with Ray Tune and Optuna")
    from orchestrator.limits import MAX_CONCURRENCY, MAX_TRIALS

    tune.add_argument("target", choices=_tune_targets(), help="what to tune: the GA or a tunable learner")
    _add_config_option(tune)
    tune.add_argument("--trials", type=_count(MAX_TRIALS), help="trials (default: tune.trials)")
    tune.add_argument("--concurrency", type=_count(MAX_CONCURRENCY), help="trials at once (default: tune.concurrency)")
    tune.add_argument("--out", help="study directory (default runs/<name>/tune-<target>)")
    tune.add_argument("--resume", action="store_true", help="continue an interrupted study in --out")
    tune.add_argument("--store", help="demonstration store, for the learners that learn from demonstrations")
    _add_backend_option(tune)
    tune.add_argument("--address", help="Ray cluster to join")
    tune.set_defaults(handler=_tune)


def _tune(args) -> int:
    from orchestrator.run_dir import RunDir
    from orchestrator.tuning import (
        check_space_limits,
        check_study_demonstrations,
        compare_ga_on_held_out,
        needs_demonstrations,
        parse_space,
        run_tuning_study,
    )
    from workloads.run_layout import BEST_SETTINGS_FILE, HELD_OUT_FILE

    config = _load_config(args)
    where = f"{' + '.join(args.config)}: tune.space"
    check_space_limits(args.target, config, parse_space(args.target, config.tune.space, where), where)
    demonstrations = None
    if needs_demonstrations(args.target):
        from orchestrator.train_runs import load_demonstrations

        demonstrations = load_demonstrations(config, _store_location(args, config))[0]
        check_study_demonstrations(args.target, config, len(demonstrations))
    out = args.out or f"runs/{config.name}/tune-{args.target}"
    summary = run_tuning_study(
        args.target,
        config,
        out,
        trials=args.trials,
        concurrency=args.concurrency,
        resume=args.resume,
        address=args.address,
        demonstrations=demonstrations,
    )
    print(f"{summary['trials']} trials {summary['statuses']}; best score {summary['best_score']:.3f}")
    print(f"best settings: {summary['best']} -> {RunDir.named(out).located(BEST_SETTINGS_FILE)}")
    if args.target == "ga":
        comparison = compare_ga_on_held_out(config, summary["best"], config.benchmark_seeds, out)
        print(
            f"held-out {comparison['seeds']} seeds at {comparison['budget']} evaluations: tuned GA "
            f"{comparison['tuned_mean']:.2f} vs paper GA {comparison['paper_mean']:.2f}, difference "
            f"{comparison['mean_difference']:.2f} [{comparison['ci_low']:.2f}, {comparison['ci_high']:.2f}] "
            f"(p={comparison['p_value']:.2g}, {comparison['verdict']}) -> {RunDir.named(out).located(HELD_OUT_FILE)}"
        )
    return 0


def _add_teachers_command(commands) -> None:
    from orchestrator.limits import MAX_HORIZON

    teachers = commands.add_parser("teachers", help="GA variants against the optimum (or a long GA run)")
    _add_config_option(teachers)
    teachers.add_argument(
        "--steps",
        type=_count(MAX_HORIZON),
        default=20,
        help=f"horizon; up to 22 the optimum is exact (at most {MAX_HORIZON})",
    )
    teachers.add_argument("--seeds", type=_seed_spec, help="scenario seeds (default: the first 50 benchmark seeds)")
    teachers.add_argument("--tuned", metavar="YAML", help="best.yaml of a GA study, compared as 'tuned'")
    teachers.add_argument("--out", help="directory for teachers-T<steps>.json and the figure")
    teachers.set_defaults(handler=_teachers)


def _teachers(args) -> int:
    from orchestrator.teacher_study import run_teachers

    _check_inputs(args, "tuned")
    outcome = run_teachers(_load_config(args), args.steps, args.seeds, args.tuned, args.out)
    print(f"{outcome['seeds']} seeds, {args.steps} steps, reference: {outcome['reference']}")
    print(f"{'teacher':>18} {'evals':>6} {'mean return':>12} {'mean gap':>9} {'median gap':>11} {'at reference':>13}")
    for row in outcome["summary"]:
        print(
            f"{row['teacher']:>18} {row['evaluations_per_seed']:>6} {row['mean_return']:>12.3f} "
            f"{row['mean_gap']:>9.3f} {row['median_gap']:>11.3f} {row['share_at_reference']:>13.0%}"
        )
    print(f"wrote {outcome['json']} and .png")
    return 0


def _add_compare_command(commands) -> None:
    from workloads.learners.shared.train_settings import MAX_RUNS

    compare = commands.add_parser("compare", help="the same agents in two run directories, paired over seeds")
    for side, example in (("a", "demonstrations from the paper's GA"), ("b", "demonstrations from the tuned GA")):
        compare.add_argument(
            f"run_{side}",
            metavar=f"RUN_{side.upper()}",
            help="a run directory (runs/<name>, of evodemo run) or a results folder (results/<study>, of evodemo "
            f"export), a path or a URI; e.g. {example}",
        )
    compare.add_argument(
        "--agents",
        help="comma-separated agents of both runs, or A:B for agent A of run_a against agent B of run_b "
        "(default: every agent in both)",
    )
    compare.add_argument(
        "--contrast",
        metavar="X-Y",
        help="comma-separated pairs of agents of both runs, e.g. dqnrb-dqn: X - Y in each run and how much "
        "run_b changes it",
    )
    compare.add_argument("--final", action="store_true", help="compare on the final test seeds")
    compare.add_argument(
        "--differ-in",
        metavar="WHAT",
        help="comma-separated: what the two runs may differ in, the condition compared (plant, seeds, "
        "demonstrations); otherwise compare refuses runs that differ in any of them, naming it",
    )
    compare.add_argument(
        "--runs",
        type=_count(MAX_RUNS),
        help="compare the first RUNS runs of each learner, e.g. 1: what one run per learner, as in the paper, "
        "would have said; agents without training runs are kept (default: all)",
    )
    _add_force_option(compare, "RUN_A and RUN_B", _DOUBTS_WITH_CONFIG)
    compare.add_argument("--json", metavar="FILE", help="also write the comparisons as JSON")
    compare.add_argument("--figure", metavar="FILE", help="also plot the agents under both runs (.png, .svg, .pdf)")
    compare.add_argument(
        "--curves-figure",
        metavar="FILE",
        help="also plot, per learner compared, its learning curves over runs under both runs on one panel",
    )
    compare.add_argument(
        "--improvement-figure",
        metavar="FILE",
        help="also plot, per agent pair, the probability that run_b's agent scores above run_a's on a seed",
    )
    compare.set_defaults(handler=_compare)


def _add_results_commands(commands) -> None:
    export = commands.add_parser(
        "export", help="write a run directory's results folder: what its statistics need, without weights"
    )
    export.add_argument(
        "run_dir", help="run directory made by evodemo run, or a tuning study's of evodemo tune (a path or a URI)"
    )
    export.add_argument("--out", required=True, help="the results folder to write (a local path, e.g. results/quick)")
    _add_force_option(export, "RUN_DIR")
    export.set_defaults(handler=_export)
    results = commands.add_parser("results", help="the study pages' tables, texts and figures, generated from results/")
    sub = results.add_subparsers(dest="results_command", required=True, parser_class=_Parser)
    tables = sub.add_parser("tables", help="regenerate the tables, texts and figures of the study pages from results/")
    tables.add_argument("--results", default="results", help="the directory of results folders (default: results)")
    tables.add_argument(
        "--check", action="store_true", help="write nothing; exit 1 naming each page table or text that differs"
    )
    tables.set_defaults(handler=_results_tables)


def _export(args) -> int:
    from orchestrator.results_export import export_results

    _check_inputs(args, "run_dir")
    outcome = export_results(args.run_dir, args.out, force=args.force)
    rows = ", ".join(f"{study} {n}" for study, n in outcome.rows.items() if n)
    print(
        f"exported {args.run_dir} -> {outcome.out}: {len(outcome.files)} files, {outcome.total_bytes / 1e6:.2f} MB "
        f"(result rows: {rows or 'none'}), {outcome.wall_s:.1f} s"
    )
    return 0


def _results_tables(args) -> int:
    from orchestrator.results_pages import check_pages, write_pages

    if args.check:
        differing, skipped = check_pages(args.results)
        for name, need in skipped:
            print(f"skipped {name}: needs {need}")
        for where in differing:
            print(f"differs: {where}", file=sys.stderr)
        return 1 if differing else 0
    outcome = write_pages(args.results)
    for name, need in outcome.skipped:
        print(f"skipped {name}: needs {need}")
    for line in outcome.written:
        print(f"wrote {line}")
    return 0


def _contrasts(text: str | None) -> list[tuple[str, str]]:
    """'x-y,u-v' as [(x, y), (u, v)]; UserError naming --contrast otherwise."""
    from orchestrator.errors import UserError

    pairs = []
    for entry in (text or "").split(",") if text is not None else []:
        x, dash, y = entry.strip().partition("-")
        if not dash or not x or not y or "-" in y:
            raise UserError(f"--contrast: {entry.strip()!r} is not two agents X-Y (e.g. dqnrb-dqn)")
        pairs.append((x, y))
    return pairs


def _aligned(header: list[str], rows: list[list[str]], words: tuple[int, ...] = (0,)) -> str:
    """A plain-text table: each column as wide as its widest cell, the columns of `words` (names,
    verdicts) left-aligned and the others (numbers) right-aligned, two spaces between columns."""
    widths = [max(len(line[k]) for line in (header, *rows)) for k in range(len(header))]

    def line(cells: list[str]) -> str:
        pairs = enumerate(zip(cells, widths, strict=True))
        return "  ".join(cell.ljust(w) if k in words else cell.rjust(w) for k, (cell, w) in pairs).rstrip()

    return "\n".join([line(header), *(line(row) for row in rows)])


def _agents_table(rows: list[dict]) -> tuple[list[str], list[list[str]]]:
    """compare's table of agents: means in a and b, b - a with its CI, Holm p, verdict, runs, seeds, P(b > a)."""
    header = ["agent", "mean a", "mean b", "b - a", "95 % CI", "Holm p", "b > a", "runs a, b", "seeds", "P(b > a)"]
    header.append("95 % CI")  # of P(b > a)
    cells = [
        [
            row["agent"],
            f"{row['mean_a']:.2f}",
            f"{row['mean_b']:.2f}",
            f"{row['mean_difference']:+.2f}",
            f"[{row['ci_low']:.2f}, {row['ci_high']:.2f}]",
            f"{row['adjusted_p']:.2g}",
            row["verdict"],
            f"{row['runs_a']}, {row['runs_b']}",
            str(row["n"]),
            f"{row['probability_b_above_a']:.2f}",
            f"[{row['probability_ci_low']:.2f}, {row['probability_ci_high']:.2f}]",
        ]
        for row in rows
    ]
    return header, cells


def _contrasts_table(rows: list[dict]) -> tuple[list[str], list[list[str]]]:
    """compare's table of contrasts: X - Y in a run, its CI, Holm p, verdict, seeds."""
    header = ["contrast", "in", "X - Y", "95 % CI", "Holm p", "> 0", "seeds"]
    cells = [
        [
            row["contrast"],
            row["in"],
            f"{row['mean_difference']:+.2f}",
            f"[{row['ci_low']:.2f}, {row['ci_high']:.2f}]",
            f"{row['adjusted_p']:.2g}",
            row["verdict"],
            str(row["n"]),
        ]
        for row in rows
    ]
    return header, cells


def _compare(args) -> int:
    import json

    from orchestrator.comparison import compare_runs

    _check_output_file(args.json, "--json")
    _check_output_file(args.figure, "--figure", figure=True)
    _check_output_file(args.improvement_figure, "--improvement-figure", figure=True)
    _check_output_file(args.curves_figure, "--curves-figure", figure=True)
    _check_inputs(args, "run_a", "run_b")
    agents = [a.strip() for a in args.agents.split(",")] if args.agents else None
    contrasts = _contrasts(args.contrast)
    differ_in = tuple(w.strip() for w in args.differ_in.split(",") if w.strip()) if args.differ_in else ()
    options = {"contrasts": contrasts, "final": args.final, "differ_in": differ_in, "runs": args.runs}
    options["force"] = args.force
    result = compare_runs(args.run_a, args.run_b, agents, **options)
    seeds = "final seeds" if args.final else "benchmark seeds"
    over = f"the first {args.runs} run(s) of each learner" if args.runs else "runs"
    print(f"b - a per agent over the {seeds} both benchmarked, over {over} (a = {args.run_a}, b = {args.run_b})")
    print(_aligned(*_agents_table(result["agents"]), words=(0, 6)))
    if result["contrasts"]:
        print()
        print(_aligned(*_contrasts_table(result["contrasts"]), words=(0, 1, 5)))
    for note in result["numerics"]:
        print(
            f"{note['agent']:>10}: trained under {' and '.join(note['a'])} numerics in a, {' and '.join(note['b'])} "
            "in b; a run's policy repeats only under the numerics and, if native, the machine that trained it "
            "(docs/reproducibility.md)"
        )
    if args.json:
        with open(args.json, "w") as handle:
            json.dump(result, handle, indent=2)
    if args.figure or args.improvement_figure or args.curves_figure:
        from orchestrator.comparison import comparison_figure, curves_figure, improvement_figure
        from workloads.evaluation.figures import save_figure_as

        drawn = ((args.figure, comparison_figure), (args.improvement_figure, improvement_figure))
        for path, draw in (*drawn, (args.curves_figure, curves_figure)):
            if path:
                save_figure_as(draw(result, args.run_a, args.run_b), path)
                print(f"wrote {path}")
    return 0


def _add_config_commands(commands) -> None:
    config = commands.add_parser("config", help="describe the experiment config")
    sub = config.add_subparsers(dest="config_command", required=True, parser_class=_Parser)
    schema = sub.add_parser("schema", help="print the JSON Schema of a config file (for YAML editors)")
    schema.add_argument("-o", "--output", help="write it to this file instead of printing it")
    schema.set_defaults(handler=_config_schema)
    tuned = sub.add_parser(
        "tuned", help="print the learner_settings that train each learner with what its tuning study chose"
    )
    tuned.add_argument("studies", nargs="+", metavar="LEARNER=STUDY", help="a learner and its tuning study's folder")
    tuned.set_defaults(handler=_config_tuned)


def _config_schema(args) -> int:
    import json

    from orchestrator.config_schema import config_schema

    _check_output_file(args.output, "-o")
    text = json.dumps(config_schema(), indent=2) + "\n"
    if args.output is None:
        sys.stdout.write(text)
        return 0
    from pathlib import Path

    Path(args.output).write_text(text)
    print(f"wrote {args.output}")
    return 0


def _config_tuned(args) -> int:
    import yaml

    from orchestrator.errors import UserError
    from orchestrator.tuning import tuned_learner_settings

    studies = {}
    for item in args.studies:
        learner, _, place = item.partition("=")
        if not learner or not place:
            raise UserError(f"{item!r}: give a learner and its study as LEARNER=STUDY, e.g. ppo=runs/q7/tune-ppo")
        studies[learner] = place
    settings, origins = tuned_learner_settings(studies)
    header = "".join(f"# {line}\n" for line in ["learner_settings from (evodemo config tuned):", *origins])
    sys.stdout.write(header + yaml.safe_dump({"learner_settings": settings}, sort_keys=False))
    return 0


# What each command does, in a paragraph, and an example: the help's description and epilog
# (and the command line's reference page, orchestrator.docs_reference).
_ABOUT = {
    "env": (
        "Play one episode of the sorting plant with a baseline policy, to see what the plant does "
        "step by step or as a figure. Needs no config and no store.",
        "evodemo env rollout --seed 10108 --steps 20",
    ),
    "env rollout": (
        "Play one episode of the scenario SEED with the rule-based or the random policy and print, per step, "
        "the sensor mode chosen, the batch of material that came in, the reward and the purity of containers "
        "A to D, then the return.",
        "evodemo env rollout --seed 10108 --policy random --steps 20",
    ),
    "env plot": (
        "Play one episode like `env rollout` and draw it, the plant's state, the sensor modes and the rewards "
        "over the steps, into an image file (.png, .svg or .pdf).",
        "evodemo env plot --seed 10108 -o episode.png",
    ),
    "demos": (
        "The demonstration store: a directory of Parquet tables (episodes, transitions) that the GA fills and "
        "the learners read. Generate it, query it, check and repair it, compact it, export it to Minari.",
        "evodemo demos generate --config configs/quick.yaml",
    ),
    "demos generate": (
        "Run the paper's GA on each scenario seed (demo_seeds, or --seeds), with the rule-based and random "
        "baselines beside it, and store every episode and the accepted demonstrations' transitions. Seeds "
        "already stored are skipped, so an interrupted run continues; the seeds run on Ray unless --no-ray.",
        "evodemo demos generate --config configs/quick.yaml --store runs/quick/demos",
    ),
    "demos query": (
        "Print the rows of a store's episodes or transitions table, filtered by seeds, margin or acceptance, "
        "as a table or CSV, or write them as a Parquet file.",
        "evodemo demos query --store runs/quick/demos --accepted --columns seed,ga_return,margin",
    ),
    "demos verify": (
        "Read every file of a store and say which are damaged, unreadable or orphaned; with --repair, move those "
        "files to STORE/_quarantine so that the store reads again (rerun demos generate to fill the gaps).",
        "evodemo demos verify --store runs/quick/demos",
    ),
    "demos compact": (
        "Rewrite a store's many small part files (one per task that wrote) as few large ones, "
        "so that reading it opens fewer files.",
        "evodemo demos compact --store runs/quick/demos",
    ),
    "demos export": (
        "Write a store's accepted demonstrations as a Minari dataset (minari 0.5, Arrow files), one episode per "
        "scenario seed, for libraries that read Minari.",
        "evodemo demos export --store runs/quick/demos --dataset-id sortingplant/ga-quick-v0",
    ),
    "demos summary": (
        "Count the seeds a store tried and accepted and print the mean returns of the GA, rule-based and random "
        "agents and the mean margin; --json prints them as JSON.",
        "evodemo demos summary --store runs/quick/demos",
    ),
    "search": (
        "Plan the best action sequence of one scenario with oracle knowledge of it: the exact optimum by "
        "exhaustive search for short horizons, or the paper's GA.",
        "evodemo search ga --seed 10108",
    ),
    "search exhaustive": (
        "Find the exact best sequence of sensor modes of one scenario over a short horizon by depth-first "
        "search, and print it with its return.",
        "evodemo search exhaustive --seed 10108 --steps 12",
    ),
    "search ga": (
        "Run the paper's GA on one scenario (its settings from --config, else the paper's) and print the best "
        "sequence, its return, the evaluations it took and when it was found; --plot draws fitness over "
        "generations.",
        "evodemo search ga --seed 10108 --plot fitness.png",
    ),
    "train": (
        "Train learners (--algo) from the demonstration store, each as independent runs (train.runs), into "
        "runs/<name>/models/<learner>/run-<k>/. Finished runs are kept and skipped, so a rerun continues.",
        "evodemo train --config configs/quick.yaml --algo bc,ppobc --runs 1",
    ),
    "benchmark": (
        "Play every agent (the baselines, the GA, and each run of each trained learner in --models) on the "
        "held-out benchmark seeds, or on the final seeds with --final, and store one row per agent, run and seed.",
        "evodemo benchmark --config configs/quick.yaml --models runs/quick/models",
    ),
    "run": (
        "The whole study of a config: demonstrations, training of every learner's runs, the benchmark and the "
        "report, into runs/<name>/. Each stage skips finished work, so an interrupted run continues.",
        "evodemo run --config configs/quick.yaml",
    ),
    "report": (
        "Rebuild report.md, report.html and the figures of a run directory, or of a results folder, from its "
        "benchmark results and learning curves; no model is loaded and nothing is trained.",
        "evodemo report results/quick",
    ),
    "tune": (
        "A hyperparameter study of the GA or of a tunable learner with Ray Tune and Optuna over the search space "
        "of tune.space, on the tuning seeds; writes the trials and best.yaml, the best settings as a config.",
        "evodemo tune ga --config configs/quick.yaml --config configs/tune-ga-quick.yaml",
    ),
    "teachers": (
        "Compare GA variants (and a tuned GA) as teachers: the return each plans on a set of scenarios against "
        "the exact optimum (short horizons) or a long GA run; writes teachers-T<steps>.json and a figure.",
        "evodemo teachers --config configs/quick.yaml --steps 15 --seeds 1-5",
    ),
    "compare": (
        "Pair the same agents of two run directories or results folders over the seeds both benchmarked and "
        "over their runs: each agent's mean in both, the difference b - a with its bootstrap CI and Holm-adjusted "
        "p, a verdict, and the probability that b scores above a on a seed. Prints a table; --json writes it all.",
        "evodemo compare results/paper-runs results/paper-runs-jax --agents dqn,ppo --final",
    ),
    "export": (
        "Write what a run directory's statistics need (config, benchmark results, every run's metrics and "
        "learning curve, the demonstrations' fingerprint), without weights, as a results folder that report and "
        "compare read offline.",
        "evodemo export runs/quick --out results/my-quick",
    ),
    "results": (
        "The study pages' tables, texts and figures (docs/results/, the README), generated from the results folders "
        "under results/.",
        "evodemo results tables --check",
    ),
    "results tables": (
        "Regenerate every table, text and figure of the study pages from the results folders, or with --check "
        "write nothing and name each table or text that differs from what the folders give.",
        "evodemo results tables --check",
    ),
    "config": (
        "Describe the experiment config: its JSON Schema, for editors that check YAML as it is typed, and the "
        "learner_settings that train each learner with what its tuning study chose.",
        "evodemo config schema -o evodemo.schema.json",
    ),
    "config tuned": (
        "Read the best.yaml of each finished `evodemo tune` study named (LEARNER=STUDY) and print a config "
        "fragment, learner_settings, that a study merges after its own config: each learner then trains with "
        "its own study's settings, also where two learners read one settings section (ppo and ppobc).",
        "evodemo config tuned ppo=runs/q7/tune-ppo ppobc=runs/q7/tune-ppobc > runs/q7/tuned-settings.yaml",
    ),
    "config schema": (
        "Print the JSON Schema (draft 7) of a config file: every section and field, its type, bounds, default "
        "and description.",
        "evodemo config schema -o evodemo.schema.json",
    ),
}


class _HelpFormatter(argparse.HelpFormatter):
    """argparse's formatter, but an epilog of examples keeps its lines (a command to copy stays whole)."""

    def _fill_text(self, text: str, width: int, indent: str) -> str:
        if text.startswith("example"):
            return "".join(indent + line for line in text.splitlines(keepends=True))
        return super()._fill_text(text, width, indent)


def _describe(parser: argparse.ArgumentParser, path: tuple[str, ...] = ()) -> None:
    """Give every subcommand of `parser` its paragraph of _ABOUT as description and its example as epilog."""
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                description, example = _ABOUT[" ".join((*path, name))]
                sub.description = description
                sub.epilog = f"example:\n  {example}"
                sub.formatter_class = _HelpFormatter
                _describe(sub, (*path, name))


def command_paths(parser: argparse.ArgumentParser, prefix: tuple[str, ...] = ()) -> list[tuple[str, ...]]:
    """The command itself and every (nested) subcommand of `parser`, as the words before --help."""
    paths = [prefix]
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                paths += command_paths(sub, (*prefix, name))
    return paths


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="evodemo",
        description="GA demonstrations for RL on the sorting plant, at any scale.",
        epilog="examples:\n  evodemo run --config configs/quick.yaml\n  evodemo compare results/paper-runs "
        "results/paper-runs-jax --agents dqn,ppo --final",
        formatter_class=_HelpFormatter,
    )
    commands = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    _add_env_commands(commands)
    _add_demo_commands(commands)
    _add_search_commands(commands)
    _add_train_command(commands)
    _add_study_commands(commands)
    _add_tune_command(commands)
    _add_teachers_command(commands)
    _add_compare_command(commands)
    _add_results_commands(commands)
    _add_config_commands(commands)
    _describe(parser)
    return parser


# The options that name where each command writes, by (sub)command name.
_WRITES_TO = {
    "generate": ("store",),
    "verify": ("store",),
    "compact": ("store",),
    "export": ("minari_root", "out"),
    "query": ("output",),
    "plot": ("output",),
    "ga": ("plot",),
    "train": ("out",),
    "benchmark": ("out", "models"),
    "run": ("out",),
    "tune": ("out",),
    "teachers": ("out",),
    "report": ("run_dir",),
    "compare": ("json", "figure", "improvement_figure", "curves_figure"),
    "schema": ("output",),
}


# Options that name a file, a directory or a URI, by their argparse dest.
_LOCATION_OPTIONS = {
    "store": "--store",
    "out": "--out",
    "models": "--models",
    "output": "-o",
    "minari_root": "--minari-root",
    "json": "--json",
    "figure": "--figure",
    "improvement_figure": "--improvement-figure",
    "plot": "--plot",
    "tuned": "--tuned",
    "run_dir": "RUN_DIR",
    "from_results": "--from",
    "run_a": "RUN_A",
    "run_b": "RUN_B",
}


def _refuse_empty_locations(args) -> None:
    """UserError for a location given as empty text: taken for 'not given', it would send the
    command to its default location (`run --out ''` would start the study in runs/<name>)."""
    for dest, option in _LOCATION_OPTIONS.items():
        value = getattr(args, dest, None)
        if isinstance(value, str) and not value.strip():
            raise UserError(f"{option}: expected a path or URI, got {value!r}; leave the option out for its default")


def _location_of(error: OSError, args) -> str:
    """What a refused read or write was about, as it may be shown (credentials masked): the
    file the error names, else where the command writes (its option, or the config's default)."""
    if error.filename:
        return repr(_printable(os.fsdecode(error.filename)))
    sub = [getattr(args, f"{name}_command", None) for name in ("demos", "env", "search", "config", "results")]
    command = next((name for name in sub if name), getattr(args, "command", None))
    for option in _WRITES_TO.get(command, ()):
        if getattr(args, option, None):
            return repr(_printable(getattr(args, option)))
    defaults = {
        "generate": lambda config: _store_location(args, config),
        "train": lambda config: f"runs/{config.name}/models",
        "run": lambda config: f"runs/{config.name}",
        "tune": lambda config: f"runs/{config.name}/tune-{args.target}",
    }
    if command in defaults:
        with contextlib.suppress(Exception):  # the config loaded once already; this is only a name
            return repr(_printable(defaults[command](_load_config(args))))
    return f"the files of 'evodemo {command}'" if command else "a file"


def main(argv: list[str] | None = None) -> int:
    if hasattr(signal, "SIGXFSZ"):
        # A write past a file-size limit then fails with EFBIG, said in one line below,
        # instead of the signal killing the process mid-command.
        with contextlib.suppress(ValueError):  # not the main thread: signals stay as they are
            signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
    args = None
    try:
        args = build_parser().parse_args(argv)
        _refuse_empty_locations(args)
        if getattr(args, "address", None) and not getattr(args, "no_ray", False):
            from orchestrator.ray_session import check_cluster_address

            # Before the command makes anything (a store, a run directory): a cluster that does
            # not answer is said in one line within seconds, not after Ray's retries.
            check_cluster_address(args.address)
        return args.handler(args)
    except EvodemoError as error:
        # Bad input of any layer (arguments, configs, stores, settings, artifacts) is one line;
        # EVODEMO_DEBUG=1 shows the traceback.
        if os.environ.get("EVODEMO_DEBUG"):
            raise
        print(f"error: {_redact(' '.join(str(error).split()))}", file=sys.stderr)
        return USER_ERROR
    except KeyboardInterrupt as interrupt:
        said = str(interrupt) or "interrupted; finished work is kept, rerun the same command to continue"
        print(said, file=sys.stderr)
        return 130
    except Exception as error:
        if os.environ.get("EVODEMO_DEBUG"):
            raise
        refusal = environment_refusal(error)
        if refusal is not None:
            # A full disk, a file-size limit, permissions, a bucket that refuses: the machine's
            # or the storage's doing, not a bug. Files are published whole, so a rerun continues.
            verb, cause, remedy = refusal
            print(
                f"error: cannot {verb} {_location_of(error, args)}: {cause}; {remedy}, then rerun the same "
                "command (finished work is kept)",
                file=sys.stderr,
            )
            return USER_ERROR
        # Anything else is a fault of this program or a library below it, not of the input.
        first = _redact(" ".join(str(error).split()))[:300]
        print(
            f"internal error ({type(error).__name__}: {first}); this is a bug, not your input. "
            "Rerun with EVODEMO_DEBUG=1 for the traceback and report it.",
            file=sys.stderr,
        )
        return INTERNAL_ERROR


if __name__ == "__main__":
    sys.exit(main())
