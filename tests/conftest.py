import os
import shutil
import sys
import tempfile

import pytest

sys.path.insert(0, os.path.dirname(__file__))
os.environ.setdefault("MPLBACKEND", "Agg")
os.environ.setdefault("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER", "0")
os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")

CLUSTER_FIXTURES = frozenset({"ray_local", "cluster", "study", "other_run"})
"""Fixtures that start Ray (the session's local Ray, `ray start` nodes, `evodemo run` on the
Ray it starts): a test that uses one is marked `cluster`."""
SLOW_FIXTURES = frozenset({"tiny_bc_run", "demo_store"})
"""Fixtures that train or generate before the test (seconds to tens of seconds): `slow`."""
ONE_WORKER_FIXTURES = frozenset({"small_study", "study", "cluster"})
"""Module fixtures that build a whole study or start Ray nodes: the tests using one go to one
xdist worker (pyproject's --dist loadgroup), which builds it once instead of once per worker."""


def pytest_collection_modifyitems(items):
    """Marks derived from the fixtures a test uses, so that the fast lane
    (`-m "not slow and not cluster"`) never pays for a cluster or a training it does not see,
    and a study fixture is built on one worker."""
    for item in items:
        used = set(getattr(item, "fixturenames", ()))
        if used & CLUSTER_FIXTURES:
            item.add_marker(pytest.mark.cluster)
        if used & SLOW_FIXTURES:
            item.add_marker(pytest.mark.slow)
        for name in sorted(used & ONE_WORKER_FIXTURES):
            item.add_marker(pytest.mark.xdist_group(name))


@pytest.fixture(scope="session")
def ray_local():
    """A local two-CPU Ray for the whole session, its files in a temporary directory."""
    import ray

    temp_dir = tempfile.mkdtemp(prefix="ray-", dir="/tmp")
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, _temp_dir=temp_dir)
    yield ray
    ray.shutdown()
    shutil.rmtree(temp_dir, ignore_errors=True)


@pytest.fixture(scope="session")
def tiny_bc_run(tmp_path_factory):
    """Demonstrations of the tiny config in ROOT/demos and a BC policy trained on them in
    ROOT/models/bc, for the learners that start from BC."""
    from orchestrator.config import load_config
    from orchestrator.demo_sweep import generate
    from orchestrator.store import DemoStore
    from orchestrator.train_runs import load_demonstrations
    from workloads.learners.shared.training_job import TrainingJob
    from workloads.learners.torch_only.bc import train_bc

    config = load_config(["configs/quick.yaml", "tests/tiny.yaml"])
    root = tmp_path_factory.mktemp("bc-run")
    generate(config, DemoStore(root / "demos", create=True), use_ray=False, progress=False)
    train_bc(
        TrainingJob(
            run_dir=root / "models" / "bc",
            settings=config.train,
            train_seeds=config.train_seeds,
            eval_seeds=config.eval_seeds,
            demonstrations=load_demonstrations(config, str(root / "demos"))[0],
        )
    )
    return root


@pytest.fixture
def saved_figures(monkeypatch):
    """{file stem: Figure} of every figure saved while the test runs (and saved as usual)."""
    from pathlib import Path

    from workloads.evaluation import figures

    saved = {}
    real = figures.save_figure

    def save(figure, path_stem):
        saved[Path(path_stem).name] = figure
        return real(figure, path_stem)

    monkeypatch.setattr(figures, "save_figure", save)
    return saved
