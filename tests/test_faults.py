"""Faults: killed workers and drivers, concurrent writers, damaged files. Nothing is lost or doubled.

Nothing here is timed by sleeping: a process is killed while a hook holds it at a known point
(it wrote a marker and waits), and concurrent commits are made to overlap by holding the first
writer inside its commit until the second is blocked on the lock, or, without the lock, inside
its own commit.
"""

import contextlib
import errno
import hashlib
import os
import signal
import subprocess
import sys
import threading
import time
from collections import Counter
from pathlib import Path

import pyarrow as pa
import pyarrow.dataset as ds
import pyarrow.parquet as pq
import pytest

import orchestrator.demo_sweep as sweep
from orchestrator.benchmark_runs import BENCHMARK, SHORT_HORIZON, latest_results, read_results, run_benchmark
from orchestrator.cli import main
from orchestrator.config import load_config
from orchestrator.demo_sweep import generate
from orchestrator.store import DemoStore, ResultsStore, StoreError, maintenance, seed_filter
from orchestrator.train_runs import train
from workloads.run_layout import run_path

QUICK = load_config("configs/quick.yaml")
TINY_FILES = ["configs/quick.yaml", "tests/tiny.yaml"]
CHUNKED_FILES = [*TINY_FILES, "tests/small-chunks.yaml"]
TINY = load_config(TINY_FILES)
CHUNKED = load_config(CHUNKED_FILES)

# Run in a child process: `evodemo ARGV` whose N-th call of MODULE.FUNCTION writes MARKER and
# waits, so that the test kills the driver at a known point (after N - 1 calls finished).
HELD_AT_A_CALL = """
import importlib, sys, time
module_name, function, held_call, marker = sys.argv[1:5]
module = importlib.import_module(module_name)
real, calls = getattr(module, function), []

def held(*args, **kwargs):
    calls.append(args)
    if len(calls) == int(held_call):
        open(marker, "w").write(repr(args[0]))
        time.sleep(600)
    return real(*args, **kwargs)

setattr(module, function, held)
from orchestrator.cli import main
sys.exit(main(sys.argv[5:]))
"""


def config_args(files: list[str]) -> list[str]:
    return [arg for path in files for arg in ("--config", path)]


def start(args, tmp_path) -> subprocess.Popen:
    log = open(tmp_path / f"log-{time.time_ns()}.txt", "w")  # noqa: SIM115 - closed with the process
    return subprocess.Popen(args, stdout=log, stderr=subprocess.STDOUT, start_new_session=True)


def start_held(tmp_path, function: str, held_call: int, argv: list[str]) -> tuple[subprocess.Popen, Path]:
    """`evodemo ARGV` in a child process held at the `held_call`-th call of `function` ('module:name')."""
    marker = tmp_path / f"held-{time.time_ns()}"
    module_name, name = function.split(":")
    args = [sys.executable, "-c", HELD_AT_A_CALL, module_name, name, str(held_call), str(marker), *argv]
    return start(args, tmp_path), marker


def kill_held(process: subprocess.Popen, marker: Path) -> None:
    """Kill the driver once it is held at its hook (it is alive and waiting there)."""
    wait_for(marker.is_file, alive=lambda: process.poll() is None)
    assert process.poll() is None
    os.killpg(process.pid, signal.SIGKILL)
    process.wait(timeout=30)


def wait_for(condition, timeout: float = 240, alive=None) -> None:
    """Poll `condition`; fail at once when `alive()` says the process or thread doing the work ended."""
    deadline = time.time() + timeout
    while time.time() < deadline:
        if condition():
            return
        if alive is not None and not alive():
            if condition():
                return
            raise AssertionError("the process or thread ended before the condition held")
        time.sleep(0.05)
    raise TimeoutError("condition not reached")


def seeds_in(location) -> list[int]:
    return DemoStore(location).episodes(columns=["seed"])["seed"].to_pylist()


def stored_copies(location) -> Counter:
    """How many episodes rows each seed has in the part files themselves (readers show one)."""
    store = DemoStore(location)
    files = store.part_files("episodes").values()
    return Counter(seed for path in files for seed in pq.read_table(path, columns=["seed"])["seed"].to_pylist())


def file_digests(directory: Path, pattern: str = "part-*.parquet") -> dict[str, str]:
    """{relative path: sha256} of the files below a directory matching `pattern`."""
    return {
        str(path.relative_to(directory)): hashlib.sha256(path.read_bytes()).hexdigest()
        for path in sorted(directory.rglob(pattern))
        if path.is_file()
    }


def test_verify_names_a_truncated_file_and_repair_moves_it_aside(tmp_path, capsys):
    store = DemoStore(tmp_path / "demos", create=True)
    generate(QUICK, store, [10108, 10109], use_ray=False, progress=False)
    generate(QUICK, store, [10110], use_ray=False, progress=False)
    victim = sorted(store.part_files("episodes").values())[0]
    Path(victim).write_bytes(Path(victim).read_bytes()[:200])
    assert main(["demos", "verify", "--store", str(tmp_path / "demos")]) == 1
    out = capsys.readouterr().out
    assert os.path.basename(victim) in out and "unreadable Parquet" in out
    with pytest.raises(StoreError, match=os.path.basename(victim)):
        DemoStore(tmp_path / "demos").episodes()
    assert main(["demos", "verify", "--store", str(tmp_path / "demos"), "--repair"]) == 0
    quarantined = list((tmp_path / "demos" / "_quarantine").rglob("*.parquet"))
    assert {p.name for p in quarantined} >= {os.path.basename(victim)}  # moved, never deleted
    assert main(["demos", "verify", "--store", str(tmp_path / "demos")]) == 0
    left = seeds_in(tmp_path / "demos")
    report = generate(QUICK, DemoStore(tmp_path / "demos"), [10108, 10109, 10110], use_ray=False, progress=False)
    assert 0 < report.written == 3 - len(left)  # the quarantined seeds are generated again
    assert sorted(seeds_in(tmp_path / "demos")) == [10108, 10109, 10110]


def test_verify_reports_orphaned_transitions(tmp_path, capsys):
    store = DemoStore(tmp_path / "demos", create=True)
    generate(QUICK, store, [10108], use_ray=False, progress=False)
    table = store.transitions()
    pq.write_table(table, tmp_path / "demos" / "transitions" / "part-9999999999-orphan.parquet")
    assert main(["demos", "verify", "--store", str(tmp_path / "demos")]) == 1
    assert "transitions without their episodes file" in capsys.readouterr().out
    assert store.transitions().num_rows == 100


def test_compaction_merges_parts_keeps_content_and_drops_duplicates(tmp_path, capsys):
    location = tmp_path / "demos"
    store = DemoStore(location, create=True)
    for seed in range(10108, 10114):
        generate(QUICK, store, [seed], use_ray=False, progress=False)
    before = store.fingerprint()
    # A second copy of seed 10108, as a writer without the lock (another machine) could leave.
    part = sorted(store.part_files("episodes"))[0]
    for table in ("episodes", "transitions"):
        rows = pq.read_table(location / table / f"part-{part}.parquet")
        rows = rows.set_column(
            rows.schema.get_field_index("part_id"), "part_id", pa.array(["9999999999-duplicate"] * rows.num_rows)
        )
        pq.write_table(rows, location / table / "part-9999999999-duplicate.parquet")
    fresh = DemoStore(location)
    assert sorted(seeds_in(location)) == list(range(10108, 10114))  # readers see each seed once
    assert fresh.fingerprint() == before
    assert main(["demos", "compact", "--store", str(location)]) == 0
    assert "14 files rewritten as 2" in capsys.readouterr().out
    after = DemoStore(location)
    assert after.fingerprint() == before and maintenance.verify(after) == []
    assert len(list((location / "_compacted").rglob("*.parquet"))) == 14
    assert stored_copies(location) == Counter(range(10108, 10114))  # the duplicate is gone from the files


def test_compaction_writes_seed_ordered_row_groups_that_a_seed_query_skips(tmp_path, monkeypatch):
    store = DemoStore(tmp_path / "demos", create=True)
    for seed in (10113, 10108, 10111, 10109, 10112, 10110):  # committed out of order, one part each
        generate(TINY, store, [seed], use_ray=False, progress=False)
    wanted = store.transitions(seeds=[10110]).drop_columns(["part_id"])
    # Two episodes of 100 steps a row group (10,000 rows, 100 episodes, by default).
    monkeypatch.setattr(maintenance, "COMPACT_ROW_GROUP_ROWS", 200)
    maintenance.compact(DemoStore(store.location))
    (compacted,) = (tmp_path / "demos" / "transitions").glob("part-*.parquet")
    metadata = pq.ParquetFile(compacted).metadata
    seed_column = metadata.schema.to_arrow_schema().get_field_index("seed")
    groups = [metadata.row_group(i) for i in range(metadata.num_row_groups)]
    assert [g.num_rows for g in groups] == [200, 200, 200]
    ranges = [(g.column(seed_column).statistics.min, g.column(seed_column).statistics.max) for g in groups]
    assert ranges == [(10108, 10109), (10110, 10111), (10112, 10113)]
    # The filter store.transitions(seeds=...) pushes down keeps only the row group that can hold the seed.
    (fragment,) = ds.dataset(compacted, format="parquet").get_fragments()
    kept = fragment.split_by_row_group(filter=seed_filter([10110]))
    assert [group.id for piece in kept for group in piece.row_groups] == [1]
    assert DemoStore(store.location).transitions(seeds=[10110]).drop_columns(["part_id"]).equals(wanted)


def _is_running(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state not in ("Z", "X")


def _attempts(directory: Path) -> list[tuple[int, int]]:
    """(attempt, worker PID) of the attempts at the watched chunk, in order."""
    found = [path.name.split("-")[1:] for path in directory.glob("attempt-*")]
    return sorted((int(attempt), int(pid)) for attempt, pid in found)


def _first_attempt_waits_to_be_killed(directory: str, watched_seed: int):
    """A demo_chunk for Ray tasks (shipped by value): each attempt at the chunk holding
    `watched_seed` records its number and worker PID; the first then waits, to be killed."""

    def demo_chunk(seeds, config, settings_id, origin):
        import os
        import time
        from pathlib import Path

        from orchestrator import demo_sweep  # in a worker: the real module

        if watched_seed in seeds:
            attempt = len(list(Path(directory).glob("attempt-*")))
            (Path(directory) / f"attempt-{attempt}-{os.getpid()}").touch()
            if attempt == 0:
                time.sleep(180)
        return demo_sweep.demo_chunk(seeds, config, settings_id, origin)

    return demo_chunk


@pytest.mark.slow
def test_a_worker_killed_mid_chunk_is_retried_and_its_chunk_is_stored_once(ray_local, tmp_path, monkeypatch):
    attempts = tmp_path / "attempts"
    attempts.mkdir()
    monkeypatch.setattr(sweep, "demo_chunk", _first_attempt_waits_to_be_killed(str(attempts), 10108))
    store = DemoStore(tmp_path / "demos", create=True)
    seeds = list(range(10108, 10120))
    outcome = {}
    sweeping = threading.Thread(target=lambda: outcome.update(report=generate(CHUNKED, store, seeds, progress=False)))
    sweeping.start()
    wait_for(lambda: _attempts(attempts), timeout=120, alive=sweeping.is_alive)
    ((attempt, victim),) = _attempts(attempts)
    assert attempt == 0 and _is_running(victim)  # the first attempt, still at work on the chunk
    assert Path(f"/proc/{victim}/cmdline").read_bytes().startswith(b"ray::")  # a Ray worker
    os.kill(victim, signal.SIGKILL)
    sweeping.join(timeout=300)
    assert not sweeping.is_alive()
    report = outcome["report"]
    assert not report.failed, report.failed
    (_, killed), (_, retried) = _attempts(attempts)
    assert killed == victim != retried  # the chunk was run again, by another worker
    assert (report.requested, report.written) == (12, 12)
    assert stored_copies(tmp_path / "demos") == Counter(seeds)  # every seed once, 10108's chunk included


@pytest.mark.slow
def test_a_driver_killed_mid_sweep_resumes_without_redoing_or_doubling(tmp_path):
    location = tmp_path / "demos"
    seeds = "10108-10123"
    argv = ["demos", "generate", *config_args(CHUNKED_FILES), "--seeds", seeds, "--store", str(location), "--no-ray"]
    driver, marker = start_held(tmp_path, "orchestrator.demo_sweep:demo_chunk", 3, argv)
    kill_held(driver, marker)  # two chunks committed, the third being computed
    before = DemoStore(location).episodes(columns=["seed", "part_id", "created_at"]).to_pylist()
    files_before = file_digests(location)
    assert sorted(row["seed"] for row in before) == [10108, 10109, 10110, 10111]
    assert len(files_before) == 4 and maintenance.verify(DemoStore(location)) == []  # whole parts, no temporary file

    report = generate(CHUNKED, DemoStore(location), range(10108, 10124), use_ray=False, progress=False)
    assert report.requested == 16 and report.skipped == len(before)
    assert report.written == report.requested - len(before) and not report.failed
    files_after = file_digests(location)
    assert {name: files_after[name] for name in files_before} == files_before  # the same files, byte for byte
    after = {
        row["seed"]: row for row in DemoStore(location).episodes(columns=["seed", "part_id", "created_at"]).to_pylist()
    }
    assert [after[row["seed"]] for row in before] == before  # same parts, same created_at
    assert stored_copies(location) == Counter(range(10108, 10124))
    assert maintenance.verify(DemoStore(location)) == []


@pytest.mark.slow
def test_a_driver_killed_mid_training_keeps_finished_learners(tmp_path):
    store = str(tmp_path / "demos")
    generate(TINY, DemoStore(store, create=True), use_ray=False, progress=False)
    models = tmp_path / "models"
    argv = ["train", *config_args(TINY_FILES), "--algo", "bc,dqn", "--store", store, "--out", str(models), "--no-ray"]
    driver, marker = start_held(tmp_path, "orchestrator.train_runs:run_learner", 2, argv)
    kill_held(driver, marker)  # bc trained, dqn about to start
    bc_dir, dqn_dir = run_path(models, "bc", 0), run_path(models, "dqn", 0)
    assert not (dqn_dir / "metrics.json").exists()
    bc_before = file_digests(bc_dir, "*")
    assert {"metrics.json", "bc_policy.pt", "agent.json"} <= set(bc_before)

    report = train(TINY, ["bc", "dqn"], models, store, use_ray=False, progress=False)
    assert report.skipped == ["bc/run-0"] and sorted(report.metrics) == ["dqn/run-0"] and not report.failed
    assert file_digests(bc_dir, "*") == bc_before  # bc's run directory is untouched
    assert (dqn_dir / "metrics.json").is_file()


@pytest.mark.slow
def test_a_driver_killed_mid_benchmark_resumes_without_duplicates(tmp_path):
    out = tmp_path / "bench"
    argv = ["benchmark", *config_args(CHUNKED_FILES), "--seeds", "1-6", "--out", str(out), "--no-ray"]
    driver, marker = start_held(tmp_path, "orchestrator.benchmark_runs:_task", 3, argv)
    kill_held(driver, marker)  # two chunks of two seeds stored, the third being played
    files_before = file_digests(out)
    rows_before = read_results(ResultsStore(out)).num_rows
    # Two result parts (and the rule-based reference on the eval seeds, written first).
    assert len([name for name in files_before if name.startswith("results/")]) == 2 and rows_before == 4

    report = run_benchmark(CHUNKED, None, out, list(range(1, 7)), use_ray=False, progress=False)
    expected = 3 * 6 + 4 * 6  # random, rule-based, GA; and the short-horizon study adds the optimum
    assert report.rows_skipped == rows_before and report.rows_written == expected - rows_before
    assert not report.failed
    files_after = file_digests(out)
    assert {name: files_after[name] for name in files_before} == files_before
    table = read_results(ResultsStore(out))
    keys = list(zip(*(table[c].to_pylist() for c in ("study", "agent", "seed")), strict=True))
    assert len(keys) == len(set(keys)) == expected  # nothing stored twice, nothing missing
    assert latest_results(ResultsStore(out), BENCHMARK).num_rows == 3 * 6
    assert latest_results(ResultsStore(out), SHORT_HORIZON).num_rows == 4 * 6


def lock_waiters(lock_file: Path) -> int:
    """Writers blocked waiting for the flock of `lock_file` (Linux's /proc/locks lists them with '->')."""
    try:
        inode = os.stat(lock_file).st_ino
    except FileNotFoundError:
        return 0
    waiting = 0
    for line in Path("/proc/locks").read_text().splitlines():
        fields = line.split()
        if len(fields) > 6 and fields[1] == "->" and int(fields[6].rsplit(":", 1)[1]) == inode:
            waiting += 1
    return waiting


def _sweep_held_at_its_first_commit(location: str, seeds: list[int], locked: bool, inside, release, errors) -> None:
    """A sweep on its own DemoStore (its own lock file handle, as another process has) whose
    first commit, past the check for stored seeds, says so (`inside`) and waits for `release`;
    without `locked`, commits take no lock, as on a store another machine also writes."""
    store = DemoStore(location)
    if not locked:
        store.commit_lock = contextlib.nullcontext
    write_part, held = store._write_part, []

    def write_when_released(*args) -> None:
        if not held:
            held.append(True)
            inside.set()
            if not release.wait(timeout=120):
                raise TimeoutError("the test never released this commit")
        write_part(*args)

    store._write_part = write_when_released
    try:
        report = generate(CHUNKED, store, seeds, use_ray=False, progress=False)
        errors.extend(report.failed.values())
    except Exception as error:  # reported by the test, in its own thread
        errors.append(error)


@pytest.mark.slow
@pytest.mark.parametrize("locked", [True, False], ids=["with the lock", "without the lock"])
def test_two_sweeps_at_once_whose_commits_overlap_store_a_seed_once_only_with_the_lock(locked, tmp_path):
    location = tmp_path / "demos"
    DemoStore(location, create=True)
    release, inside, errors = threading.Event(), [threading.Event(), threading.Event()], []
    # First chunks [10108, 10109] and [10109, 10110]: the two first commits share seed 10109.
    plans = [[10108, 10109, 10110, 10111], [10109, 10110, 10111, 10112]]
    sweeps = [
        threading.Thread(
            target=_sweep_held_at_its_first_commit, args=(str(location), seeds, locked, held, release, errors)
        )
        for seeds, held in zip(plans, inside, strict=True)
    ]
    try:
        sweeps[0].start()
        wait_for(inside[0].is_set, timeout=120, alive=sweeps[0].is_alive)
        sweeps[1].start()
        lock_file = location / "_commit.lock"
        wait_for(lambda: inside[1].is_set() or lock_waiters(lock_file) > 0, timeout=120, alive=sweeps[1].is_alive)
        second_waited_for_the_lock = not inside[1].is_set()
    finally:
        release.set()
        for sweep_thread in sweeps:
            sweep_thread.join(timeout=120)
    assert not errors, errors
    copies = stored_copies(location)
    store = DemoStore(location)
    assert sorted(store.episodes(columns=["seed"])["seed"].to_pylist()) == list(range(10108, 10113))
    accepted = sum(store.episodes(columns=["accepted"])["accepted"].to_pylist())
    assert store.transitions().num_rows == 100 * accepted  # readers see every seed once either way
    if locked:
        assert second_waited_for_the_lock  # the second commit waited while the first was inside its commit
        assert copies == Counter(range(10108, 10113)) and maintenance.verify(store) == []
    else:
        assert not second_waited_for_the_lock  # both past their check before either wrote
        assert copies[10109] == 2  # so without the lock the shared seed is stored twice
        assert "seed 10109" in " ".join(p["problem"] for p in maintenance.verify(store))


# Run in a child process: `evodemo ARGV` with files limited to LIMIT bytes (the shell's ulimit -f):
# a volume that fills up, as the writer sees it.
UNDER_A_FILE_SIZE_LIMIT = """
import resource, sys
limit = int(sys.argv[1])
resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))
from orchestrator.cli import main
sys.exit(main(sys.argv[2:]))
"""


def test_a_store_on_a_volume_that_fills_up_is_one_line_naming_it_and_a_rerun_completes(tmp_path):
    location = tmp_path / "demos"
    argv = ["demos", "generate", *config_args(TINY_FILES), "--store", str(location), "--no-ray"]
    # Room for the store's marker file, not for a part file (each is several kilobytes).
    limited = subprocess.run(
        [sys.executable, "-c", UNDER_A_FILE_SIZE_LIMIT, "2000", *argv], capture_output=True, text=True, timeout=300
    )
    last = limited.stderr.strip().splitlines()[-1]
    assert limited.returncode == 2, limited.stderr[-2000:]
    assert last.startswith(f"error: cannot write {str(location)!r}: a file grew past the file-size limit"), last
    assert "bug" not in limited.stderr and "Traceback" not in limited.stderr
    assert maintenance.verify(DemoStore(location)) == []  # no part half written, no temporary file left

    assert main(argv) == 0
    assert stored_copies(location) == Counter(TINY.demo_seeds) and maintenance.verify(DemoStore(location)) == []


REFUSED_WRITES = [
    (OSError(errno.ENOSPC, "No space left on device"), "cannot write {}: no space left on the device"),
    (OSError(errno.EDQUOT, "Disk quota exceeded"), "cannot write {}: the disk quota is exceeded"),
    (OSError(errno.EROFS, "Read-only file system"), "cannot write {}: the file system is read-only"),
    (PermissionError(errno.EACCES, "Permission denied"), "cannot access {}: permission denied"),
    (PermissionError(errno.EPERM, "Operation not permitted"), "cannot access {}: operation not permitted"),
    (
        OSError(
            "When uploading object with key 'demos/episodes/part-1.parquet' in bucket 'b': "
            "AWS Error ACCESS_DENIED during PutObject operation: Access Denied"
        ),
        "cannot write {}: the object store refused the request (ACCESS_DENIED)",
    ),
]


@pytest.mark.parametrize("refusal, message", REFUSED_WRITES, ids=[m.split(":")[1].strip() for _, m in REFUSED_WRITES])
def test_a_write_the_machine_or_the_bucket_refuses_is_one_line_naming_the_store_and_the_cause(
    refusal, message, tmp_path, monkeypatch, capsys
):
    location = str(tmp_path / "demos")

    def refused(*args, **kwargs):
        raise refusal

    monkeypatch.setattr(DemoStore, "_write_part", refused)
    argv = ["demos", "generate", *config_args(TINY_FILES), "--seeds", "10108", "--store", location, "--no-ray"]
    assert main(argv) == 2
    last = capsys.readouterr().err.strip().splitlines()[-1]
    assert last.startswith("error: " + message.format(repr(location))), last
    assert "bug" not in last and "then rerun the same command" in last
    assert maintenance.verify(DemoStore(location)) == []


def test_a_refused_write_names_the_file_the_error_names_with_credentials_masked(monkeypatch, capsys):
    refusal = OSError(errno.ENOSPC, "No space left on device", "s3://KEY:SECRET@bucket/runs/x/metrics.json")

    def refused(args):
        raise refusal

    monkeypatch.setattr("orchestrator.cli._report", refused)
    assert main(["report", "somewhere"]) == 2
    err = capsys.readouterr().err
    assert "cannot write 's3://***@bucket/runs/x/metrics.json': no space left" in err and "SECRET" not in err


def test_an_os_error_that_is_not_the_machine_refusing_is_still_reported_as_a_bug(monkeypatch, capsys):
    def broken(args):
        raise OSError(errno.EBADF, "Bad file descriptor")

    monkeypatch.setattr("orchestrator.cli._report", broken)
    assert main(["report", "somewhere"]) == 3
    assert "this is a bug" in capsys.readouterr().err
