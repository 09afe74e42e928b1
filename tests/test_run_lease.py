"""One writer per run directory: the commands that write one hold a lease on it, a second writer
is refused naming the holder, a lease whose holder is gone is taken over with a message, the
stages of `evodemo run` do not refuse their own command, and readers need no lease; on a local
disk and on the S3 API (a moto server on loopback)."""

import contextlib
import dataclasses
import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from s3_server import s3_server  # noqa: F401  (the session fixture)

from orchestrator import run_lease
from orchestrator.cli import main
from orchestrator.errors import UserError
from orchestrator.run_dir import RunDir
from orchestrator.run_lease import LEASE_FILE, Holder, hold_lease
from orchestrator.run_storage import CACHE_ENV, RemoteDir

REPO = Path(__file__).resolve().parent.parent
TINY = ["--config", str(REPO / "configs/quick.yaml"), "--config", str(REPO / "tests/tiny.yaml")]
STUDY = [*TINY, "--config", str(REPO / "tests/tiny-study.yaml")]
WAIT_S = 120
HOLDER = """
import sys, time
from orchestrator.run_lease import hold_lease
with hold_lease(*sys.argv[2:], command=sys.argv[1]):
    print("held", flush=True)
    time.sleep(600)
"""


@contextlib.contextmanager
def holder(*locations, command: str = "evodemo train"):
    """Another process holding the leases of `locations` until the block ends (or it is killed)."""
    process = subprocess.Popen(
        [sys.executable, "-c", HOLDER, command, *map(str, locations)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        line = process.stdout.readline()
        assert line.strip() == "held", process.stderr.read() if process.poll() is not None else line
        yield process
    finally:
        if process.poll() is None:
            process.kill()
        process.wait(timeout=30)


def kill(process: subprocess.Popen) -> None:
    os.kill(process.pid, signal.SIGKILL)
    process.wait(timeout=30)  # reaped: its PID names no process now


def refusal(process: subprocess.Popen, command: str = "evodemo train") -> str:
    return f"is being written by `{command}` (PID {process.pid} on host {socket.gethostname()}, since "


@pytest.fixture(autouse=True)
def quick_settle_and_own_cache(tmp_path, monkeypatch):
    """Leases on the bucket read back after 0.2 s in this process; remote copies in this test's cache."""
    monkeypatch.setenv(CACHE_ENV, str(tmp_path / "cache"))
    monkeypatch.setattr(run_lease, "SETTLE_S", 0.2)


def writing_command(name: str, directory: Path | str) -> list[str]:
    """argv of a command that writes `directory`, refused (if at all) before any work."""
    return {
        "train": ["train", *TINY, "--algo", "bc", "--out", str(directory), "--no-ray"],
        "benchmark": ["benchmark", *STUDY, "--seeds", "1-2", "--out", str(directory), "--no-ray"],
        "tune": [
            "tune",
            "ga",
            "--config",
            str(REPO / "configs/tune-ga-quick.yaml"),
            *TINY[2:],
            "--out",
            str(directory),
        ],
        "report": ["report", str(directory), *STUDY],
    }[name]


# ---- local disk


@pytest.mark.parametrize("command", ["train", "benchmark", "tune", "report"])
def test_a_command_writing_a_directory_another_process_writes_is_refused_naming_the_holder(tmp_path, command, capsys):
    directory = tmp_path / "run"
    with holder(directory) as other:
        assert main(writing_command(command, directory)) == 2
        error = capsys.readouterr().err
        assert error.count("\n") == 1
        assert f"error: run directory {directory} {refusal(other)}" in error
        lease = directory / LEASE_FILE
        assert f"wait for it to finish or stop it (if it is no longer running, remove {lease})" in error
        assert [p.name for p in directory.iterdir()] == [LEASE_FILE]  # nothing written beside the holder's lease
        assert json.loads((directory / LEASE_FILE).read_text())["pid"] == other.pid


def test_a_lease_whose_holder_was_killed_is_taken_over_by_the_next_command_with_a_message(tmp_path, capsys):
    results = tmp_path / "results"
    with holder(results, command="evodemo benchmark") as other:
        kill(other)
    assert main(writing_command("benchmark", results)) == 0
    error = capsys.readouterr().err
    assert f"taking over the lease of {results}: `evodemo benchmark` (PID {other.pid} on host " in error
    assert "is no longer running" in error
    assert (results / "results").is_dir() and not (results / LEASE_FILE).exists()


def test_a_lease_naming_a_pid_now_used_by_another_process_is_taken_over(tmp_path, capsys):
    directory = tmp_path / "run"
    directory.mkdir()
    # This process's PID, but a start time it does not have: the holder was an earlier process.
    earlier = dataclasses.replace(Holder.this_process("evodemo train"), token="earlier", pid_started="1")
    (directory / LEASE_FILE).write_bytes(earlier.encode())
    with hold_lease(directory, command="evodemo report"):
        assert json.loads((directory / LEASE_FILE).read_text())["command"] == "evodemo report"
    assert "is no longer running" in capsys.readouterr().err


def test_an_incomplete_lease_file_is_taken_over(tmp_path, capsys):
    directory = tmp_path / "run"
    directory.mkdir()
    (directory / LEASE_FILE).write_text('{"format": "evodemo-lease", "tok')  # its writer died writing it
    with hold_lease(directory, command="evodemo report"):
        pass
    assert f"taking over the lease of {directory}: its lease file is incomplete" in capsys.readouterr().err


def test_the_lease_is_released_when_its_command_ends_and_the_directory_it_alone_made_goes(tmp_path):
    directory = tmp_path / "new"
    with hold_lease(directory, command="evodemo train"):
        holder_record = json.loads((directory / LEASE_FILE).read_text())
        assert (holder_record["pid"], holder_record["command"]) == (os.getpid(), "evodemo train")
        assert holder_record["host"] == socket.gethostname()
    assert not directory.exists()
    kept = tmp_path / "kept"
    with hold_lease(kept, command="evodemo train"):
        (kept / "metrics.json").write_text("{}")
    assert [p.name for p in kept.iterdir()] == ["metrics.json"]


def test_a_lease_lasts_a_minute_unrenewed_and_its_holder_renews_it_every_twenty_seconds(tmp_path):
    with hold_lease(tmp_path / "run", command="evodemo train"):
        record = json.loads((tmp_path / "run" / LEASE_FILE).read_text())
    assert record["expires"] - record["started"] == pytest.approx(60.0)
    assert run_lease.RENEW_S == 20.0


@pytest.mark.parametrize("stop", [KeyboardInterrupt, RuntimeError])
def test_the_lease_is_released_when_its_command_is_interrupted_or_fails(tmp_path, stop):
    directory = tmp_path / "run"
    directory.mkdir()
    with pytest.raises(stop), hold_lease(directory, command="evodemo train"):
        raise stop()
    assert not (directory / LEASE_FILE).exists()


def test_a_lease_this_process_holds_is_held_again_and_released_by_the_outermost_block(tmp_path):
    directory = tmp_path / "run"
    with hold_lease(directory, command="evodemo run"):
        first = (directory / LEASE_FILE).read_text()
        with hold_lease(directory, command="evodemo train"):
            assert (directory / LEASE_FILE).read_text() == first
        assert (directory / LEASE_FILE).read_text() == first
    assert not (directory / LEASE_FILE).exists()


def test_of_several_commands_starting_together_on_one_directory_exactly_one_holds_it(tmp_path):
    directory = tmp_path / "run"
    script = (
        "import sys, time\n"
        "from orchestrator.errors import UserError\n"
        "from orchestrator.run_lease import hold_lease\n"
        "time.sleep(max(0.0, float(sys.argv[2]) - time.time()))\n"
        "try:\n"
        "    with hold_lease(sys.argv[1], command='evodemo train'):\n"
        "        print('held', flush=True); time.sleep(3)\n"
        "except UserError:\n"
        "    print('refused', flush=True)\n"
    )
    start = str(time.time() + 5)  # after every process has imported the module
    processes = [
        subprocess.Popen([sys.executable, "-c", script, str(directory), start], stdout=subprocess.PIPE, text=True)
        for _ in range(4)
    ]
    outcomes = sorted(p.communicate(timeout=60)[0].strip() for p in processes)
    assert outcomes == ["held", "refused", "refused", "refused"]


@pytest.mark.slow
def test_evodemo_run_keeps_other_writers_out_of_its_directories_and_does_not_refuse_its_own_stages(tmp_path, capsys):
    (tmp_path / "plan.yaml").write_text("learners:\n  bc: 1\n")
    run_dir = tmp_path / "run"
    argv = ["run", *STUDY, "--config", str(tmp_path / "plan.yaml"), "--out", str(run_dir), "--no-ray"]
    log = tmp_path / "run.log"
    with open(log, "w") as output:
        study = subprocess.Popen([sys.executable, "-m", "orchestrator.cli", *argv], stdout=output, stderr=output)
    try:
        deadline = time.monotonic() + WAIT_S
        while not ((run_dir / "benchmark" / LEASE_FILE).exists() and (run_dir / "config.yaml").exists()):
            assert time.monotonic() < deadline and study.poll() is None, log.read_text()[-2000:]
            time.sleep(0.05)
        for command, directory in (("train", run_dir / "models"), ("benchmark", run_dir / "benchmark")):
            assert main(writing_command(command, directory)) == 2
            assert f"run directory {directory} {refusal(study, 'evodemo run')}" in capsys.readouterr().err
        assert main(["report", str(run_dir)]) == 2
        assert refusal(study, "evodemo run") in capsys.readouterr().err
        assert study.poll() is None  # the refusals above were of a command still writing
        assert study.wait(timeout=WAIT_S) == 0, log.read_text()[-2000:]
    finally:
        if study.poll() is None:
            study.kill()
            study.wait(timeout=30)
    assert (run_dir / "report.md").is_file()
    assert list(run_dir.rglob(LEASE_FILE)) == []


def test_compare_reads_run_directories_another_command_writes_but_report_writes_and_is_refused(tmp_path, capsys):
    runs = [tmp_path / "a", tmp_path / "b"]
    for run in runs:
        assert main(writing_command("benchmark", run / "benchmark")) == 0
    capsys.readouterr()
    with holder(*runs, *(run / "benchmark" for run in runs), command="evodemo run") as other:
        leases = {run: (run / LEASE_FILE).read_bytes() for run in runs}
        assert main(["compare", *map(str, runs), "--agents", "rule_based,ga"]) == 0
        assert "b - a per agent" in capsys.readouterr().out
        assert {run: (run / LEASE_FILE).read_bytes() for run in runs} == leases  # a reader leaves them alone
        assert main(writing_command("report", runs[0])) == 2
        assert refusal(other, "evodemo run") in capsys.readouterr().err


# ---- object storage (S3 API)


def test_a_command_writing_a_directory_on_the_bucket_another_process_writes_is_refused(
    s3_server,  # noqa: F811
    capsys,
):
    results = s3_server.s3_uri(s3_server.create_bucket(), "study/benchmark")
    with holder(results) as other:
        assert main(writing_command("benchmark", results)) == 2
        error = capsys.readouterr().err
        assert f"error: run directory {results} {refusal(other)}" in error
        assert f"remove {RemoteDir(results).child(LEASE_FILE)}" in error
        assert list(RemoteDir(results).files()) == [LEASE_FILE]


def test_a_lease_on_the_bucket_whose_holder_was_killed_is_taken_over_and_removed_after_the_command(
    s3_server,  # noqa: F811
    capsys,
):
    results = s3_server.s3_uri(s3_server.create_bucket(), "study/benchmark")
    with holder(results, command="evodemo benchmark") as other:
        kill(other)
    assert RemoteDir(results).is_file(LEASE_FILE)
    assert main(writing_command("benchmark", results)) == 0
    error = capsys.readouterr().err
    assert f"taking over the lease of {results}: `evodemo benchmark` (PID {other.pid} on host " in error
    assert "is no longer running" in error
    remaining = RemoteDir(results).files()
    assert LEASE_FILE not in remaining and any(name.startswith("results/part-") for name in remaining)


def _lease_of_another_host(expires_in_s: float) -> Holder:
    now = time.time()
    return Holder("other", "evodemo train", "node-b", 4242, "777", "boot-b", now - 600, now + expires_in_s)


def test_an_unexpired_lease_of_another_host_on_the_bucket_is_refused_saying_when_it_lapses(
    s3_server,  # noqa: F811
):
    study = RemoteDir(s3_server.s3_uri(s3_server.create_bucket(), "study"))
    lease = _lease_of_another_host(expires_in_s=30)
    study.write_bytes(LEASE_FILE, lease.encode())
    with pytest.raises(UserError) as refused, hold_lease(study, command="evodemo report"):
        pass
    message = str(refused.value)
    assert "is being written by `evodemo train` (PID 4242 on host node-b, since " in message
    assert f"its lease lapses at {run_lease._utc(lease.expires)}" in message
    assert Holder.parse(study.read_bytes(LEASE_FILE)) == lease


def test_an_expired_lease_of_another_host_on_the_bucket_is_taken_over_with_a_message(
    s3_server,  # noqa: F811
    capsys,
):
    study = RemoteDir(s3_server.s3_uri(s3_server.create_bucket(), "study"))
    study.write_bytes(LEASE_FILE, _lease_of_another_host(expires_in_s=-1).encode())
    with hold_lease(study, command="evodemo report"):
        assert Holder.parse(study.read_bytes(LEASE_FILE)).pid == os.getpid()
    error = capsys.readouterr().err
    assert f"taking over the lease of {study}: `evodemo train` (PID 4242 on host node-b, since " in error
    assert "has not renewed it since" in error
    assert not study.exists(LEASE_FILE)


def test_the_holder_renews_its_lease_on_the_bucket_so_that_it_does_not_lapse(
    s3_server,  # noqa: F811
    monkeypatch,
):
    monkeypatch.setattr(run_lease, "RENEW_S", 0.2)
    monkeypatch.setattr(run_lease, "EXPIRE_S", 1.0)
    study = RemoteDir(s3_server.s3_uri(s3_server.create_bucket(), "study"))
    with hold_lease(study, command="evodemo run"):
        first = Holder.parse(study.read_bytes(LEASE_FILE))
        time.sleep(2.5)  # beyond the expiry of the lease as it was first written
        now = Holder.parse(study.read_bytes(LEASE_FILE))
        assert now.token == first.token and now.expires > time.time()
        assert dataclasses.replace(now, host="node-b").gone() is None  # not lapsed, seen from another host


def test_a_small_object_read_while_it_is_replaced_reads_as_one_upload(s3_server):  # noqa: F811
    """Arrow reads an object's size, then its bytes: beside a writer replacing a record with a
    longer or a shorter one five times a second, single reads came back cut or padded with
    zeros (7 of 300 here; a lease read so looks incomplete and is taken over)."""
    study = RemoteDir(s3_server.s3_uri(s3_server.create_bucket(), "study"))
    versions = [json.dumps({"version": "x" * n}).encode() for n in (10, 30)]
    study.write_bytes("record.json", versions[0])
    stop = threading.Event()

    def replace_it() -> None:
        k = 0
        while not stop.wait(0.2):  # far more often than a lease is renewed (RENEW_S)
            k += 1
            study.write_bytes("record.json", versions[k % 2])

    writer = threading.Thread(target=replace_it)
    writer.start()
    try:
        reads = [study.read_bytes("record.json") for _ in range(300)]
    finally:
        stop.set()
        writer.join()
    assert [read for read in reads if read not in versions] == []
    assert set(reads) == set(versions)  # the reads did overlap the replacements


def test_of_two_writers_racing_for_a_lease_on_the_bucket_the_later_one_holds_it(
    s3_server,  # noqa: F811
    monkeypatch,
):
    monkeypatch.setattr(run_lease, "SETTLE_S", 2.0)
    study = RemoteDir(s3_server.s3_uri(s3_server.create_bucket(), "study"))
    rival = _lease_of_another_host(expires_in_s=60)

    def write_after_ours() -> None:  # the rival read no lease before ours appeared, and writes now
        deadline = time.monotonic() + 30
        while not study.exists(LEASE_FILE) and time.monotonic() < deadline:
            time.sleep(0.01)
        study.write_bytes(LEASE_FILE, rival.encode())

    racer = threading.Thread(target=write_after_ours)
    racer.start()
    try:
        with pytest.raises(UserError, match="PID 4242 on host node-b"), hold_lease(study, command="x"):
            pass
    finally:
        racer.join()
    assert Holder.parse(study.read_bytes(LEASE_FILE)) == rival  # the winner's lease is left alone


# ---- the one-file update a lease is made of, alike on a disk and on the bucket


@pytest.fixture(params=["disk", "bucket"])
def run_directory(request, tmp_path) -> RunDir:
    if request.param == "disk":
        directory = RunDir.at(tmp_path / "run")
        directory.make()
        return directory
    server = request.getfixturevalue("s3_server")
    return RunDir.at(server.s3_uri(server.create_bucket(), "study"))


def test_a_file_updated_in_a_run_directory_is_read_replaced_and_deleted_alike_on_either_storage(run_directory):
    with run_directory.updating("probe.json") as probe:
        assert probe.data is None
        probe.write(b"first")
    assert probe.settled(0.0) == b"first"
    with run_directory.updating("probe.json") as probe:
        assert probe.data == b"first"
        probe.write(b"second")
    assert run_directory.read_bytes("probe.json") == b"second"
    with run_directory.updating("probe.json") as probe:
        probe.delete()
    assert not run_directory.exists("probe.json")


def test_an_update_that_writes_nothing_leaves_no_file_on_either_storage(run_directory):
    with run_directory.updating("probe.json") as probe:
        assert probe.data is None
    assert not run_directory.exists("probe.json")
