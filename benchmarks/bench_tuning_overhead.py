"""What a tuning study spends not training: the first trials of question 7's PPO study (the same
settings in the same order: TPE seeded 0), run with Ray Tune reusing its workers across trials
(`tune.reuse_workers`, the default) and with a new worker process a trial, each on an empty
JAX compilation cache of its own and a Ray of its own, one trial at a time, one after the
other on this machine.

    python benchmarks/bench_tuning_overhead.py                 # 8 trials of PPO, both ways
    python benchmarks/bench_tuning_overhead.py --trials 4 --learner ppobc --store runs/q7/demos

For each way it prints the study's wall seconds (`fit_wall_s`, Ray Tune's fit), the share of
its worker seconds not training (`fit_overhead_share`: the workers' start, imports, building
and compiling each trial's programs), the median and largest share of a trial not training
(its model built and its programs compiled, from its own timings), the seconds each trial
compiled, and each trial's score (the same both ways: reusing a worker changes no result).
The machine's load (/proc/loadavg) is recorded before and after. It writes
benchmarks/results/tuning_overhead.json.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pyarrow.parquet as pq
from _common import ROOT, write_results

TUNE_CONFIG = {"ppo": "configs/tune-ppo-q7.yaml", "ppobc": "configs/tune-ppobc-q7.yaml"}


def loadavg() -> list[float]:
    return [float(x) for x in Path("/proc/loadavg").read_text().split()[:3]]


def study(learner: str, trials: int, reuse: bool, scratch: Path, store: Path | None) -> dict:
    """`evodemo tune learner` of `trials` trials (no re-training) in scratch/, as a fresh process
    with its own Ray and JAX cache: its summary's costs and each trial's compile seconds and score."""
    way = "reused" if reuse else "new"
    out, fragment = scratch / f"tune-{learner}-{way}", scratch / f"{way}.yaml"
    tune = f"tune:\n  trials: {trials}\n  concurrency: 1\n  select_top: 0\n  reuse_workers: {str(reuse).lower()}\n"
    fragment.write_text(tune)
    command = [sys.executable, "-m", "orchestrator.cli", "tune", learner, "--config", "configs/paper.yaml"]
    command += ["--config", TUNE_CONFIG[learner]]
    command += ["--config", str(fragment), "--out", str(out), *(["--store", str(store)] if store else [])]
    env = {
        **os.environ,
        "RAY_TMPDIR": str(scratch / f"ray-{way}"),
        "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER": "0",
        "JAX_COMPILATION_CACHE_DIR": str(scratch / f"jax-cache-{way}"),
    }
    (scratch / f"ray-{way}").mkdir()
    load = loadavg()
    started = time.perf_counter()
    done = subprocess.run(command, cwd=ROOT, env=env, capture_output=True, text=True)
    if done.returncode != 0:
        raise SystemExit(f"{' '.join(command)} failed:\n{done.stderr[-3000:]}")
    summary = json.loads((out / "summary.json").read_text())
    rows = pq.read_table(out / "trials.parquet").to_pylist()
    return {
        "process_s": round(time.perf_counter() - started, 1),
        "fit_wall_s": round(summary["fit_wall_s"], 1),
        "fit_overhead_share": round(summary["fit_overhead_share"], 3),
        "trial_overhead_share_median": round(summary["overhead_share_median"], 3),
        "trial_overhead_share_max": round(summary["overhead_share_max"], 3),
        "trials_wall_s": round(summary["trials_wall_s"], 1),
        "compile_s": [round(r["compile_s"], 2) for r in rows],
        "statuses": [r["status"] for r in rows],
        "scores": [r["score"] for r in rows],
        "loadavg": [load, loadavg()],
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--learner", choices=sorted(TUNE_CONFIG), default="ppo")
    parser.add_argument("--trials", type=int, default=8)
    parser.add_argument("--store", type=Path, help="demonstration store (ppobc's BC runs learn from it)")
    args = parser.parse_args()
    if args.learner == "ppobc" and args.store is None:
        parser.error("--learner ppobc needs --store: the demonstration store its BC runs learn from")
    figures = {"learner": args.learner, "trials": args.trials, "commit": _commit()}
    with tempfile.TemporaryDirectory(prefix="tuning-overhead-") as scratch:
        for reuse in (True, False):
            figures["reused workers" if reuse else "a new worker a trial"] = study(
                args.learner, args.trials, reuse, Path(scratch), args.store
            )
    reused, new = figures["reused workers"], figures["a new worker a trial"]
    if sorted(reused["scores"]) != sorted(new["scores"]):
        raise SystemExit(f"the trials scored differently: {reused['scores']} and {new['scores']}")
    figures["fit_wall_ratio"] = round(new["fit_wall_s"] / reused["fit_wall_s"], 2)
    write_results("tuning_overhead", figures)


def _commit() -> str:
    done = subprocess.run(["git", "describe", "--always", "--dirty"], cwd=ROOT, capture_output=True, text=True)
    return done.stdout.strip()


if __name__ == "__main__":
    sys.exit(main())
