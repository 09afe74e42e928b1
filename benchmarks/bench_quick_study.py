"""The README's main command, `evodemo run --config configs/quick.yaml`, in one or more source
trees on this machine, alternating between them, each run into a new run directory: the same
command at the same time, so that two commits compare under the same load.

    python benchmarks/bench_quick_study.py                        # this tree, two runs
    git worktree add --detach /tmp/old 5b66c58
    python benchmarks/bench_quick_study.py --tree /tmp/old --tree . --rounds 3

Each tree runs its own code (PYTHONPATH is the tree) with this Python; the JAX and numba
caches are the machine's, as a user's second run finds them (the first run of a tree warms
them). Prints, for each run, its wall time (start-up and imports included), the CPU seconds
of the command and of the children it waited for (the driver's work, less swayed by the load
than its wall; Ray's workers are mostly not counted: they are not waited for), the stage
times the command reports, the training runs' own seconds summed and their tasks' seconds outside
them, and the load average before and after; then each tree's median.
Writes benchmarks/results/quick_study.json. With --keep DIR the run directories stay in DIR
(to compare their summary.json with benchmarks/compare_summaries.py).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from _common import ROOT, write_results

STAGES = re.compile(
    r"done in (?P<total>\d+) s \(demonstrations (?P<demonstrations>\d+) s, training (?P<training>\d+) s, "
    r"benchmark (?P<benchmark>\d+) s, report (?P<report>\d+) s\)"
)
STAGE_NAMES = ("wall", "cpu", "total", "demonstrations", "training", "benchmark", "report", "runs_wall", "outside_runs")


def load() -> float:
    """The one-minute load average."""
    return float(Path("/proc/loadavg").read_text().split()[0])


def _children_cpu() -> float:
    """CPU seconds (user and system) of this process's finished children and of the children
    they waited for."""
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def commit_of(tree: Path) -> str:
    done = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=tree, capture_output=True, text=True)
    return done.stdout.strip() or "unknown"


def quick_run(tree: Path, out: Path) -> dict:
    """One `evodemo run --config configs/quick.yaml --out OUT` in `tree`: its times and the load."""
    env = {**os.environ, "PYTHONPATH": str(tree)}
    log = out.with_suffix(".log")
    before = load()
    cpu_before = _children_cpu()
    started = time.perf_counter()
    with open(log, "w") as sink:
        command = [sys.executable, "-m", "orchestrator.cli", "run", "--config", "configs/quick.yaml", "--out", str(out)]
        done = subprocess.run(command, cwd=tree, env=env, stdout=sink, stderr=subprocess.STDOUT)
    wall = time.perf_counter() - started
    cpu = _children_cpu() - cpu_before
    if done.returncode != 0:
        sys.exit(f"the quick study in {tree} failed with exit code {done.returncode}; see {log}")
    stages = STAGES.search(log.read_text())
    if stages is None:
        sys.exit(f"no stage times in {log}")
    return {
        "wall_s": round(wall, 1),
        "cpu_s": round(cpu, 1),
        **{f"{k}_s": int(v) for k, v in stages.groupdict().items()},
        **training_runs(out),
        "load_before": before,
        "load_after": load(),
    }


def training_runs(out: Path) -> dict:
    """Of the training stage's runs: their own seconds summed (metrics.json's wall_s) and the
    seconds of their tasks outside them (from config.yaml, written as a task starts, to
    metrics.json, written as it ends, less wall_s: imports and set-up before a run's clock)."""
    inside = outside = 0.0
    for metrics in sorted((out / "models").glob("*/run-*/metrics.json")):
        wall = json.loads(metrics.read_text())["wall_s"]
        task = metrics.stat().st_mtime - (metrics.parent / "config.yaml").stat().st_mtime
        inside, outside = inside + wall, outside + max(0.0, task - wall)
    return {"runs_wall_s": round(inside, 1), "outside_runs_s": round(outside, 1)}


def medians(runs: list[dict]) -> dict:
    return {f"{k}_s": statistics.median(run[f"{k}_s"] for run in runs) for k in STAGE_NAMES}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tree", type=Path, action="append", help="a source tree (default: this one); repeatable")
    parser.add_argument("--rounds", type=int, default=2, help="runs of each tree, alternating (default 2)")
    parser.add_argument("--keep", type=Path, help="leave the run directories and logs here")
    args = parser.parse_args()
    trees = [tree.resolve() for tree in args.tree or [ROOT]]
    root = args.keep or Path(tempfile.mkdtemp(prefix="quick-study-"))
    root.mkdir(parents=True, exist_ok=True)
    labels = [f"{i}-{commit_of(tree)}" for i, tree in enumerate(trees)]
    runs: dict[str, list[dict]] = {label: [] for label in labels}
    for round_ in range(args.rounds):
        for tree, label in zip(trees, labels, strict=True):
            run = quick_run(tree, root / f"{label}-{round_}")
            runs[label].append(run)
            print(f"{label} round {round_}: {run}", flush=True)
    write_results(
        "quick_study",
        {
            "command": "evodemo run --config configs/quick.yaml --out NEW_DIR",
            "trees": {label: str(tree) for label, tree in zip(labels, trees, strict=True)},
            "runs": runs,
            "medians": {label: medians(r) for label, r in runs.items()},
        },
    )
    if args.keep is None:
        shutil.rmtree(root, ignore_errors=True)


if __name__ == "__main__":
    main()
