"""Object storage: the paper's 240-seed sweep and a 100-seed query against an S3 API on loopback
(moto's server), next to the same on local disk.

    python benchmarks/bench_s3.py [--workers 2]

Figures per store: sweep time on Ray and the part of it spent committing, a 100-seed query
from a new reader (listing and footers included) and from a reader that already opened the
parts, to_imitation of 100 seeds, the same queries after compaction, and for S3 the number of
requests each step sent. The S3 server is local, so the S3 times show request overhead, not
network distance.
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

from _common import PAPER_CONFIG, ROOT, best_of, write_results

sys.path.insert(0, str(ROOT / "tests"))
from s3_server import start_server  # noqa: E402  (sets dummy AWS credentials before Ray starts)

from orchestrator.config import load_config  # noqa: E402
from orchestrator.demo_sweep import generate  # noqa: E402
from orchestrator.store import DemoStore, maintenance  # noqa: E402


class RequestCounter:
    """Requests the S3 server logged (one line each), counted between two calls of `since()`."""

    def __init__(self, log: Path | None) -> None:
        self.log = log
        self.mark = self._lines()

    def _lines(self) -> int:
        return 0 if self.log is None else sum(1 for line in self.log.read_text().splitlines() if '"' in line)

    def since(self) -> int | None:
        if self.log is None:
            return None
        now = self._lines()
        count, self.mark = now - self.mark, now
        return count


def measure(location: str, config, seeds: list[int], log: Path | None) -> dict:
    requests = RequestCounter(log)
    figures: dict = {}
    store = DemoStore(location, create=True)
    commit, in_commits = store.commit, []

    def timed_commit(part):
        started = time.perf_counter()
        written = commit(part)
        in_commits.append(time.perf_counter() - started)
        return written

    store.commit = timed_commit
    started = time.perf_counter()
    report = generate(config, store, seeds, progress=False)
    figures["sweep_s"] = round(time.perf_counter() - started, 2)
    # The store's share of the sweep; the rest is the GA, which other load on the machine slows.
    figures["sweep_commits"] = len(in_commits)
    figures["sweep_commit_s_total"] = round(sum(in_commits), 3)
    assert report.written == len(seeds) and not report.failed, report
    figures["sweep_requests"] = requests.since()
    figures["files_after_sweep"] = sum(len(DemoStore(location).part_files(t)) for t in ("episodes", "transitions"))
    requests.since()
    some = seeds[50:150]

    def queries(label: str) -> None:
        started = time.perf_counter()
        fresh = DemoStore(location)
        rows = fresh.transitions(seeds=some).num_rows
        figures[f"{label}_query_100_seeds_new_reader_s"] = round(time.perf_counter() - started, 3)
        figures[f"{label}_query_100_seeds_new_reader_requests"] = requests.since()
        figures[f"{label}_query_100_seeds_rows"] = rows
        figures[f"{label}_query_100_seeds_open_reader_s"] = round(best_of(3, lambda: fresh.transitions(seeds=some)), 3)
        requests.since()
        fresh.transitions(seeds=some)
        figures[f"{label}_query_100_seeds_open_reader_requests"] = requests.since()
        figures[f"{label}_to_imitation_100_seeds_s"] = round(best_of(3, lambda: fresh.to_imitation(seeds=some)), 3)
        requests.since()

    queries("before_compaction")
    started = time.perf_counter()
    maintenance.compact(DemoStore(location))
    figures["compaction_s"] = round(time.perf_counter() - started, 2)
    figures["compaction_requests"] = requests.since()
    queries("after_compaction")
    return figures


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args()
    import ray

    config = load_config(PAPER_CONFIG)
    seeds = list(config.demo_seeds)
    scratch = Path(tempfile.mkdtemp(prefix="bench-s3-"))
    server_process, server = start_server(scratch)
    ray.init(num_cpus=args.workers, include_dashboard=False, log_to_driver=False, _temp_dir=str(scratch / "ray"))
    try:
        generate(config, DemoStore(scratch / "warm", create=True), range(5, 5 + 8 * args.workers), progress=False)
        load_before = os.getloadavg()[0]
        s3 = measure(server.s3_uri(server.create_bucket(), "demos"), config, seeds, server.log)
        local = measure(str(scratch / "demos"), config, seeds, None)
        figures = {
            "seeds": len(seeds),
            "workers": args.workers,
            # Other work on the machine slows both stores alike; a load far above `workers` makes times noisy.
            "load_average_before_after": [round(load_before, 1), round(os.getloadavg()[0], 1)],
            "local": local,
            "s3_loopback": s3,
            "sweep_commit_time_s3_over_local": round(s3["sweep_commit_s_total"] / local["sweep_commit_s_total"], 2),
            "new_reader_query_s3_over_local": round(
                s3["before_compaction_query_100_seeds_new_reader_s"]
                / local["before_compaction_query_100_seeds_new_reader_s"],
                2,
            ),
        }
        write_results("s3", figures)
    finally:
        ray.shutdown()
        server_process.terminate()
        server_process.wait(timeout=30)
        shutil.rmtree(scratch, ignore_errors=True)


if __name__ == "__main__":
    main()
