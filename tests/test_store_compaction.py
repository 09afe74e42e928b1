"""Compaction of a local store: each table directory is swapped whole, and a compaction stopped
at any step leaves a store that readers read and `demos verify --repair` finishes."""

import os

import pytest

from orchestrator.config import load_config
from orchestrator.demo_sweep import demo_chunk, generate, provenance
from orchestrator.store import DemoStore, StoreError, maintenance

TINY = load_config(["configs/quick.yaml", "tests/tiny.yaml"])
SEEDS = [10108, 10109, 10110, 10111]


@pytest.fixture
def store(tmp_path):
    store = DemoStore(tmp_path / "demos", create=True)
    for seed in SEEDS:
        store.commit(demo_chunk([seed], TINY, TINY.demo_settings_id(), provenance())[0])
    return store


def table_inode(store: DemoStore, table: str) -> int:
    return os.stat(store.place.child(table).path).st_ino


def test_compaction_replaces_each_table_directory_in_one_step(store):
    before = store.fingerprint()
    inodes = {table: table_inode(store, table) for table in ("episodes", "transitions")}
    outcome = maintenance.compact(DemoStore(store.location))
    assert {table: table_inode(store, table) for table in inodes} != inodes  # new directories, swapped in
    assert (outcome["files_before"], outcome["files_after"]) == (8, 2)
    assert os.path.dirname(outcome["moved_to"]) == store.place.child("_compacted").text
    assert len(os.listdir(os.path.join(outcome["moved_to"], "episodes"))) == 4
    assert DemoStore(store.location).fingerprint() == before and maintenance.verify(DemoStore(store.location)) == []
    assert not [name for name in os.listdir(store.root) if name.startswith(".")]


def test_a_compaction_stopped_between_its_two_swaps_is_finished_by_repair(store, monkeypatch):
    before = store.fingerprint()
    real_exchange = maintenance.exchange_directories

    def stop_before_the_episodes_swap(first, second):
        if first == store.place.child("episodes").path:
            raise KeyboardInterrupt  # the process stops after swapping the transitions directory
        return real_exchange(first, second)

    monkeypatch.setattr(maintenance, "exchange_directories", stop_before_the_episodes_swap)
    with pytest.raises(KeyboardInterrupt):
        maintenance.compact(DemoStore(store.location))
    monkeypatch.undo()
    assert sorted(DemoStore(store.location).episodes()["seed"].to_pylist()) == SEEDS
    with pytest.raises(StoreError, match="evodemo demos verify"):
        DemoStore(store.location).transitions()
    (problem,) = maintenance.verify(DemoStore(store.location))
    assert problem["problem"].startswith("a compaction that did not finish")
    with pytest.raises(StoreError, match="did not finish"):
        maintenance.compact(DemoStore(store.location))
    maintenance.repair(DemoStore(store.location))
    assert maintenance.verify(DemoStore(store.location)) == []
    assert DemoStore(store.location).fingerprint() == before
    assert len(DemoStore(store.location).part_files("transitions")) == 1


def test_a_compaction_stopped_before_its_swaps_leaves_the_store_as_it_was(store, monkeypatch):
    before = store.fingerprint()

    def stop(*args):
        raise KeyboardInterrupt

    monkeypatch.setattr(maintenance, "_publish_by_exchange", stop)
    with pytest.raises(KeyboardInterrupt):
        maintenance.compact(DemoStore(store.location))
    monkeypatch.undo()
    assert DemoStore(store.location).fingerprint() == before
    (problem,) = maintenance.verify(DemoStore(store.location))
    assert problem["repair"] == "finish the compaction"
    ((source, target),) = maintenance.repair(DemoStore(store.location))
    assert os.path.basename(source).startswith(".compact-") and "_quarantine" in target
    assert maintenance.verify(DemoStore(store.location)) == [] and DemoStore(store.location).fingerprint() == before


def test_an_error_while_compacting_removes_the_staged_copies(store, monkeypatch):
    def fail(*args, **kwargs):
        raise OSError("disk full")

    monkeypatch.setattr(maintenance, "_write_compacted", fail)
    with pytest.raises(OSError, match="disk full"):
        maintenance.compact(DemoStore(store.location))
    assert not [name for name in os.listdir(store.root) if name.startswith(".compact-")]
    assert maintenance.verify(DemoStore(store.location)) == []


def test_a_damaged_transitions_file_is_moved_aside_with_its_episodes_so_a_rerun_makes_them_again(store):
    victim = sorted(store.part_files("transitions").values())[0]
    with open(victim, "r+b") as handle:
        handle.truncate(100)
    problems = maintenance.verify(DemoStore(store.location))
    assert {os.path.basename(p["file"]) for p in problems} == {os.path.basename(victim)}
    assert len(problems) == 2  # the transitions file, and the episodes file that commits it
    maintenance.repair(DemoStore(store.location), problems)
    assert maintenance.verify(DemoStore(store.location)) == []
    report = generate(TINY, DemoStore(store.location), SEEDS, use_ray=False, progress=False)
    assert report.written == 1  # the seed whose transitions were damaged
    assert os.path.isfile(victim.replace("/transitions/", "/_quarantine/transitions/"))  # moved, never deleted
