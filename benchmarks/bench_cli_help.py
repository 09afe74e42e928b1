"""Wall time of `evodemo --help` and of every subcommand's `--help`, each in a fresh process.

    python benchmarks/bench_cli_help.py [--repeats 3]

Each help is run as `python -m orchestrator.cli ... --help` (what the `evodemo` script runs),
best of --repeats, Python's own start-up included. Goal: every one under 0.5 s on two cores.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time

from _common import ROOT, write_results

GOAL_S = 0.5


def command_paths(parser: argparse.ArgumentParser, prefix: tuple[str, ...] = ()) -> list[tuple[str, ...]]:
    """The command itself and every (nested) subcommand, as argument tuples before --help."""
    paths = [prefix]
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                paths += command_paths(sub, (*prefix, name))
    return paths


def help_time(path: tuple[str, ...], repeats: int) -> float:
    """Shortest wall time, in seconds, of `repeats` runs of the help of `path` in new processes."""
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    times = []
    for _ in range(repeats):
        started = time.perf_counter()
        subprocess.run(
            [sys.executable, "-m", "orchestrator.cli", *path, "--help"],
            cwd=ROOT,
            env=env,
            check=True,
            stdout=subprocess.DEVNULL,
        )
        times.append(time.perf_counter() - started)
    return min(times)


def main() -> None:
    options = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    options.add_argument("--repeats", type=int, default=3, help="runs of each help; the best counts (default 3)")
    repeats = options.parse_args().repeats
    sys.path.insert(0, str(ROOT))
    from orchestrator.cli import build_parser

    load_before = round(os.getloadavg()[0], 2)
    timings = {
        " ".join(("evodemo", *path)): round(help_time(path, repeats), 3) for path in command_paths(build_parser())
    }
    slowest = max(timings, key=timings.get)
    write_results(
        "cli_help",
        {
            "repeats": repeats,
            # The machine is shared: a loaded one (load above its cores) makes every start-up slower.
            "load_average_1min_before": load_before,
            "goal_s": GOAL_S,
            "helps": len(timings),
            "slowest": slowest,
            "slowest_s": timings[slowest],
            "within_goal": all(t < GOAL_S for t in timings.values()),
            "best_of_s": timings,
        },
    )


if __name__ == "__main__":
    main()
