"""Compiling the kernels once leaves nothing for the processes after it to compile."""

import json
import subprocess
import sys

import pytest

# The quick study's compiled work in one process (a demonstration at the quick config's GA
# size, an episode of the environment under each baseline, an exhaustive search at the
# benchmark's short horizon), then the kernels numba had to compile rather than load.
QUICK_WORK = """
import json, sys
import numba
import envs
from orchestrator.config import load_config
from workloads.baselines import make_baseline
from workloads.demos import demonstrate
from workloads.evaluation.episodes import play
from workloads.search.exhaustive import best_sequence

config = load_config("configs/quick.yaml")
demonstrate(10110, config.ga, horizon=config.horizon, min_margin=config.demos.min_margin)
for policy in ("rule-based", "random"):
    play(make_baseline(policy, 0), 10111, 100)
best_sequence(10112, 12, progress=False)
compiled, loaded = {}, []
for name, module in list(sys.modules.items()):
    if name.split(".")[0] in ("envs", "workloads"):
        for attr, value in vars(module).items():
            if isinstance(value, numba.core.registry.CPUDispatcher):
                if sum(value.stats.cache_misses.values()):
                    compiled[f"{name}.{attr}"] = sum(value.stats.cache_misses.values())
                if sum(value.stats.cache_hits.values()):
                    loaded.append(f"{name}.{attr}")
print(json.dumps({"compiled": compiled, "loaded": loaded}))
"""


@pytest.mark.slow
def test_after_the_kernels_were_compiled_beside_it_the_quick_study_s_work_compiles_nothing(tmp_path, monkeypatch):
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path / "cache"))  # a cold cache
    from workloads.compiled import start_compiling

    assert start_compiling().wait(timeout=600) == 0
    done = subprocess.run([sys.executable, "-c", QUICK_WORK], capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-2000:]
    kernels = json.loads(done.stdout.splitlines()[-1])
    assert kernels["compiled"] == {}
    assert {"envs.core.simulate_batch", "envs.core.env_step"} <= set(kernels["loaded"])  # what it counts is seen
