"""Files in a store's tables that are not its parts: readers name them, repair moves them aside."""

import json

import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from orchestrator.cli import main
from orchestrator.config import load_config
from orchestrator.demo_sweep import demo_chunk, provenance
from orchestrator.store import (
    EPISODES_SCHEMA,
    FORMAT,
    SCHEMA_VERSION,
    TRANSITIONS_SCHEMA,
    DemoStore,
    StoreError,
    maintenance,
)

TINY = load_config(["configs/quick.yaml", "tests/tiny.yaml"])


def part(seeds):
    return demo_chunk(seeds, TINY, TINY.demo_settings_id(), provenance())[0]


@pytest.fixture
def store(tmp_path):
    store = DemoStore(tmp_path / "demos", create=True)
    store.commit(part([10108, 10109]))
    return store


def another_tool_s_table(store: DemoStore | None = None) -> pa.Table:
    return pa.table({"seed": ["10108"], "colour": [1]})


def episodes_with_a_retyped_column(store: DemoStore) -> pa.Table:
    episodes = store.episodes()
    return episodes.set_column(episodes.schema.get_field_index("margin"), "margin", pa.array(["high"] * 2))


def transitions_in_the_episodes_table(store: DemoStore) -> pa.Table:
    return store.transitions()


@pytest.mark.parametrize(
    "make, detail",
    [
        (another_tool_s_table, "missing settings_id"),
        (episodes_with_a_retyped_column, "margin is string, not double"),
        (transitions_in_the_episodes_table, "missing ga_return"),
    ],
)
def test_a_parquet_file_of_another_schema_is_named_by_summary_and_query(store, make, detail, capsys):
    foreign = store.place.child("episodes", "part-9999999999-foreign.parquet").path
    pq.write_table(make(store), foreign)
    for command in ("summary", "query"):
        assert main(["demos", command, "--store", store.location]) == 2
        error = capsys.readouterr().err.strip()
        assert len(error.splitlines()) == 1
        assert "part-9999999999-foreign.parquet: its columns do not match the store schema" in error
        assert detail in error and "evodemo demos verify" in error
    with pytest.raises(StoreError, match=detail):
        DemoStore(store.location).transitions()


def test_verify_repair_moves_a_foreign_parquet_file_aside_and_readers_work_again(store, capsys):
    foreign = store.place.child("episodes", "part-9999999999-foreign.parquet")
    pq.write_table(another_tool_s_table(), foreign.path)
    assert main(["demos", "verify", "--store", store.location]) == 1
    assert f"{foreign.path}: its columns do not match the store schema" in capsys.readouterr().out
    assert main(["demos", "verify", "--store", store.location, "--repair"]) == 0
    quarantined = store.place.child("_quarantine", "episodes", "part-9999999999-foreign.parquet").path
    assert pq.read_table(quarantined).column_names == ["seed", "colour"]  # moved, never deleted
    assert sorted(DemoStore(store.location).episodes()["seed"].to_pylist()) == [10108, 10109]


def test_a_parquet_file_that_is_not_a_part_is_ignored_by_readers_and_reported_by_verify(store):
    other = store.place.child("transitions", "exported.parquet").path
    pq.write_table(another_tool_s_table(), other)
    assert DemoStore(store.location).transitions().num_rows == 200  # pandas reading the directory would fail
    (problem,) = maintenance.verify(DemoStore(store.location))
    assert problem["file"] == other and problem["problem"].startswith("not a part of the store")
    assert maintenance.repair(DemoStore(store.location)) == [
        (other, store.place.child("_quarantine", "transitions", "exported.parquet").path)
    ]
    assert maintenance.verify(DemoStore(store.location)) == []


def test_a_store_written_by_plain_pyarrow_in_the_version_1_layout_reads_the_same(tmp_path, store):
    """The layout is the format: files a version-1 writer made read the same with this package."""
    copy = tmp_path / "written-elsewhere"
    for table, schema in (("episodes", EPISODES_SCHEMA), ("transitions", TRANSITIONS_SCHEMA)):
        (copy / table).mkdir(parents=True)
        for part_id, path in store.part_files(table).items():
            rows = pq.read_table(path).cast(schema)
            pq.write_table(rows, copy / table / f"part-{part_id}.parquet", compression="zstd")
    (copy / "_store.json").write_text(json.dumps({"format": FORMAT, "schema_version": SCHEMA_VERSION}))
    assert DemoStore(copy).fingerprint() | {"store": ""} == store.fingerprint() | {"store": ""}
    assert DemoStore(copy).summary() | {"store": ""} == store.summary() | {"store": ""}
    assert DemoStore(copy).episodes().sort_by("seed").equals(store.episodes().sort_by("seed"))
