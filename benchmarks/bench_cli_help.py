"""Wall time of `evodemo --help` and of every subcommand's `--help`, each in a fresh process.

    python benchmarks/bench_cli_help.py [--repeats 3] [--against CHECKOUT]

Each help is run as `python -m orchestrator.cli ... --help` (what the `evodemo` script runs),
best of --repeats, Python's own start-up included. Goal: every one under 0.5 s on two cores.
--against times `evodemo --help` of another checkout too (e.g. `git archive 0d3efd5`, before the
help's imports were made lazy), alternating with this one's, so that both see the same load.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time

from _common import ROOT, write_results

GOAL_S = 0.5


def help_time(path: tuple[str, ...], repeats: int, root=ROOT) -> float:
    """Shortest wall time, in seconds, of `repeats` runs of the help of `path` in new processes,
    with the code of the checkout at `root`."""
    env = {**os.environ, "PYTHONPATH": str(root)}
    times = []
    for _ in range(repeats):
        started = time.perf_counter()
        subprocess.run(
            [sys.executable, "-m", "orchestrator.cli", *path, "--help"],
            cwd=root,
            env=env,
            check=True,
            stdout=subprocess.DEVNULL,
        )
        times.append(time.perf_counter() - started)
    return min(times)


def main() -> None:
    options = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    options.add_argument("--repeats", type=int, default=3, help="runs of each help; the best counts (default 3)")
    options.add_argument("--against", metavar="CHECKOUT", help="also time `evodemo --help` of this checkout")
    arguments = options.parse_args()
    repeats = arguments.repeats
    sys.path.insert(0, str(ROOT))
    from orchestrator.cli import build_parser, command_paths

    load_before = round(os.getloadavg()[0], 2)
    timings = {
        " ".join(("evodemo", *path)): round(help_time(path, repeats), 3) for path in command_paths(build_parser())
    }
    slowest = max(timings, key=timings.get)
    against = {}
    if arguments.against:
        pairs = [(help_time((), 1, arguments.against), help_time((), 1)) for _ in range(repeats)]
        against = {
            "against": arguments.against,
            "against_top_level_s": round(min(old for old, _ in pairs), 3),
            "this_top_level_s": round(min(new for _, new in pairs), 3),
        }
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
            **against,
        },
    )


if __name__ == "__main__":
    main()
