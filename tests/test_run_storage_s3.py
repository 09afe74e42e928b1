"""Run directories on object storage (an S3 API on loopback): a whole study with `--out` on the
bucket writes everything there and nothing beside the command, a rerun on another node's cache
skips what the bucket holds, and a training killed on one node resumes on another from the
checkpoint on the bucket, to the uninterrupted result bit for bit."""

import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from s3_server import s3_server  # noqa: F401  (the session fixture)

from orchestrator.cli import main
from orchestrator.run_dir import RunDir, TrainingRun
from orchestrator.run_storage import CACHE_ENV, RemoteDir, RemoteRun
from orchestrator.store import ResultsStore
from orchestrator.train_runs import _job_config, job_from_config, load_demonstrations, run_learner
from workloads.learners import registry
from workloads.run_layout import BC_POLICY_FILE, BUCKET_CHECKPOINTS

REPO = Path(__file__).resolve().parent.parent
TINY = ["--config", str(REPO / "configs/quick.yaml"), "--config", str(REPO / "tests/tiny.yaml")]
PAPER_FIVE = registry.paper_learners()
WAIT_S = 90


def keys(server, bucket: str, prefix: str = "") -> list[str]:
    listing = server.client().list_objects_v2(Bucket=bucket, Prefix=prefix).get("Contents", [])
    return sorted(item["Key"] for item in listing if not item["Key"].endswith("/"))


@pytest.fixture
def node(tmp_path, monkeypatch):
    """Work as one node of a cluster would: in an empty directory, with a cache of its own;
    `node(name)` switches to another node's cache."""
    work = tmp_path / "work"
    work.mkdir()
    monkeypatch.chdir(work)

    def switch(name: str) -> Path:
        cache = tmp_path / f"cache-{name}"
        monkeypatch.setenv(CACHE_ENV, str(cache))
        return cache

    switch("a")
    return switch


@pytest.mark.slow
def test_a_study_on_the_bucket_writes_everything_there_and_another_node_reruns_nothing(
    s3_server,  # noqa: F811
    node,
    capsys,
):
    bucket = s3_server.create_bucket()
    out = s3_server.s3_uri(bucket, "study")
    assert main(["run", *TINY, "--out", out, "--no-ray"]) == 0
    printed = capsys.readouterr().out
    assert f"report: {s3_server.s3_uri(bucket, 'study/report.md')}" in printed
    assert list(Path.cwd().iterdir()) == []  # nothing written beside the command, no local 's3:' folder

    stored = keys(s3_server, bucket, "study/")
    for name in ("config.yaml", "report.md", "report.html", "summary.json", "figures/fig5_agents.png"):
        assert f"study/{name}" in stored, name
    for learner in PAPER_FIVE:
        for artifact in ("metrics.json", "config.yaml", "agent.json", "learning_curve.parquet"):
            assert f"study/models/{learner}/run-0/{artifact}" in stored, (learner, artifact)
    assert not [k for k in stored if f"/{BUCKET_CHECKPOINTS}/" in k or "/checkpoint/" in k]  # finished runs keep none
    assert any(k.startswith("study/demos/episodes/part-") for k in stored)
    assert any(k.startswith("study/benchmark/results/part-") for k in stored)
    summary = json.loads(s3_server.client().get_object(Bucket=bucket, Key="study/summary.json")["Body"].read())
    assert {row["agent"] for row in summary["agents"]} >= {*PAPER_FIVE, "ga", "rule_based", "random"}

    node("b")  # another node, with nothing in its cache: the bucket alone says what is done
    models, demos = s3_server.s3_uri(bucket, "study/models"), s3_server.s3_uri(bucket, "study/demos")
    assert main(["train", *TINY, "--algo", "all", "--out", models, "--store", demos, "--no-ray"]) == 0
    assert f"{len(PAPER_FIVE)} run(s) already trained with these settings" in capsys.readouterr().out
    assert main(["benchmark", *TINY, "--models", models, "--no-ray"]) == 0
    benchmarked = capsys.readouterr().out
    assert benchmarked.startswith("0 rows written,") and s3_server.s3_uri(bucket, "study/benchmark") in benchmarked

    assert list(Path.cwd().iterdir()) == []


def train_bc_until_killed(config_paths: list[str], models: str, demos: str, half: int) -> None:
    """What the killed node runs: bc run 0 into the bucket, held still after its checkpoint at
    `half` epochs reached the bucket."""
    from orchestrator.config import load_config

    config = _with_checkpoints(load_config(config_paths))
    run = RunDir.named(models).run("bc", 0)
    on_bucket = RemoteRun(run.directory.storage)

    def hold_after_the_checkpoint(update: dict) -> None:
        step = on_bucket.latest_checkpoint()
        if step is not None and int(step.removeprefix("step-")) >= half and update.get("timesteps", 0) > half:
            time.sleep(600)

    job = job_from_config(
        config,
        run.here,
        demonstrations=load_demonstrations(config, demos)[0],
        demo_fingerprint=load_demonstrations(config, demos)[1],
        progress=hold_after_the_checkpoint,
    )
    run_learner("bc", job, _job_config(config, None, "bc"), run)


def _with_checkpoints(config):
    from dataclasses import replace

    train = config.train.with_section("bc", replace(config.train.bc, epochs=4))
    return replace(config, train=replace(train, checkpoint_every=1))


@pytest.mark.slow
def test_a_training_killed_on_one_node_resumes_on_another_from_the_bucket_bit_for_bit(
    s3_server,  # noqa: F811
    tmp_path,
    monkeypatch,
):
    from orchestrator.config import load_config
    from orchestrator.demo_sweep import generate
    from orchestrator.store import DemoStore

    config_paths = [str(REPO / "configs/quick.yaml"), str(REPO / "tests/tiny.yaml")]
    config = _with_checkpoints(load_config(config_paths))
    bucket = s3_server.create_bucket()
    demos, models = s3_server.s3_uri(bucket, "demos"), s3_server.s3_uri(bucket, "models")
    generate(config, DemoStore(demos, create=True), use_ray=False, progress=False)
    half = 2
    code = (
        f"import sys; sys.path[:0] = [{str(REPO)!r}, {str(REPO / 'tests')!r}]\n"
        "import test_run_storage_s3 as t\n"
        f"t.train_bc_until_killed({config_paths!r}, {models!r}, {demos!r}, {half})\n"
    )
    log = tmp_path / "node-a.log"
    run = RunDir.named(models).run("bc", 0)
    remote = RemoteRun(run.directory.storage)
    env = {**os.environ, CACHE_ENV: str(tmp_path / "cache-a")}
    with open(log, "w") as output:
        process = subprocess.Popen(
            [sys.executable, "-c", code], cwd=REPO, env=env, stdout=output, stderr=subprocess.STDOUT
        )
    try:
        deadline = time.monotonic() + WAIT_S
        while (step := remote.latest_checkpoint()) is None or int(step.removeprefix("step-")) < half:
            if process.poll() is not None:
                pytest.fail(f"bc exited ({process.returncode}) before its checkpoint:\n{log.read_text()[-3000:]}")
            if time.monotonic() > deadline:
                pytest.fail(f"no checkpoint on the bucket within {WAIT_S} s:\n{log.read_text()[-3000:]}")
            time.sleep(0.05)
        os.kill(process.pid, signal.SIGKILL)
        assert process.wait(timeout=30) == -signal.SIGKILL
    finally:
        if process.poll() is None:
            os.kill(process.pid, signal.SIGKILL)
            process.wait()
    assert not run.finished()

    # Node b has never seen this run: everything it resumes from comes from the bucket.
    monkeypatch.setenv(CACHE_ENV, str(tmp_path / "cache-b"))
    transitions, fingerprint = load_demonstrations(config, demos)
    job = job_from_config(config, run.here, demonstrations=transitions, demo_fingerprint=fingerprint)
    metrics = run_learner("bc", job, _job_config(config, None, "bc"), run)
    reference_dir = tmp_path / "uninterrupted"
    reference = run_learner(
        "bc",
        job_from_config(config, reference_dir, demonstrations=transitions, demo_fingerprint=fingerprint),
        _job_config(config, None, "bc"),
        TrainingRun(RunDir.named(reference_dir), "bc/run-0"),
    )

    assert (metrics["resumed_from_step"], metrics["resumes"]) == (half, 1)
    assert reference["resumed_from_step"] is None
    on_bucket = run.directory.read_bytes(BC_POLICY_FILE)
    assert on_bucket == (reference_dir / BC_POLICY_FILE).read_bytes()
    assert run.metrics()["resumed_from_step"] == half
    assert remote.latest_checkpoint() is None and not run.directory.exists(BUCKET_CHECKPOINTS)


def test_only_a_complete_checkpoint_on_the_bucket_counts_and_older_ones_go(s3_server, tmp_path, monkeypatch):  # noqa: F811
    monkeypatch.setenv(CACHE_ENV, str(tmp_path / "cache"))
    bucket = s3_server.create_bucket()
    run = RemoteRun(RemoteDir(s3_server.s3_uri(bucket, "models/dqn/run-0")))
    local = tmp_path / "checkpoint"
    local.mkdir()
    for step in (100, 200):
        (local / "state.pt").write_bytes(b"state at %d" % step)
        (local / "checkpoint.json").write_text(json.dumps({"step": step}))
        run.checkpoint_published(local)
    assert run.latest_checkpoint() == "step-000000000200"
    assert sorted(RemoteDir(run.remote.text).files(BUCKET_CHECKPOINTS)) == [
        "step-000000000200/checkpoint.json",
        "step-000000000200/state.pt",
    ]
    # A node killed while uploading step 300 left its state but not its manifest: not counted.
    run.remote.write_bytes(f"{BUCKET_CHECKPOINTS}/step-000000000300/state.pt", b"half of it")
    assert run.latest_checkpoint() == "step-000000000200"
    pulled = run.pull()
    assert (pulled / "checkpoint" / "state.pt").read_bytes() == b"state at 200"


def test_a_pull_drops_what_an_earlier_attempt_left_in_the_cache(s3_server, tmp_path, monkeypatch):  # noqa: F811
    monkeypatch.setenv(CACHE_ENV, str(tmp_path / "cache"))
    bucket = s3_server.create_bucket()
    remote = RemoteDir(s3_server.s3_uri(bucket, "models/bc/run-0"))
    remote.write_text("config.yaml", "a: 1\n")
    stale = remote.local / "tb" / "events.old"
    stale.parent.mkdir(parents=True)
    stale.write_text("from an attempt the bucket does not know")
    (remote.local / "config.yaml").write_text("a: 0\n")
    pulled = RemoteRun(remote).pull()
    assert sorted(p.relative_to(pulled).as_posix() for p in pulled.rglob("*") if p.is_file()) == ["config.yaml"]
    assert (pulled / "config.yaml").read_text() == "a: 1\n"


def test_sub_paths_and_messages_of_a_remote_run_directory_keep_the_query_after_the_path(s3_server):  # noqa: F811
    out = RemoteDir(s3_server.s3_uri("bucket", "study"))
    assert out.child("models", "bc").text == s3_server.s3_uri("bucket", "study/models/bc")
    assert out.child("models").parent().text == out.text
    assert out.child("models").name == "models"


@pytest.mark.slow
def test_a_tuning_study_keeps_its_ray_tune_storage_and_outputs_on_the_bucket(
    s3_server,  # noqa: F811
    ray_local,
    node,
    capsys,
):
    bucket = s3_server.create_bucket()
    out = s3_server.s3_uri(bucket, "tune-ga")
    argv = [
        "tune",
        "ga",
        "--config",
        str(REPO / "configs/tune-ga-quick.yaml"),
        "--config",
        str(REPO / "tests/tiny.yaml"),
        "--config",
        str(REPO / "tests/tune-ga-tiny.yaml"),
    ]
    assert main([*argv, "--trials", "2", "--concurrency", "2", "--out", out]) == 0
    assert s3_server.s3_uri(bucket, "tune-ga/best.yaml") in capsys.readouterr().out
    stored = keys(s3_server, bucket, "tune-ga/")
    for name in ("best.yaml", "summary.json", "trials.parquet", "held_out.json", "optimisation_history.png"):
        assert f"tune-ga/{name}" in stored, name
    assert any(k.startswith("tune-ga/ray_tune/study/") for k in stored)  # Ray Tune's own state
    assert list(Path.cwd().iterdir()) == []
    assert main([*argv, "--trials", "2", "--out", out]) == 2  # a second study there is refused
    assert "holds a study already; pass --resume" in capsys.readouterr().err
    from ray import tune

    from orchestrator.run_storage import RemoteDir

    study = RemoteDir(out).child("ray_tune", "study")
    assert tune.Tuner.can_restore(study.path, storage_filesystem=study.fs)  # what --resume restores from


def test_compare_reads_two_run_directories_on_the_bucket(s3_server, node, capsys, tmp_path):  # noqa: F811
    bucket = s3_server.create_bucket()
    demos = s3_server.s3_uri(bucket, "demos")
    assert main(["demos", "generate", *TINY, "--store", demos, "--no-ray"]) == 0
    runs = [s3_server.s3_uri(bucket, name) for name in ("a", "b")]
    for run, seeds in zip(runs, ("1-3", "1-4"), strict=True):
        results = RemoteDir(run).child("benchmark").text
        assert main(["benchmark", *TINY, "--seeds", seeds, "--out", results, "--no-ray"]) == 0
    capsys.readouterr()
    assert main(["compare", *runs, "--agents", "rule_based,ga", "--json", str(tmp_path / "compare.json")]) == 0
    printed = capsys.readouterr().out
    compared = json.loads((tmp_path / "compare.json").read_text())
    # Each run's returns as stored on the bucket, read here without compare: b has seed 4 besides.
    stored = {
        label: ResultsStore(RemoteDir(run).child("benchmark").text)
        .read("results")
        .to_pandas()
        .query("study == 'benchmark'")
        for label, run in zip("ab", runs, strict=True)
    }
    assert [row["agent"] for row in compared["agents"]] == ["rule_based", "ga"]
    for row in compared["agents"]:
        common = {label: rows[(rows["agent"] == row["agent"]) & (rows["seed"] <= 3)] for label, rows in stored.items()}
        assert row["n"] == 3
        assert row["mean_a"] == pytest.approx(common["a"]["return"].mean())
        assert row["mean_b"] == pytest.approx(common["b"]["return"].mean())
        assert re.search(rf"^{row['agent']} +{row['mean_a']:.2f} +{row['mean_b']:.2f} ", printed, re.MULTILINE)
        for label, rows in stored.items():
            returns = rows[rows["agent"] == row["agent"]]["return"]
            summary = compared["summaries"][label][row["agent"]]
            assert (summary["n_seeds"], summary["mean"]) == (len(returns), pytest.approx(returns.mean()))
    assert list(Path.cwd().iterdir()) == []
