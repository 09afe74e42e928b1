"""The demonstration sweep on Ray: a local two-CPU cluster, and `ray job submit` to a real head."""

from dataclasses import replace

import pytest
from ray_cluster import LocalCluster

import orchestrator.demo_sweep as sweep
from orchestrator.config import load_config
from orchestrator.store import DemoStore

QUICK = load_config("configs/quick.yaml")


@pytest.mark.slow
def test_sweep_on_a_two_cpu_ray_stores_every_seed_once(ray_local, tmp_path):
    store = DemoStore(tmp_path / "demos", create=True)
    seeds = list(range(10108, 10120))
    report = sweep.generate(QUICK, store, seeds, progress=False)
    assert report.written == 12 and not report.failed
    episodes = store.episodes()
    assert sorted(episodes["seed"].to_pylist()) == seeds
    node_ids = set(episodes["node_id"].to_pylist())
    assert node_ids == {ray_local.get_runtime_context().get_node_id()}
    serial = DemoStore(tmp_path / "serial", create=True)
    sweep.generate(QUICK, serial, seeds, use_ray=False, progress=False)
    ray_returns = dict(zip(episodes["seed"].to_pylist(), episodes["ga_return"].to_pylist(), strict=True))
    serial_episodes = serial.episodes()
    for seed, value in zip(serial_episodes["seed"].to_pylist(), serial_episodes["ga_return"].to_pylist(), strict=True):
        assert ray_returns[seed] == value  # a seed fully determines the result, wherever it runs


def test_a_failing_seed_is_reported_and_the_sweep_goes_on(tmp_path, monkeypatch):
    real = sweep.demonstrate

    def flaky(seed, *args, **kwargs):
        if seed == 10110:
            raise RuntimeError("sensor on fire")
        return real(seed, *args, **kwargs)

    monkeypatch.setattr(sweep, "demonstrate", flaky)
    store = DemoStore(tmp_path / "demos", create=True)
    report = sweep.generate(QUICK, store, [10108, 10109, 10110, 10111], use_ray=False, progress=False)
    assert report.failed == {10110: "RuntimeError: sensor on fire"}
    assert sorted(store.episodes()["seed"].to_pylist()) == [10108, 10109, 10111]


def test_rejected_seeds_are_stored_with_accepted_false_and_no_transitions(tmp_path):
    # A margin no GA reaches: every seed is tried and rejected.
    strict = replace(QUICK, demos=replace(QUICK.demos, min_margin=1000.0))
    store = DemoStore(tmp_path / "demos", create=True)
    report = sweep.generate(strict, store, [10108, 10109, 10110], use_ray=False, progress=False)
    assert (report.written, report.accepted) == (3, 0) and not report.failed
    episodes = store.episodes(columns=["seed", "accepted", "margin", "ga_return", "rule_based_return"])
    assert sorted(episodes["seed"].to_pylist()) == [10108, 10109, 10110]
    assert episodes["accepted"].to_pylist() == [False] * 3
    assert all(0 < m < 1000.0 for m in episodes["margin"].to_pylist())  # measured, and below the bar
    assert store.transitions().num_rows == 0 and not store.part_files("transitions")
    summary = store.summary()
    assert (summary["seeds_tried"], summary["seeds_accepted"], summary["acceptance_rate"]) == (3, 0, 0.0)
    again = sweep.generate(strict, store, [10108, 10109, 10110], use_ray=False, progress=False)
    assert (again.skipped, again.written) == (3, 0)  # a rejected seed is tried once, like an accepted one


def test_chunks_are_coarse_but_keep_every_worker_busy():
    assert sweep.chunk_size_for(240, 2) == 30
    assert sweep.chunk_size_for(10_000, 2) == sweep.MAX_CHUNK
    assert sweep.chunk_size_for(3, 8) == 1
    assert sweep.chunk_size_for(100, 2, requested=7) == 7


@pytest.mark.cluster
@pytest.mark.slow
def test_ray_job_submit_runs_a_sweep_on_a_real_head(tmp_path):
    cluster = LocalCluster(tmp_path)
    try:
        cluster.start_head(num_cpus=2)
        store = tmp_path / "store"
        result = cluster.run(
            [
                "ray",
                "job",
                "submit",
                "--address",
                cluster.dashboard_url,
                "--working-dir",
                ".",
                "--",
                "evodemo",
                "demos",
                "generate",
                "--config",
                "configs/quick.yaml",
                "--seeds",
                "10108-10113",
                "--store",
                str(store),
                "--address",
                "auto",
            ],
            timeout=400,
        )
        assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
        assert "succeeded" in (result.stdout + result.stderr)
        episodes = DemoStore(store).episodes()
        assert sorted(episodes["seed"].to_pylist()) == list(range(10108, 10114))
        accepted = [s for s, a in zip(episodes["seed"].to_pylist(), episodes["accepted"].to_pylist(), strict=True) if a]
        assert DemoStore(store).transitions().num_rows == 100 * len(accepted)
    finally:
        cluster.stop()
