"""The README's main command as a new user meets it: a fresh clone and virtualenv, then
`evodemo run --config configs/quick.yaml` twice, into two new run directories.

    python benchmarks/bench_first_run.py              # about 10 minutes on two cores
    python benchmarks/bench_first_run.py --keep DIR   # leave the clone, venv and runs in DIR

Prints the install time and, for each run, its wall time (Python start-up and imports
included) and the stage times the command itself reports. Goals: the first run at most
3 minutes (install excluded), the second at most 2. It clones HEAD: commit before measuring.
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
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


def timed(command: list[str], cwd: Path, env: dict, log: Path) -> float:
    """Seconds `command` took; its output goes to `log`; SystemExit naming the log if it fails."""
    started = time.perf_counter()
    with open(log, "w") as out:
        done = subprocess.run(command, cwd=cwd, env=env, stdout=out, stderr=subprocess.STDOUT)
    if done.returncode != 0:
        sys.exit(f"{' '.join(command)} failed with exit code {done.returncode}; see {log}")
    return time.perf_counter() - started


def quick_run(clone: Path, env: dict, name: str) -> dict:
    log = clone / f"{name}.log"
    wall = timed(
        [str(clone / ".venv" / "bin" / "evodemo"), "run", "--config", "configs/quick.yaml", "--out", f"runs/{name}"],
        clone,
        env,
        log,
    )
    stages = STAGES.search(log.read_text())
    if stages is None:
        sys.exit(f"no stage times in {log}")
    return {"wall_s": round(wall, 1), **{f"{k}_s": int(v) for k, v in stages.groupdict().items()}}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--keep", type=Path, help="put the clone here and keep it (default: a temporary directory)")
    args = parser.parse_args()
    root = args.keep or Path(tempfile.mkdtemp(prefix="first-run-"))
    clone = root / "clone"
    if clone.exists():
        sys.exit(f"{clone} exists; give a new --keep directory")
    subprocess.run(["git", "clone", "--quiet", str(ROOT), str(clone)], check=True)
    # A new user's environment: no caches of an earlier run (Ray's files, the compiled plant, pip's).
    home = root / "home"
    home.mkdir()
    env = {k: v for k, v in os.environ.items() if not k.startswith(("VIRTUAL_ENV", "PYTHON", "RAY_", "EVODEMO_"))}
    env.update(HOME=str(home), PATH=f"{clone / '.venv' / 'bin'}:{env.get('PATH', '')}")
    pip = str(clone / ".venv" / "bin" / "pip")
    install = timed([sys.executable, "-m", "venv", ".venv"], clone, env, root / "venv.log")
    install += timed([pip, "install", "torch==2.13.0"], clone, env, root / "torch.log")
    install += timed([pip, "install", "-e", "."], clone, env, root / "install.log")
    first = quick_run(clone, env, "first")
    second = quick_run(clone, env, "second")
    write_results(
        "first_run",
        {
            "commit": subprocess.run(
                ["git", "rev-parse", "--short", "HEAD"], cwd=clone, capture_output=True, text=True
            ).stdout.strip(),
            "install_s": round(install, 1),
            "first_run": first,
            "second_run": second,
        },
    )
    if args.keep is None:
        shutil.rmtree(root, ignore_errors=True)


if __name__ == "__main__":
    main()
