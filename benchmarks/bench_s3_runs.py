"""A whole run directory on object storage: `evodemo run` on the quick config with `--out` on an
S3 API on loopback (moto's server), next to the same on local disk, and the report rebuilt by
a node with an empty cache.

    python benchmarks/bench_s3_runs.py [--workers 2] [--runs 1]

Figures per location: each stage's wall time (demonstrations, training, benchmark, report),
and for S3 the objects and bytes the run left on the bucket and the requests it sent. The
S3 server is local, so the differences are request and copy overhead, not network distance.
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

from _common import ROOT, write_results

sys.path.insert(0, str(ROOT / "tests"))
from bench_s3 import RequestCounter  # noqa: E402
from s3_server import start_server  # noqa: E402  (sets dummy AWS credentials before Ray starts)

from orchestrator.config import load_config  # noqa: E402
from orchestrator.pipeline import config_of_run, run_stages  # noqa: E402
from orchestrator.report import build_report  # noqa: E402
from orchestrator.run_storage import CACHE_ENV  # noqa: E402


def timed_study(config, out: str, runs: int, workers: int) -> dict:
    outcome = run_stages(config, out, runs=runs, workers=workers, progress=False)
    return {key: round(value, 2) for key, value in outcome["timings"].items()}


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--runs", type=int, default=1)
    args = parser.parse_args()
    import ray

    config = load_config(ROOT / "configs" / "quick.yaml")
    scratch = Path(tempfile.mkdtemp(prefix="bench-s3-runs-"))
    os.environ[CACHE_ENV] = str(scratch / "cache-driver")
    server_process, server = start_server(scratch)
    ray.init(num_cpus=args.workers, include_dashboard=False, log_to_driver=False, _temp_dir=str(scratch / "ray"))
    try:
        load_before = os.getloadavg()[0]
        local = timed_study(config, str(scratch / "local-run"), args.runs, args.workers)
        bucket = server.create_bucket()
        out = server.s3_uri(bucket, "study")
        requests = RequestCounter(server.log)
        s3 = timed_study(config, out, args.runs, args.workers)
        s3["requests"] = requests.since()
        objects = server.client().list_objects_v2(Bucket=bucket).get("Contents", [])
        s3["objects"] = len(objects)
        s3["megabytes"] = round(sum(item["Size"] for item in objects) / 1e6, 2)
        # Another node: nothing in its cache, the report rebuilt from the bucket alone.
        os.environ[CACHE_ENV] = str(scratch / "cache-other-node")
        started = time.perf_counter()
        build_report(out, config_of_run(out))
        s3["report_from_an_empty_cache_s"] = round(time.perf_counter() - started, 2)
        s3["report_from_an_empty_cache_requests"] = requests.since()
        write_results(
            "s3_runs",
            {
                "config": "quick",
                "runs_per_learner": args.runs,
                "workers": args.workers,
                # Other work on the machine slows both alike; a load far above `workers` makes times noisy.
                "load_average_before_after": [round(load_before, 1), round(os.getloadavg()[0], 1)],
                "local": local,
                "s3_loopback": s3,
                "total_s3_over_local": round(s3["total_s"] / local["total_s"], 2),
            },
        )
    finally:
        ray.shutdown()
        server_process.terminate()
        server_process.wait(timeout=30)
        shutil.rmtree(scratch, ignore_errors=True)


if __name__ == "__main__":
    main()
