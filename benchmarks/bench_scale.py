"""Scale: a 10,000-seed demonstration sweep on two CPUs, the million-transition store it
makes (row count, filtered query, to_imitation), and compaction of its many small files.

    python benchmarks/bench_scale.py [--seeds 10000]

Driver memory is sampled while results stream in; it should stay flat (no list of all
results is held).
"""

from __future__ import annotations

import argparse
import shutil
import tempfile
import threading
import time
from pathlib import Path

import pyarrow.dataset as ds
from _common import PAPER_CONFIG, write_results

from orchestrator.config import load_config
from orchestrator.demo_sweep import generate
from orchestrator.store import DemoStore, maintenance

FIRST_SEED = 1_000_000  # far from every configured seed set


def rss_mb() -> float:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return float("nan")


class MemorySampler(threading.Thread):
    def __init__(self) -> None:
        super().__init__(daemon=True)
        self.samples: list[tuple[float, float]] = []
        self.running = True

    def run(self) -> None:
        started = time.perf_counter()
        while self.running:
            self.samples.append((time.perf_counter() - started, rss_mb()))
            time.sleep(0.5)


def sweep(config, location: str, seeds: range, workers: int) -> float:
    import ray

    ray_dir = tempfile.mkdtemp(prefix="rs-", dir="/tmp")
    ray.init(num_cpus=workers, include_dashboard=False, log_to_driver=False, _temp_dir=ray_dir)
    try:
        generate(config, DemoStore(tempfile.mkdtemp(), create=True), range(5, 5 + 8 * workers), progress=False)
        started = time.perf_counter()
        report = generate(config, DemoStore(location, create=True), seeds, progress=False)
        elapsed = time.perf_counter() - started
        assert not report.failed and report.written == len(seeds), report
    finally:
        ray.shutdown()
        shutil.rmtree(ray_dir, ignore_errors=True)
    return elapsed


def timed(run, repeats: int = 3) -> float:
    best = float("inf")
    for _ in range(repeats):
        started = time.perf_counter()
        run()
        best = min(best, time.perf_counter() - started)
    return best


def query_times(location: str) -> dict:
    store = DemoStore(location)
    some = list(range(FIRST_SEED + 5000, FIRST_SEED + 5100))
    return {
        "row_count_s": round(timed(lambda: ds.dataset(f"{location}/transitions", format="parquet").count_rows()), 4),
        "filtered_query_100_seeds_s": round(timed(lambda: store.transitions(seeds=some)), 4),
        "to_imitation_100_seeds_s": round(timed(lambda: store.to_imitation(seeds=some)), 4),
        "to_imitation_all_s": round(timed(lambda: store.to_imitation(), repeats=1), 2),
    }


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--seeds", type=int, default=10_000)
    args = parser.parse_args()
    config = load_config(PAPER_CONFIG)
    scratch = Path(tempfile.mkdtemp(prefix="bench-scale-"))
    try:
        single = range(FIRST_SEED, FIRST_SEED + max(200, args.seeds // 20))
        one_worker_rate = len(single) / sweep(config, str(scratch / "one"), single, workers=1)
        sampler = MemorySampler()
        sampler.start()
        seeds = range(FIRST_SEED, FIRST_SEED + args.seeds)
        two_worker_s = sweep(config, str(scratch / "demos"), seeds, workers=2)
        sampler.running = False
        sampler.join()
        memory = [m for _, m in sampler.samples]
        tenth = memory[len(memory) // 10]
        location = str(scratch / "demos")
        store = DemoStore(location)
        rows = store.summary()["transitions"]
        files_before = len(store.part_files("transitions"))
        before = query_times(location)
        compaction_s = timed(lambda: maintenance.compact(DemoStore(location)), repeats=1)
        after = query_times(location)
        figures = {
            "seeds": args.seeds,
            "transitions": rows,
            "sweep_seconds_2_workers": round(two_worker_s, 1),
            "sweep_seeds_per_s_2_workers": round(args.seeds / two_worker_s, 1),
            "sweep_seeds_per_s_1_worker": round(one_worker_rate, 1),
            "parallel_efficiency_2_workers": round(args.seeds / two_worker_s / (2 * one_worker_rate), 3),
            "driver_rss_mb_at_10_percent": round(tenth, 1),
            "driver_rss_mb_at_end": round(memory[-1], 1),
            "driver_rss_mb_max": round(max(memory), 1),
            "transition_files_before_compaction": files_before,
            "transition_files_after_compaction": len(DemoStore(location).part_files("transitions")),
            "compaction_s": round(compaction_s, 2),
            "queries_before_compaction": before,
            "queries_after_compaction": after,
        }
        write_results("bench_scale", figures)
    finally:
        shutil.rmtree(scratch, ignore_errors=True)


if __name__ == "__main__":
    main()
