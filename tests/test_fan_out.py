"""Work fanned out on Ray or run serially fails the same way: an item whose task raises is that
item's failure, recorded, and the other items go on."""

import pytest

import orchestrator.benchmark_runs as benchmark_runs
import orchestrator.demo_sweep as sweep
from orchestrator.benchmark_runs import BENCHMARK, SHORT_HORIZON, read_results, run_benchmark
from orchestrator.config import load_config
from orchestrator.ray_session import FanOut, fan_out
from orchestrator.store import DemoStore, ResultsStore

QUICK = load_config("configs/quick.yaml")
TINY = load_config(["configs/quick.yaml", "tests/tiny.yaml"])


def share_of_task():
    """A task that divides `whole` by the item; made in a function, so that Ray ships it by value."""

    def share_of(part: int, whole: float) -> float:
        return whole / part

    return share_of


def test_in_this_process_an_item_that_raises_yields_its_exception_and_the_others_run():
    with fan_out(use_ray=False) as pool:
        assert pool.workers == 1
        outcomes = list(pool.run(share_of_task(), [1, 0, 4], {"whole": 2.0}))
    assert [item for item, _ in outcomes] == [1, 0, 4]
    assert outcomes[0][1] == 2.0 and outcomes[2][1] == 0.5
    assert isinstance(outcomes[1][1], ZeroDivisionError)


@pytest.mark.slow
def test_on_ray_an_item_that_raises_yields_its_exception_and_the_others_run(ray_local):
    outcomes = dict(FanOut(ray_local).run(share_of_task(), [1, 0, 4], {"whole": 2.0}))
    assert outcomes[1] == 2.0 and outcomes[4] == 0.5
    assert isinstance(outcomes[0], ZeroDivisionError)


def test_a_chunk_whose_task_raises_is_reported_for_its_seeds_and_the_serial_sweep_goes_on(tmp_path, monkeypatch):
    real = sweep.demo_chunk

    def breaks_on_10110(seeds, **shared):
        if 10110 in seeds:
            raise RuntimeError("the chunk's node lost power")
        return real(seeds, **shared)

    monkeypatch.setattr(sweep, "demo_chunk", breaks_on_10110)
    store = DemoStore(tmp_path / "demos", create=True)
    report = sweep.generate(QUICK, store, [10108, 10109, 10110, 10111], use_ray=False, progress=False)
    assert report.failed == {10110: "RuntimeError: the chunk's node lost power"}  # one seed a chunk, serially
    assert report.written == 3
    assert sorted(store.episodes()["seed"].to_pylist()) == [10108, 10109, 10111]


def test_an_agent_whose_task_raises_is_reported_and_the_serial_benchmark_goes_on(tmp_path, monkeypatch):
    real = benchmark_runs.benchmark_rows

    def ga_breaks(spec, *args, **kwargs):
        if spec.name == "ga":
            raise RuntimeError("the GA ran out of memory\nand a traceback")
        return real(spec, *args, **kwargs)

    monkeypatch.setattr(benchmark_runs, "benchmark_rows", ga_breaks)
    report = run_benchmark(TINY, None, tmp_path / "bench", [1], use_ray=False, progress=False)
    failure = "RuntimeError: the GA ran out of memory"
    assert report.failed == {f"{BENCHMARK}/ga": failure, f"{SHORT_HORIZON}/ga": failure}
    table = read_results(ResultsStore(tmp_path / "bench"))
    stored = set(zip(table["study"].to_pylist(), table["agent"].to_pylist(), strict=True))
    assert stored == {
        (BENCHMARK, "random"),
        (BENCHMARK, "rule_based"),
        (SHORT_HORIZON, "random"),
        (SHORT_HORIZON, "rule_based"),
        (SHORT_HORIZON, "optimum"),
    }
    assert report.rows_written == 5
