"""One BC run of question 1's config (configs/paper.yaml with configs/paper-runs-jax.yaml: the
paper's 100 epochs on its demonstrations, torch on one thread), timed and fingerprinted: the
run's wall_s, and sha256 digests of bc_policy.pt's tensors, of its learning curve and of its
metrics.json without their timings. Two trees' runs compared say whether a change kept BC bit
for bit (same weights, same curve) and what it saved a run.

Run from a tree's root with that tree on PYTHONPATH (the run is `evodemo train ... --no-ray`
in a new process, so one copy of this script times any commit's BC):

    PYTHONPATH=$PWD python benchmarks/bench_bc_run.py OUT --store DEMOS [--epochs N] [--name COMMIT]
    python benchmarks/bench_bc_run.py --compare A1/bc_run.json B1/bc_run.json [A2/... B2/...]   # the JSON

DEMOS is a demonstration store of configs/paper.yaml (`evodemo demos generate --config
configs/paper.yaml`); both trees must read the same one.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

CONFIGS = ["configs/paper.yaml", "configs/paper-runs-jax.yaml"]
TIMINGS = {"wall_s", "started", "finished", "cpu_s", "node_id", "run_dir"}


def tensor_digest(path: Path) -> str:
    """sha256 over a torch state dict's names, dtypes, shapes and bytes."""
    import torch

    digest = hashlib.sha256()
    for name, tensor in sorted(torch.load(path, map_location="cpu", weights_only=True).items()):
        array = tensor.contiguous().numpy()
        digest.update(f"{name}:{array.dtype}:{array.shape}".encode() + array.tobytes())
    return digest.hexdigest()[:20]


def values_digest(path: Path) -> str:
    """sha256 of a csv's rows or a json's fields without their timings."""
    import csv

    if path.suffix == ".csv":
        data = [{k: v for k, v in row.items() if k not in TIMINGS} for row in csv.DictReader(path.open())]
    else:
        data = {k: v for k, v in json.loads(path.read_text()).items() if k not in TIMINGS}
    return hashlib.sha256(json.dumps(data, sort_keys=True).encode()).hexdigest()[:20]


def _tree_commit() -> str:
    """The commit of the tree on PYTHONPATH (its path if it is no git checkout, e.g. a `git archive`)."""
    tree = os.environ.get("PYTHONPATH", "")
    found = subprocess.run(["git", "-C", tree or ".", "rev-parse", "--short", "HEAD"], capture_output=True, text=True)
    return found.stdout.strip() if found.returncode == 0 else tree


def _children_cpu_s() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def train_and_fingerprint(out: Path, store: Path, epochs: int | None, name: str | None = None) -> dict:
    """Train BC run 0 into OUT with the tree on PYTHONPATH; its seconds and fingerprints."""
    command = [sys.executable, "-m", "orchestrator.cli", "train", "--algo", "bc", "--runs", "1", "--no-ray"]
    command += [arg for config in CONFIGS for arg in ("--config", config)]
    if epochs is not None:
        extra = out / "epochs.yaml"
        out.mkdir(parents=True, exist_ok=True)
        extra.write_text(f"train:\n  bc:\n    epochs: {epochs}\n")
        command += ["--config", str(extra)]
    command += ["--store", str(store), "--out", str(out / "models")]
    started, cpu_before = time.perf_counter(), _children_cpu_s()
    subprocess.run(command, check=True, env=os.environ.copy())
    process_s, process_cpu_s = time.perf_counter() - started, _children_cpu_s() - cpu_before
    run = out / "models" / "bc" / "run-0"
    metrics = json.loads((run / "metrics.json").read_text())
    return {
        "tree": name or _tree_commit(),
        "epochs": metrics["epochs"],
        "run_wall_s": round(metrics["wall_s"], 2),
        "process_s": round(process_s, 2),
        "process_cpu_s": round(process_cpu_s, 2),
        "load_1min": round(os.getloadavg()[0], 2),
        "bc_policy_tensors": tensor_digest(run / "bc_policy.pt"),
        "learning_curve": values_digest(run / "learning_curve.csv"),
        "metrics": values_digest(run / "metrics.json"),
    }


def compare(paths: list[Path]) -> bool:
    """Print whether runs' fingerprints agree and the seconds saved, over pairs (before, after)
    timed one after the other, and write them to benchmarks/results/bc_run.json."""
    from _common import write_results

    runs = [json.loads(path.read_text()) for path in paths]
    before, after = runs[0::2], runs[1::2]
    keys = ("epochs", "bc_policy_tensors", "learning_curve", "metrics")
    differing = sorted({k for run in runs for k in keys if run[k] != runs[0][k]})

    def mean(side: list[dict], key: str) -> float:
        return round(sum(run[key] for run in side) / len(side), 2)

    figures = {
        "identical": not differing,
        "differing": differing,
        "pairs": len(after),
        "trees": [before[0]["tree"], after[0]["tree"]],
        "run_wall_s": [mean(before, "run_wall_s"), mean(after, "run_wall_s")],
        "process_cpu_s": [mean(before, "process_cpu_s"), mean(after, "process_cpu_s")],
        "load_1min": [mean(before, "load_1min"), mean(after, "load_1min")],
        "saved_per_run_s": round(mean(before, "run_wall_s") - mean(after, "run_wall_s"), 2),
        "ratio": round(mean(before, "run_wall_s") / mean(after, "run_wall_s"), 2),
        "cpu_ratio": round(mean(before, "process_cpu_s") / mean(after, "process_cpu_s"), 2),
        "runs": runs,
    }
    write_results("bc_run", figures)
    return not differing


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("out", nargs="?", type=Path)
    parser.add_argument("--store", type=Path, help="demonstration store of configs/paper.yaml")
    parser.add_argument("--epochs", type=int, help="fewer epochs than the paper's 100 (a shorter check)")
    parser.add_argument("--name", help="what the tree is (default: its commit), e.g. for a `git archive` of one")
    parser.add_argument("--compare", nargs="+", type=Path, metavar="RUN_JSON", help="before, after[, before, after...]")
    args = parser.parse_args()
    if args.compare:
        if len(args.compare) % 2:
            parser.error("--compare takes pairs: BEFORE AFTER [BEFORE AFTER ...]")
        sys.exit(0 if compare(args.compare) else 1)
    if args.out is None or args.store is None:
        parser.error("give OUT and --store, or --compare BEFORE AFTER [BEFORE AFTER ...]")
    figures = train_and_fingerprint(args.out, args.store, args.epochs, args.name)
    (args.out / "bc_run.json").write_text(json.dumps(figures, indent=2) + "\n")
    for key, value in figures.items():
        print(f"{key}: {value}")


if __name__ == "__main__":
    main()
