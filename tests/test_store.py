"""The demonstration store: round trip, reruns, crash safety, filters, bad stores."""

import json
import multiprocessing
import os
import shutil
import statistics

import numpy as np
import pyarrow.compute as pc
import pyarrow.dataset as ds
import pyarrow.parquet as pq
import pytest

from orchestrator.config import load_config
from orchestrator.demo_sweep import demo_chunk, generate, provenance
from orchestrator.store import DemoStore, StoreError

QUICK = load_config("configs/quick.yaml")
SEEDS = [10108, 10109, 10110, 10111]


@pytest.fixture(scope="module")
def filled_store(tmp_path_factory):
    store = DemoStore(tmp_path_factory.mktemp("store") / "demos", create=True)
    report = generate(QUICK, store, SEEDS, use_ray=False, progress=False)
    assert report.written == 4 and not report.failed
    return store


def test_round_trip_keeps_every_episode_and_transition(filled_store):
    episodes = filled_store.episodes().sort_by("seed")
    assert episodes["seed"].to_pylist() == SEEDS
    assert episodes["accepted"].to_pylist() == [True] * 4
    transitions = filled_store.transitions()
    assert transitions.num_rows == 400
    first = transitions.filter(pc.field("seed") == 10108)
    assert first["step"].to_pylist() == list(range(100))
    assert pc.sum(first["reward"]).as_py() == pytest.approx(episodes["ga_return"][0].as_py())
    assert first["action"].to_pylist() == episodes["actions"][0].as_py()
    assert len(first["obs"][0].as_py()) == 33


def test_episode_rows_record_settings_versions_and_timings(filled_store):
    row = filled_store.episodes().to_pylist()[0]
    assert json.loads(row["ga_settings"])["population_size"] == 100
    assert json.loads(row["plant_params"])["bale_size"] == 200
    assert row["package_version"] == provenance()["package_version"]
    assert row["wall_s"] > 0 and row["ga_evaluations"] == 2600 and row["settings_id"] == QUICK.demo_settings_id()
    assert len(row["history_max"]) == 26


def test_rerun_skips_stored_seeds(filled_store, tmp_path):
    # A copy: the shared store stays as the other tests expect it, whatever the order.
    store = DemoStore(shutil.copytree(filled_store.location, tmp_path / "demos"))
    report = generate(QUICK, store, SEEDS + [10112], use_ray=False, progress=False)
    assert (report.skipped, report.written) == (4, 1)
    seeds = store.episodes(columns=["seed"])["seed"].to_pylist()
    assert sorted(seeds) == SEEDS + [10112]


def test_filters_select_seeds_and_margins(filled_store):
    margins = dict(zip(*[filled_store.episodes().column(c).to_pylist() for c in ("seed", "margin")], strict=True))
    cut = sorted(margins.values())[2]
    wanted = {s for s, m in margins.items() if m >= cut}
    assert set(filled_store.transitions(min_margin=cut)["seed"].to_pylist()) == wanted
    assert set(filled_store.transitions(seeds=[10109])["seed"].to_pylist()) == {10109}
    assert set(filled_store.transitions(seeds=[10111, 10108])["seed"].to_pylist()) == {10108, 10111}
    assert filled_store.transitions(seeds=[]).num_rows == 0
    assert filled_store.episodes(pc.field("seed") > 10110).num_rows == len([s for s in margins if s > 10110])


def test_to_imitation_gives_transitions_of_the_selection(filled_store):
    transitions = filled_store.to_imitation(seeds=[10108, 10109])
    assert transitions.obs.shape == (200, 33) and transitions.obs.dtype == np.float32
    assert transitions.acts.shape == (200,) and transitions.dones.sum() == 2


def test_plain_pyarrow_reads_the_store_without_this_package(filled_store):
    episodes = ds.dataset(os.path.join(filled_store.root, "episodes"), format="parquet").to_table()
    assert episodes.num_rows >= 4


def test_fingerprint_changes_with_the_selection(filled_store):
    everything = filled_store.fingerprint()
    some = filled_store.fingerprint(seeds=[10108])
    assert some["rows"] == 100 and some["seeds"] == [10108]
    assert some["sha256"] != everything["sha256"]
    assert filled_store.fingerprint(seeds=[10108]) == some


def test_a_crash_while_writing_leaves_no_visible_partial_file(tmp_path, monkeypatch):
    store = DemoStore(tmp_path / "demos", create=True)
    part, _ = demo_chunk([10108], QUICK, QUICK.demo_settings_id(), provenance())

    def crash(*args, **kwargs):
        raise OSError("disk pulled out")

    monkeypatch.setattr(store, "_rename", crash)
    with pytest.raises(OSError):
        store.commit(part)
    leftovers = os.listdir(tmp_path / "demos" / "transitions")
    assert leftovers and all(name.startswith(".") for name in leftovers)
    assert store.episodes().num_rows == 0 and store.transitions().num_rows == 0
    assert ds.dataset(str(tmp_path / "demos" / "transitions"), format="parquet").count_rows() == 0


def test_transitions_without_their_episodes_file_are_ignored(tmp_path):
    store = DemoStore(tmp_path / "demos", create=True)
    part, _ = demo_chunk([10108], QUICK, QUICK.demo_settings_id(), provenance())
    store.commit(part)
    # A crash between the two writes of a commit: the transitions file of part X exists alone.
    pq.write_table(store.transitions().slice(0, 5), os.path.join(store.root, "transitions", "part-orphan.parquet"))
    assert store.transitions().num_rows == 100
    assert store.summary()["transitions"] == 100


def test_summary_means_do_not_depend_on_the_order_parts_were_committed_in(tmp_path):
    # Demonstration tasks commit in the order they finish; five margins whose plain running
    # mean differs by order (checked when this test was written).
    parts = [demo_chunk([seed], QUICK, QUICK.demo_settings_id(), provenance())[0] for seed in [*SEEDS, 10112]]
    summaries = []
    for name, order in (("forward", parts), ("backward", parts[::-1]), ("mixed", [parts[i] for i in (2, 4, 0, 3, 1)])):
        store = DemoStore(tmp_path / name, create=True)
        for part in order:
            store.commit(part)
        summaries.append(store.summary() | {"store": None})
    assert summaries[0] == summaries[1] == summaries[2]
    margins = [part.episodes["margin"][0].as_py() for part in parts]
    assert summaries[0]["mean_margin"] == statistics.fmean(margins)


def test_store_path_that_is_a_file_is_refused(tmp_path):
    path = tmp_path / "file.txt"
    path.write_text("x")
    with pytest.raises(StoreError, match="is a file"):
        DemoStore(path, create=True)


def test_missing_store_explains_how_to_make_one(tmp_path):
    with pytest.raises(StoreError, match="generate demonstrations first"):
        DemoStore(tmp_path / "nothing")


def test_store_of_another_schema_version_is_refused(tmp_path):
    DemoStore(tmp_path / "old", create=True)
    (tmp_path / "old" / "_store.json").write_text(json.dumps({"format": "evodemo-demo-store", "schema_version": 99}))
    with pytest.raises(StoreError, match="schema version 99"):
        DemoStore(tmp_path / "old")


def test_unknown_columns_are_named(filled_store):
    with pytest.raises(Exception, match="unknown episodes column"):
        filled_store.episodes(columns=["seed", "colour"])


def test_a_corrupted_file_is_named_by_readers(tmp_path):
    store = DemoStore(tmp_path / "demos", create=True)
    part, _ = demo_chunk([10108, 10109], QUICK, QUICK.demo_settings_id(), provenance())
    store.commit(part)
    victim = next(iter(store.part_files("episodes").values()))
    with open(victim, "r+b") as handle:
        handle.truncate(100)
    with pytest.raises(StoreError, match=os.path.basename(victim)):
        DemoStore(tmp_path / "demos").episodes()


def _commit_in_process(location, seeds, read_done, other_read_done):
    """Commit `seeds`, pausing after the commit has read what is stored (when it takes a part id)
    until the other writer has read too, or 3 s: without the commit lock both writers then read
    the store before either writes, which is the race the lock exists for."""
    store = DemoStore(location, create=True)
    part, _ = demo_chunk(seeds, QUICK, QUICK.demo_settings_id(), provenance())
    new_part_id = store.new_part_id

    def part_id_after_both_read() -> str:
        read_done.set()
        other_read_done.wait(timeout=3)
        return new_part_id()

    store.new_part_id = part_id_after_both_read
    store.commit(part)


def test_two_writers_with_overlapping_seeds_store_each_seed_once(tmp_path):
    location = str(tmp_path / "shared")
    DemoStore(location, create=True)
    context = multiprocessing.get_context("spawn")
    first_read, second_read = context.Event(), context.Event()
    writers = [
        context.Process(target=_commit_in_process, args=(location, [10108, 10109, 10110], first_read, second_read)),
        context.Process(target=_commit_in_process, args=(location, [10110, 10109, 10111], second_read, first_read)),
    ]
    for w in writers:
        w.start()
    for w in writers:
        w.join(timeout=120)
        assert w.exitcode == 0
    # Read as plain Parquet, not through DemoStore, whose readers would hide a seed stored twice.
    episodes = pq.read_table(os.path.join(location, "episodes"), columns=["seed"])
    transitions = pq.read_table(os.path.join(location, "transitions"), columns=["seed", "step"])
    assert sorted(episodes["seed"].to_pylist()) == [10108, 10109, 10110, 10111]
    assert transitions.num_rows == 400
    assert transitions.group_by(["seed", "step"]).aggregate([]).num_rows == 400
