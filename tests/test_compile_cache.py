"""Every copy of the plant's source on a machine shares its compiled code, by content."""

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

ENVS = Path(__file__).resolve().parent.parent / "envs"

# Compiles (or loads) the plant's rounding in a fresh process from the copy on PYTHONPATH and
# prints numba's cache statistics of it and where the copy's core module was imported from.
PROBE = """
import json
from envs import core
assert core.round2(1.005) == 1.0
stats = core.round2.stats
print(json.dumps({"hits": sum(stats.cache_hits.values()), "misses": sum(stats.cache_misses.values()),
                  "file": core.__file__}))
"""


def probe(copy: Path, cache: Path) -> dict:
    env = {**os.environ, "PYTHONPATH": str(copy), "NUMBA_CACHE_DIR": str(cache)}
    done = subprocess.run([sys.executable, "-c", PROBE], cwd=copy, env=env, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    return json.loads(done.stdout.strip().splitlines()[-1])


def copy_of_envs(root: Path) -> Path:
    shutil.copytree(ENVS, root / "envs", ignore=shutil.ignore_patterns("__pycache__"))
    return root


def test_a_second_copy_of_the_source_loads_the_code_the_first_compiled_and_an_edited_one_compiles(tmp_path):
    cache = tmp_path / "cache"
    first, second, edited = (copy_of_envs(tmp_path / name) for name in ("first", "second", "edited"))
    with open(edited / "envs" / "core.py", "a") as source:
        source.write("\n# another version of the plant\n")

    compiled = probe(first, cache)
    loaded = probe(second, cache)
    recompiled = probe(edited, cache)

    assert compiled["file"].startswith(str(first)) and loaded["file"].startswith(str(second))
    assert (compiled["hits"], compiled["misses"]) == (0, 1)
    assert (loaded["hits"], loaded["misses"]) == (1, 0)  # another path, the same content
    assert (recompiled["hits"], recompiled["misses"]) == (0, 1)  # other content: never the stale code
    assert not list(first.rglob("*.nbi"))  # nothing written beside the source
    assert len({path.parent for path in cache.rglob("*.nbi")}) == 2  # both versions kept apart
    assert (probe(first, cache)["hits"], probe(edited, cache)["hits"]) == (1, 1)  # neither overwrote the other
