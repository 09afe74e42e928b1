"""The demonstration store on object storage, against a real S3 API on loopback (moto's server).

What holds there: a file appears whole or not at all (an object appears when its upload
completes), a transitions file counts only when its episodes file exists, and, with no lock,
two sweeps at once may store a seed twice: readers still show it once, verify reports it and
compact removes it. Every path shown to people is a URI that works when pasted.
"""

import os
import shlex
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.fs as pafs
import pyarrow.parquet as pq
import pytest
from s3_server import s3_server  # noqa: F401

from orchestrator.cli import main
from orchestrator.config import load_config
from orchestrator.demo_sweep import demo_chunk, generate, provenance
from orchestrator.store import DemoStore, Location, StoreError, maintenance
from orchestrator.store import files as store_files

TINY = load_config(["configs/quick.yaml", "tests/tiny.yaml"])
SEEDS = list(TINY.demo_seeds)  # 10108-10113


@pytest.fixture(scope="module")
def filled(s3_server):  # noqa: F811
    """An S3 store with the tiny config's seeds, written by a sweep without Ray."""
    uri = s3_server.s3_uri(s3_server.create_bucket(), "demos")
    report = generate(TINY, DemoStore(uri, create=True), use_ray=False, progress=False)
    assert report.written == len(SEEDS) and not report.failed
    return uri


def seeds_of(store: DemoStore) -> list[int]:
    return store.episodes(columns=["seed"])["seed"].to_pylist()


def keys_of(table: pa.Table) -> list[tuple[int, int]]:
    return list(zip(table["seed"].to_pylist(), table["step"].to_pylist(), strict=True))


def part(seeds):
    return demo_chunk(seeds, TINY, TINY.demo_settings_id(), provenance())[0]


def test_a_ray_sweep_on_two_workers_fills_an_s3_store_and_a_rerun_skips_stored_seeds(s3_server, ray_local):  # noqa: F811
    assert ray_local.get(ray_local.remote(lambda: os.environ.get("AWS_ACCESS_KEY_ID")).remote()) == "testing"
    uri = s3_server.s3_uri(s3_server.create_bucket(), "demos")
    report = generate(TINY, DemoStore(uri, create=True), use_ray=True, progress=False)
    assert (report.written, report.skipped, report.failed) == (len(SEEDS), 0, {})
    store = DemoStore(uri)
    episodes = store.episodes().sort_by("seed")
    assert episodes["seed"].to_pylist() == SEEDS
    assert len(store.part_files("episodes")) > 1  # one commit per finished task
    assert store.transitions().num_rows == 100 * sum(episodes["accepted"].to_pylist())
    assert all(node and not node.startswith("local:") for node in episodes["node_id"].to_pylist())
    rerun = generate(TINY, DemoStore(uri), [*SEEDS, 10114], use_ray=True, progress=False)
    assert (rerun.skipped, rerun.written) == (len(SEEDS), 1)
    assert sorted(seeds_of(DemoStore(uri))) == [*SEEDS, 10114]


def test_the_command_line_generates_summarises_and_verifies_an_s3_store(s3_server, capsys):  # noqa: F811
    uri = s3_server.s3_uri(s3_server.create_bucket(), "demos")
    args = ["--config", "configs/quick.yaml", "--config", "tests/tiny.yaml", "--store", uri, "--no-ray"]
    assert main(["demos", "generate", *args]) == 0
    assert main(["demos", "generate", *args]) == 0
    assert f"{len(SEEDS)} already stored, 0 written now" in capsys.readouterr().out
    assert main(["demos", "summary", "--store", uri, "--json"]) == 0
    assert f'"seeds_tried": {len(SEEDS)}' in capsys.readouterr().out
    assert main(["demos", "verify", "--store", uri]) == 0
    assert main(["demos", "query", "--store", uri, "--seeds", "10109", "--format", "csv"]) == 0
    assert capsys.readouterr().out.strip().splitlines()[-1].startswith("10109,")


def test_queries_push_filters_down_to_an_s3_store(filled):
    store = DemoStore(filled)
    margins = dict(zip(*(store.episodes().column(c).to_pylist() for c in ("seed", "margin")), strict=True))
    cut = sorted(margins.values())[2]
    assert set(store.transitions(min_margin=cut)["seed"].to_pylist()) == {s for s, m in margins.items() if m >= cut}
    assert store.episodes(pc.field("seed") > 10110, columns=["seed"]).num_rows == 3
    some = store.transitions(seeds=[10111, 10108], columns=["seed", "step", "reward"])
    assert some.column_names == ["seed", "step", "reward"] and set(some["seed"].to_pylist()) == {10108, 10111}
    assert some["step"].to_pylist()[:3] == [0, 1, 2]  # (seed, step) order
    assert store.transitions(settings_id="another").num_rows == 0


def test_to_imitation_reads_an_s3_store(filled):
    transitions = DemoStore(filled).to_imitation(seeds=[10108, 10109])
    assert transitions.obs.shape == (200, 33) and transitions.obs.dtype == np.float32
    assert transitions.dones.sum() == 2


def test_an_object_is_invisible_until_its_upload_completes(s3_server, filled):  # noqa: F811
    store = DemoStore(filled)
    path = f"{store.root}/episodes/part-9999999999-uploading.parquet"
    stream = store.fs.open_output_stream(path)
    stream.write(b"x" * (12 * 2**20))  # more than a multipart part: parts are uploaded now
    try:
        assert store.fs.get_file_info(path).type == pafs.FileType.NotFound
        assert path not in store.part_files("episodes").values()
        assert sorted(seeds_of(store)) == SEEDS
    finally:
        stream.close()
    assert store.fs.get_file_info(path).size == 12 * 2**20
    store.fs.delete_file(path)


UPLOAD_AND_HANG = """
import sys, time, pyarrow.fs as pafs
fs, path = pafs.FileSystem.from_uri(sys.argv[1])
stream = fs.open_output_stream(path)
stream.write(b"x" * (12 * 2**20))
stream.flush()
print("written", flush=True)
time.sleep(120)
"""


def test_a_writer_killed_mid_upload_leaves_no_visible_file(s3_server):  # noqa: F811
    bucket = s3_server.create_bucket()
    uri = s3_server.s3_uri(bucket, "demos")
    store = DemoStore(uri, create=True)
    target = s3_server.s3_uri(bucket, "demos/episodes/part-9999999999-killed.parquet")
    writer = subprocess.Popen([sys.executable, "-c", UPLOAD_AND_HANG, target], stdout=subprocess.PIPE, text=True)
    try:
        assert writer.stdout.readline().strip() == "written"
        uploads = s3_server.client().list_multipart_uploads(Bucket=bucket).get("Uploads", [])
        assert [u["Key"] for u in uploads] == ["demos/episodes/part-9999999999-killed.parquet"]
    finally:
        os.kill(writer.pid, signal.SIGKILL)
        writer.wait(timeout=30)
    assert store.part_files("episodes") == {} and store.episodes().num_rows == 0
    assert maintenance.verify(store) == []


def test_an_error_while_serialising_a_part_publishes_nothing(s3_server, monkeypatch):  # noqa: F811
    store = DemoStore(s3_server.s3_uri(s3_server.create_bucket(), "demos"), create=True)
    real_write_table = pq.write_table

    def fail_halfway(table, where, **kwargs):
        real_write_table(table.slice(0, 1), where, **kwargs)  # bytes of a valid file, then a failure
        raise OSError("disk pulled out")

    monkeypatch.setattr(store_files.pq, "write_table", fail_halfway)
    with pytest.raises(OSError, match="disk pulled out"):
        store.commit(part([10108]))
    monkeypatch.undo()
    everything = store.fs.get_file_info(pafs.FileSelector(store.root, recursive=True))
    assert [i.base_name for i in everything if i.type == pafs.FileType.File] == ["_store.json"]
    assert store.part_files("episodes") == {} and store.part_files("transitions") == {}


def test_a_transitions_file_counts_only_when_its_episodes_file_exists(s3_server):  # noqa: F811
    store = DemoStore(s3_server.s3_uri(s3_server.create_bucket(), "demos"), create=True)
    store.commit(part([10108]))
    orphan = store.transitions().slice(0, 5)
    with store.fs.open_output_stream(f"{store.root}/transitions/part-9999999999-orphan.parquet") as stream:
        pq.write_table(orphan, stream)
    assert store.transitions().num_rows == 100 and store.summary()["transitions"] == 100
    assert [p["problem"] for p in maintenance.verify(store)] == ["transitions without their episodes file"]


def _race(uri: str, parts: list) -> None:
    """Commit `parts` from two writers at once, each past its check for stored seeds before
    either writes: what two sweeps on two machines can do where there is no lock."""
    barrier = threading.Barrier(len(parts), timeout=60)
    errors = []

    def commit(one_part) -> None:
        store = DemoStore(uri)
        write_part = store._write_part

        def write_after_the_other_checked(*args):
            barrier.wait()
            write_part(*args)

        store._write_part = write_after_the_other_checked
        try:
            store.commit(one_part)
        except Exception as error:  # reported below, in the test's thread
            errors.append(error)

    writers = [threading.Thread(target=commit, args=(p,)) for p in parts]
    for writer in writers:
        writer.start()
    for writer in writers:
        writer.join(timeout=120)
    assert not errors, errors


def test_two_sweeps_at_once_may_store_a_seed_twice_readers_show_it_once_and_compact_removes_it(s3_server):  # noqa: F811
    uri = s3_server.s3_uri(s3_server.create_bucket(), "demos")
    DemoStore(uri, create=True)
    _race(uri, [part([10108, 10109]), part([10109, 10110])])
    store = DemoStore(uri)
    stored = pa.concat_tables(
        pq.read_table(path, filesystem=store.fs, columns=["seed"]) for path in store.part_files("episodes").values()
    )
    assert sorted(stored["seed"].to_pylist()) == [10108, 10109, 10109, 10110]  # no lock: stored twice
    assert sorted(seeds_of(store)) == [10108, 10109, 10110]  # readers show it once
    transitions = store.transitions()
    assert len(keys_of(transitions)) == len(set(keys_of(transitions))) == 300
    before = store.fingerprint()
    problems = maintenance.verify(store)
    assert [p["problem"] for p in problems] == [
        f"seed 10109 (settings {TINY.demo_settings_id()}) is in 2 parts; readers use one"
    ]
    outcome = maintenance.compact(store)
    assert outcome["files_after"] == 2 and maintenance.verify(DemoStore(uri)) == []
    assert DemoStore(uri).fingerprint() == before
    compacted = pafs.FileSystem.from_uri(outcome["moved_to"])
    assert len(compacted[0].get_file_info(pafs.FileSelector(compacted[1], recursive=True))) >= 4


def test_two_concurrent_sweeps_store_every_seed_and_readers_show_each_once(s3_server):  # noqa: F811
    uri = s3_server.s3_uri(s3_server.create_bucket(), "demos")
    DemoStore(uri, create=True)
    reports = {}

    def sweep(name, seeds):
        reports[name] = generate(TINY, DemoStore(uri), seeds, use_ray=False, progress=False)

    sweeps = [
        threading.Thread(target=sweep, args=("a", range(10108, 10116))),
        threading.Thread(target=sweep, args=("b", range(10112, 10120))),
    ]
    for thread in sweeps:
        thread.start()
    for thread in sweeps:
        thread.join(timeout=300)
    assert not reports["a"].failed and not reports["b"].failed
    store = DemoStore(uri)
    assert sorted(seeds_of(store)) == list(range(10108, 10120))
    assert all("readers use one" in p["problem"] for p in maintenance.verify(store))
    maintenance.compact(store)
    assert maintenance.verify(DemoStore(uri)) == [] and sorted(seeds_of(DemoStore(uri))) == list(range(10108, 10120))


def test_verify_names_damaged_and_foreign_files_by_pasteable_uris_and_repair_moves_them_aside(s3_server, capsys):  # noqa: F811
    bucket = s3_server.create_bucket()
    uri = s3_server.s3_uri(bucket, "demos")
    store = DemoStore(uri, create=True)
    store.commit(part([10108, 10109]))
    store.commit(part([10110]))
    fs = store.fs
    truncated = f"{store.root}/episodes/part-9999999998-truncated.parquet"
    with fs.open_output_stream(truncated) as stream:
        stream.write(b"PAR1 and no footer")
    foreign = f"{store.root}/episodes/part-9999999999-foreign.parquet"
    with fs.open_output_stream(foreign) as stream:
        pq.write_table(pa.table({"seed": ["x"], "colour": [1]}), stream)
    with pytest.raises(StoreError, match="part-9999999998-truncated.parquet"):
        DemoStore(uri).episodes()
    assert main(["demos", "verify", "--store", uri]) == 1
    lines = capsys.readouterr().out.splitlines()
    shown = s3_server.s3_uri(bucket, "demos/episodes/part-9999999999-foreign.parquet")
    assert any(line.startswith(f"{shown}: its columns do not match the store schema") for line in lines)
    for line in lines[:-1]:
        fs_of_line, path = pafs.FileSystem.from_uri(line.split(": ", 1)[0])
        assert fs_of_line.get_file_info(path).type == pafs.FileType.File  # the URI works when pasted
    assert main(["demos", "verify", "--store", uri, "--repair"]) == 0
    quarantine = s3_server.s3_uri(bucket, "demos/_quarantine/episodes/part-9999999999-foreign.parquet")
    assert f"moved {shown} -> {quarantine}" in capsys.readouterr().out
    assert sorted(seeds_of(DemoStore(uri))) == [10108, 10109, 10110]
    assert maintenance.verify(DemoStore(uri)) == []


def test_sub_paths_of_an_s3_location_keep_the_query_after_the_path(s3_server):  # noqa: F811
    uri = s3_server.s3_uri("demos-bucket", "demos")
    place = Location.parse(uri)
    assert place.child("_compacted").text == s3_server.s3_uri("demos-bucket", "demos/_compacted")
    assert place.shown("demos-bucket/demos/episodes/part-1.parquet") == s3_server.s3_uri(
        "demos-bucket", "demos/episodes/part-1.parquet"
    )
    assert Location.parse("runs/demos").child("_compacted").text == os.path.join("runs", "demos", "_compacted")


def test_compact_reports_where_the_old_files_went_as_a_uri_that_opens(filled, s3_server):  # noqa: F811
    outcome = maintenance.compact(DemoStore(filled))
    compaction = outcome["moved_to"].split("/_compacted/", 1)[1].split("?", 1)[0]
    assert outcome["moved_to"] == filled.replace("/demos?", f"/demos/_compacted/{compaction}?")
    fs, path = pafs.FileSystem.from_uri(outcome["moved_to"])
    assert len(fs.get_file_info(pafs.FileSelector(path, recursive=True))) >= outcome["files_before"]
    assert sorted(seeds_of(DemoStore(filled))) == SEEDS


def test_the_hint_for_a_missing_s3_store_is_a_command_that_works_when_pasted(s3_server):  # noqa: F811
    uri = s3_server.s3_uri(s3_server.create_bucket(), "nothing-here")
    with pytest.raises(StoreError) as raised:
        DemoStore(uri)
    command = str(raised.value).split("generate demonstrations first: ", 1)[1]
    assert shlex.split(command)[-1] == uri


def test_reads_wait_out_a_compaction_that_moves_files_under_them(filled):
    store = DemoStore(filled)
    assert sorted(seeds_of(store)) == SEEDS  # this reader has listed and opened the parts
    maintenance.compact(DemoStore(filled))
    started = time.perf_counter()
    assert (
        sorted(seeds_of(store)) == SEEDS and store.transitions().num_rows == DemoStore(filled).summary()["transitions"]
    )
    assert time.perf_counter() - started < 10
