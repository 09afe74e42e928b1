"""Readers between the steps of writers on a local store: every commit and every compaction is
stopped after each file it publishes, moves or swaps, and pandas and this package's readers read
the store right there. No reader sees a partial file, a seed twice, transitions of a part not yet
committed, or a seed that an earlier read returned go missing."""

import threading

import pandas as pd
import pytest

from orchestrator.config import load_config
from orchestrator.demo_sweep import demo_chunk, provenance
from orchestrator.store import DemoStore, maintenance
from orchestrator.store import demo_store as demo_store_module

TINY = load_config(["configs/quick.yaml", "tests/tiny.yaml"])
FIRST_SEEDS = [10108, 10109, 10110, 10111]
LATER_SEEDS = [10112, 10113]
WAIT_S = 10


class Readers:
    """pandas on the table directories and one DemoStore kept open (with its caches), reading at
    each step of the writers; what the DemoStore reader saw so far, and the steps read at."""

    def __init__(self, location):
        self.location = location
        self.ours = DemoStore(location)
        self.seen_seeds: set[int] = set()
        self.seen_steps: set[tuple[int, int]] = set()
        self.steps: list[str] = []
        self.across_the_swaps: threading.Thread | None = None

    def check(self, step: str, plain_readers: bool = True) -> None:
        self.steps.append(step)
        self.check_ours(step, self.ours.episodes(columns=["seed", "accepted"]), self.read_transitions())
        if plain_readers:
            self.check_plain(step)

    def check_plain(self, step: str) -> None:
        episodes, transitions = (
            pd.read_parquet(self.location / table, columns=columns)
            if list((self.location / table).glob("part-*"))  # pandas refuses a directory without files
            else pd.DataFrame(columns=columns)
            for table, columns in (("episodes", ["seed"]), ("transitions", ["seed", "step"]))
        )
        assert not episodes["seed"].duplicated().any(), f"{step}: pandas saw a seed twice"
        assert not transitions.duplicated().any(), f"{step}: pandas saw a (seed, step) twice"

    def read_transitions(self) -> set[tuple[int, int]]:
        table = self.ours.transitions(columns=["seed", "step"])
        steps = list(zip(table["seed"].to_pylist(), table["step"].to_pylist(), strict=True))
        assert len(steps) == len(set(steps)), "a (seed, step) twice in the transitions"
        return set(steps)

    def check_ours(self, step: str, episodes, steps: set[tuple[int, int]]) -> None:
        seeds = episodes["seed"].to_pylist()
        accepted = {s for s, a in zip(seeds, episodes["accepted"].to_pylist(), strict=True) if a}
        assert len(seeds) == len(set(seeds)), f"{step}: a seed twice in the episodes"
        assert {seed for seed, _ in steps} == accepted, f"{step}: transitions of other seeds than the accepted ones"
        assert self.seen_seeds <= set(seeds), f"{step}: seeds vanished: {sorted(self.seen_seeds - set(seeds))}"
        assert self.seen_steps <= steps, f"{step}: transitions vanished"
        self.seen_seeds, self.seen_steps = set(seeds), steps


@pytest.fixture
def readers_at_each_step(tmp_path, monkeypatch):
    """Readers called after each file a writer publishes in a table, each file a compaction moves
    aside and each directory swap. Between the two swaps of a compaction a DemoStore read of the
    transitions cannot finish (the episodes are old, the transitions new): it is started there, and
    the compaction goes on only once that read has met the half-swapped store and waits to retry."""
    location = tmp_path / "demos"
    DemoStore(location, create=True)
    readers = Readers(location)
    live = {table: str(location.resolve() / table) for table in ("episodes", "transitions")}
    plain_readers = {"too": True}
    real_rename, real_exchange, real_move_aside = (
        DemoStore._rename,
        maintenance.exchange_directories,
        (maintenance._move_aside),
    )
    real_sleep = demo_store_module.time.sleep
    retrying, episodes_swapped, across_the_swaps = threading.Event(), threading.Event(), []

    def rename_then_read(store, source, target):
        real_rename(store, source, target)
        if target.rsplit("/", 1)[0] in live.values() and store is not readers.ours:
            readers.check(f"published {target.rsplit('/', 2)[-2]}/{target.rsplit('/', 1)[-1]}", plain_readers["too"])

    def retry_after_the_episodes_swap(seconds):
        if threading.current_thread().name == "across-the-swaps":
            retrying.set()
            assert episodes_swapped.wait(WAIT_S)
        real_sleep(seconds)

    def read_across_the_swaps():
        episodes = readers.ours.episodes(columns=["seed", "accepted"])
        across_the_swaps.append((episodes, readers.read_transitions()))

    def exchange_then_read(first, second):
        swapped = real_exchange(first, second)
        if first == live["transitions"]:
            reader = threading.Thread(target=read_across_the_swaps, name="across-the-swaps")
            reader.start()
            assert retrying.wait(WAIT_S), "a transitions read between the swaps did not notice them"
            readers.steps.append("between the swaps")
            readers.check_plain("between the swaps")
            readers.across_the_swaps = reader
        elif first == live["episodes"]:
            episodes_swapped.set()
            if readers.across_the_swaps is not None:
                readers.across_the_swaps.join(WAIT_S)
                readers.check_ours("across the swaps", *across_the_swaps.pop())
            readers.check("swapped episodes")
        return swapped

    def move_aside_then_read(store, path, area):
        target = real_move_aside(store, path, area)
        readers.check(f"moved {path.rsplit('/', 2)[-2]}/{path.rsplit('/', 1)[-1]} aside", plain_readers["too"])
        return target

    monkeypatch.setattr(DemoStore, "_rename", rename_then_read)
    monkeypatch.setattr(maintenance, "exchange_directories", exchange_then_read)
    monkeypatch.setattr(maintenance, "_move_aside", move_aside_then_read)
    monkeypatch.setattr(demo_store_module.time, "sleep", retry_after_the_episodes_swap)
    readers.plain_readers = plain_readers
    return readers


def commit(location, seed):
    DemoStore(location).commit(demo_chunk([seed], TINY, TINY.demo_settings_id(), provenance())[0])


def test_readers_between_the_steps_of_commits_and_a_compaction_see_whole_files_each_seed_once(readers_at_each_step):
    readers = readers_at_each_step
    for seed in FIRST_SEEDS:
        commit(readers.location, seed)
    maintenance.compact(DemoStore(readers.location))
    assert "between the swaps" in readers.steps and "swapped episodes" in readers.steps
    for seed in LATER_SEEDS:
        commit(readers.location, seed)
    readers.check("end")
    assert readers.seen_seeds == set(FIRST_SEEDS + LATER_SEEDS)
    assert sum(step.startswith("published episodes/") for step in readers.steps) == 6
    assert maintenance.verify(DemoStore(readers.location)) == []


def test_readers_of_this_package_see_each_seed_once_while_a_compaction_without_a_swap_moves_parts(
    readers_at_each_step, monkeypatch
):
    readers = readers_at_each_step
    for seed in FIRST_SEEDS:
        commit(readers.location, seed)
    # Where directories cannot be swapped the new parts are published beside the old ones: plain
    # readers then see seeds twice for a moment (documented), this package's readers do not.
    monkeypatch.setattr(maintenance, "exchange_directories", lambda first, second: False)
    readers.plain_readers["too"] = False
    maintenance.compact(DemoStore(readers.location))
    assert sum(step.startswith("moved episodes/") for step in readers.steps) == 4
    assert readers.seen_seeds == set(FIRST_SEEDS)
    assert maintenance.verify(DemoStore(readers.location)) == []
