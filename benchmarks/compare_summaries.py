"""Two run directories' summary.json (of `evodemo run`, the report's figures as data) compared
apart from timings and paths: issue 41's check that the quick study's summary is the same
before and after a change.

    python benchmarks/compare_summaries.py RUN_A RUN_B

A string holding a run directory's own path is compared with that path taken out, and keys
that are timings (wall_s, compile_s, *_seconds) are left out. Numbers are compared exactly.
Prints each difference as `path: a != b` and exits 1 when there is one, 0 otherwise.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

TIMING_KEYS = ("wall_s", "compile_s", "seconds", "created_at", "when")


def _is_timing(key: str) -> bool:
    return key in TIMING_KEYS or key.endswith(("_wall_s", "_seconds"))


def comparable(value, run_dir: Path):
    """`value` with timings left out and `run_dir`'s path taken out of its strings."""
    if isinstance(value, dict):
        return {k: comparable(v, run_dir) for k, v in value.items() if not _is_timing(k)}
    if isinstance(value, list):
        return [comparable(v, run_dir) for v in value]
    if isinstance(value, str):
        return value.replace(str(run_dir.resolve()), "RUN_DIR").replace(str(run_dir), "RUN_DIR")
    return value


def differences(a, b, where: str = "") -> list[str]:
    """Each place where `a` and `b` differ, as 'path: a != b'."""
    if isinstance(a, dict) and isinstance(b, dict):
        found = []
        for key in sorted(set(a) | set(b), key=str):
            if key not in a or key not in b:
                found.append(
                    f"{where}/{key}: {'missing' if key not in a else 'present'} in A, "
                    f"{'missing' if key not in b else 'present'} in B"
                )
            else:
                found += differences(a[key], b[key], f"{where}/{key}")
        return found
    if isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            return [f"{where}: {len(a)} items != {len(b)} items"]
        return [line for i, (x, y) in enumerate(zip(a, b, strict=True)) for line in differences(x, y, f"{where}[{i}]")]
    return [] if a == b and type(a) is type(b) else [f"{where or '/'}: {a!r} != {b!r}"]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run_a", type=Path, help="a run directory holding summary.json")
    parser.add_argument("run_b", type=Path, help="another")
    args = parser.parse_args()
    a, b = (comparable(json.loads((run / "summary.json").read_text()), run) for run in (args.run_a, args.run_b))
    found = differences(a, b)
    for line in found:
        print(line)
    print(f"{len(found)} differences between {args.run_a}/summary.json and {args.run_b}/summary.json")
    return 1 if found else 0


if __name__ == "__main__":
    sys.exit(main())
