"""A head and a worker node on this machine (loopback aliases), the worker killed by PID in the
middle of the work, as if its machine died: a sweep submitted with `ray job submit` still
stores every seed exactly once, and a training run that was on the worker finishes on the
head from its checkpoint, with its budget met exactly and one continuous learning curve."""

from __future__ import annotations

import contextlib
import csv
import json
import re
import secrets
import shlex
import time
from datetime import UTC, datetime
from pathlib import Path

import pyarrow.parquet as pq
import pytest
import yaml
from checkpoint_probe import checkpoint_step
from ray_cluster import LocalCluster

from envs import jax_runtime
from orchestrator.store import DemoStore, StoreError, maintenance
from workloads.artifacts import CHECKPOINT_DIR, published_directory

REPO = Path(__file__).resolve().parent.parent
HEAD_RESOURCE = "two_nodes_head"
"""A custom resource only the head has, to hold the head's CPU with a job pinned there."""
FIRST_SEED, SEEDS = 10108, 20
"""The sweep's seeds, at about 0.3 s a seed (tests/slow-ga.yaml), two a task."""
TRAIN_CONFIG = REPO / "tests" / "two-node-train.yaml"
TRAIN = yaml.safe_load(TRAIN_CONFIG.read_text())["train"]
BUDGET, EVAL_FREQ = TRAIN["timesteps"], TRAIN["eval_freq"]
WAIT_S = 180
"""How long a job may take, or a state of it be waited for, at most (Ray's workers run at nice
15, so a busy machine slows them a lot)."""
POLL_S = 0.2
ENDED = ("SUCCEEDED", "FAILED", "STOPPED")
STARTED = time.monotonic()


def log(message: str) -> None:
    """A timestamped step, in the output pytest shows when a test fails."""
    print(f"[{time.monotonic() - STARTED:6.1f} s] {message}", flush=True)


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    """One head (1 CPU) for the module, with a JAX compilation cache of its own
    (`cluster.jax_cache`, as another machine's); each test brings and kills its own worker node."""
    cluster = LocalCluster(tmp_path_factory.mktemp("two-nodes"), multi_node=True)
    cluster.jax_cache = cluster.root / "head-jax-cache"
    try:
        cache = {"JAX_COMPILATION_CACHE_DIR": str(cluster.jax_cache)}
        cluster.start_head(num_cpus=1, resources=json.dumps({HEAD_RESOURCE: 1}), env=cache)
        yield cluster
    finally:
        cluster.stop()


@contextlib.contextmanager
def worker_node(cluster: LocalCluster, ip: str, env: dict | None = None):
    """A worker node (1 CPU) on `ip` joined to the head, with `env` its own variables; its node
    id. Killed at the end if the test has not killed it, and waited for until the head counts
    it dead, so that the next test starts with the head alone."""
    cluster.add_worker(ip, num_cpus=1, env=env)
    try:
        cluster.wait_for_nodes(2)
        log(f"worker node {ip} joined")
        yield cluster.node_ids[ip]
    finally:
        if ip in cluster.nodes:
            cluster.kill_node(ip)
        cluster.wait_for_nodes(1)
        log("the head is alone")


def failure(cluster: LocalCluster, job: str, message: str) -> str:
    """A failure message: what went wrong, the end of the job's logs without its progress bars,
    and the tails of the cluster's logs."""
    lines = [line for line in re.split(r"[\r\n]+", cluster.job_logs(job)) if line.strip() and "%|" not in line]
    logs = "\n".join(lines[-60:])
    return f"{message}\n--- job {job} logs:\n{logs}\n{cluster.log_tails()}"


def status_of(cluster: LocalCluster, job: str) -> str | None:
    with contextlib.suppress(OSError, ValueError, KeyError):  # a busy dashboard is asked again
        return cluster.api(f"/api/jobs/{job}")["status"]
    return None


def submit(cluster: LocalCluster, job: str, entrypoint: list[str], options: tuple[str, ...] = ()) -> None:
    result = cluster.submit(entrypoint, timeout=120, submission_id=job, options=options)
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:] + cluster.log_tails()
    log(f"submitted {job}")


def wait_while_running(cluster: LocalCluster, job: str, what: str, ready):
    """Poll `ready()` until it returns something true, and return that; a failure when the
    job ends first or WAIT_S pass."""
    deadline, asked = time.monotonic() + WAIT_S, 0.0
    while not (found := ready()):
        if time.monotonic() > deadline:
            pytest.fail(failure(cluster, job, f"not within {WAIT_S} s: {what}"))
        if time.monotonic() - asked > 1:
            asked = time.monotonic()
            if (status := status_of(cluster, job)) in ENDED:
                pytest.fail(failure(cluster, job, f"the job ended ({status}) before {what}"))
        time.sleep(POLL_S)
    log(what)
    return found


def assert_succeeded(cluster: LocalCluster, job: str, timeout: float = WAIT_S) -> None:
    status = cluster.wait_for_job(job, timeout=timeout)
    log(f"{job} {status}")
    assert status == "SUCCEEDED", failure(cluster, job, f"the job {status}")


@contextlib.contextmanager
def head_cpu_held(cluster: LocalCluster, root: Path):
    """The head's only CPU reserved by a job pinned to the head until a file appears, so that
    tasks wait for the worker node, however long it takes to join and start them while the
    head could have done them all; a function that ends the job and frees the CPU (called at
    the end anyway). Meanwhile the job demonstrates a seed in the head's copy of the working
    directory, which compiles the simulator's numba functions there for the head's workers
    (the worker node's first worker compiles them in its own copy)."""
    release = root / "release-the-head"
    job = f"hold-{secrets.token_hex(4)}"
    warm_up = ["evodemo", "demos", "generate", "--config", "configs/quick.yaml", "--seeds", str(FIRST_SEED)]
    warm_up += ["--store", str(root / "warm-up"), "--no-ray"]
    hold = f"{shlex.join(warm_up)}; while [ ! -e {shlex.quote(str(release))} ]; do sleep 0.2; done"
    options = ("--entrypoint-num-cpus", "1", "--entrypoint-resources", json.dumps({HEAD_RESOURCE: 1}))
    submit(cluster, job, ["sh", "-c", hold], options)
    try:
        wait_while_running(cluster, job, "the head's CPU is held", lambda: status_of(cluster, job) == "RUNNING")
        yield release.touch
    finally:
        release.touch()


def running(cluster: LocalCluster, ip: str, task: str) -> int:
    """How many of the node's workers run `task` (Ray names a worker's process after its task)."""
    titles = []
    for pid in cluster.node_pids(ip):
        with contextlib.suppress(OSError):
            titles.append(Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")[0].decode(errors="replace"))
    return sum(title == f"ray::{task}" for title in titles)


def opened(path: Path) -> DemoStore | None:
    try:
        return DemoStore(path)
    except StoreError:
        return None


@pytest.mark.slow
def test_a_sweep_stores_every_seed_once_when_the_worker_node_is_killed_in_the_middle(cluster, tmp_path):
    worker_ip, store_path = "127.0.0.3", tmp_path / "store"
    seeds = list(range(FIRST_SEED, FIRST_SEED + SEEDS))
    job = f"sweep-{secrets.token_hex(4)}"
    with worker_node(cluster, worker_ip) as worker_id, head_cpu_held(cluster, tmp_path) as release_the_head:
        generate = ["evodemo", "demos", "generate", "--config", "configs/quick.yaml", "--config", "tests/slow-ga.yaml"]
        generate += ["--seeds", f"{seeds[0]}-{seeds[-1]}", "--store", str(store_path), "--address", "auto"]
        submit(cluster, job, generate)
        store = wait_while_running(cluster, job, "the sweep made its store", lambda: opened(store_path))

        def stored():
            episodes = store.episodes(columns=["seed", "node_id"])
            return episodes if episodes.num_rows else None

        at_kill = wait_while_running(cluster, job, "the worker node stored seeds", stored)
        in_flight = running(cluster, worker_ip, "demo_chunk")
        killed_at = datetime.now(UTC)
        cluster.kill_node(worker_ip)
        release_the_head()
        log(f"killed the worker node running {in_flight} task(s), {at_kill.num_rows} of {SEEDS} seeds stored")
        assert set(at_kill["node_id"].to_pylist()) == {worker_id}, "the head ran tasks while its CPU was held"
        assert at_kill.num_rows < SEEDS, "the sweep was over before the worker node could be killed"
        assert_succeeded(cluster, job)

    episodes = DemoStore(store_path).episodes(columns=["seed", "node_id", "created_at"])
    assert sorted(episodes["seed"].to_pylist()) == seeds
    # Readers hide a seed stored twice; the part files themselves hold each seed once.
    parts = sorted((store_path / "episodes").glob("part-*.parquet"))
    assert sorted(seed for part in parts for seed in pq.read_table(part, columns=["seed"])["seed"].to_pylist()) == seeds
    assert maintenance.verify(DemoStore(store_path)) == []
    rows = episodes.to_pylist()
    by_worker = {row["seed"] for row in rows if row["node_id"] == worker_id}
    by_head = {row["seed"] for row in rows if row["node_id"] == cluster.node_ids[cluster.head_ip]}
    assert set(at_kill["seed"].to_pylist()) <= by_worker and by_head and by_worker | by_head == set(seeds)
    assert max(row["created_at"] for row in rows if row["node_id"] == worker_id) <= killed_at
    log(f"seeds stored by the worker node {sorted(by_worker)}, by the head {len(by_head)}")


def trainer_pid(run_dir: Path) -> int | None:
    """The process training a run: its TensorBoard event file, made when learning starts, is
    named events.out.tfevents.<time>.<host>.<pid>.<n>."""
    files = sorted(run_dir.glob("tb/*/events.out.tfevents.*"))
    return int(files[0].name.split(".")[-2]) if files else None


def learning_curve_steps(run_dir: Path) -> list[int]:
    with open(run_dir / "learning_curve.csv", newline="") as handle:
        return [int(row["timesteps"]) for row in csv.DictReader(handle)]


def of_the_driver(cluster: LocalCluster, job: str, kind: str) -> list[dict] | None:
    """The tasks or actors (`kind`) of a submitted job's driver, from Ray's state API; None
    while the driver has not started or the dashboard does not answer."""
    with contextlib.suppress(OSError, ValueError, KeyError):
        if ray_job := cluster.api(f"/api/jobs/{job}").get("job_id"):
            query = f"detail=false&limit=1000&filter_keys=job_id&filter_predicates=%3D&filter_values={ray_job}"
            return cluster.api(f"/api/v0/{kind}?{query}")["data"]["result"]["result"]
    return None


def runs_submitted(cluster: LocalCluster, job: str) -> tuple[list[dict]] | None:
    """(the actors of the training's driver,) once it has submitted both runs and its actors are
    up, each on its node; else None."""
    tasks, actors = of_the_driver(cluster, job, "tasks"), of_the_driver(cluster, job, "actors")
    if tasks is None or actors is None or sum(task["type"] == "NORMAL_TASK" for task in tasks) < 2:
        return None
    return (actors,) if all(actor["state"] == "ALIVE" for actor in actors) else None


@pytest.mark.slow
def test_a_run_training_on_the_killed_worker_node_finishes_on_the_head_from_its_checkpoint(cluster, tmp_path):
    worker_ip, models = "127.0.0.4", tmp_path / "models"
    runs = [models / "dqn" / f"run-{k}" for k in (0, 1)]
    job = f"train-{secrets.token_hex(4)}"
    head_id = cluster.node_ids[cluster.head_ip]
    with head_cpu_held(cluster, tmp_path) as release_the_head:
        train = ["evodemo", "train", "--config", "configs/quick.yaml", "--config", str(TRAIN_CONFIG), "--algo", "dqn"]
        train += ["--runs", "2", "--store", str(tmp_path / "no-demos"), "--out", str(models), "--address", "auto"]
        submit(cluster, job, train)
        # The training's progress board (an actor without resources) goes to any node, and the
        # whole training fails when the node it is on dies: made while the head is the only
        # node, it is on the head. The runs wait for a CPU: one goes to the worker node when it
        # joins, the other to the head when its CPU is released.
        submitted = "the training submitted its runs"
        (actors,) = wait_while_running(cluster, job, submitted, lambda: runs_submitted(cluster, job))
        assert {actor["node_id"] for actor in actors} <= {head_id}, actors
        with worker_node(cluster, worker_ip) as worker_id:

            def run_on_the_worker() -> Path | None:
                pids = cluster.node_pids(worker_ip)
                return next((run for run in runs if trainer_pid(run) in pids), None)

            killed = wait_while_running(cluster, job, "a run trains on the worker node", run_on_the_worker)
            release_the_head()
            half = f"{killed.name} checkpointed at half its budget or later"
            wait_while_running(cluster, job, half, lambda: (checkpoint_step(killed) or 0) >= BUDGET // 2)
            assert not (killed / "metrics.json").exists(), f"{killed.name} finished before the worker node was killed"
            cluster.kill_node(worker_ip)
            step = checkpoint_step(killed)
            log(f"killed the worker node with {killed.name} at its checkpoint at step {step}")
            assert BUDGET // 2 <= step < BUDGET and not (killed / "metrics.json").exists()
            assert_succeeded(cluster, job)

    metrics = {run: json.loads((run / "metrics.json").read_text()) for run in runs}
    resumed = metrics[killed]
    assert (resumed["resumed_from_step"], resumed["resumes"]) == (step, 1)
    assert resumed["node_id"] == head_id != worker_id
    assert resumed["timesteps"] == resumed["env_steps"] == BUDGET
    assert learning_curve_steps(killed) == list(range(EVAL_FREQ, BUDGET + 1, EVAL_FREQ))
    assert published_directory(killed / CHECKPOINT_DIR) is None
    (other,) = set(runs) - {killed}
    assert (metrics[other]["resumed_from_step"], metrics[other]["resumes"]) == (None, 0)
    assert metrics[other]["node_id"] == head_id and metrics[other]["env_steps"] == BUDGET
    assert learning_curve_steps(other) == list(range(EVAL_FREQ, BUDGET + 1, EVAL_FREQ))


@pytest.mark.slow
def test_a_jax_tuning_study_submitted_to_two_nodes_trains_a_trial_on_each_with_its_nodes_own_programs(
    cluster, tmp_path
):
    """`ray job submit` of a tiny JAX learner study: its two trials run at once, one on each
    node's only CPU, each with XLA bounded to one thread and its compiled programs kept in its
    own node's cache; the better trial is trained again, and the study finishes."""
    worker_ip, out, worker_cache = "127.0.0.5", tmp_path / "study", tmp_path / "worker-jax-cache"
    job = f"tune-{secrets.token_hex(4)}"
    with worker_node(cluster, worker_ip, env={"JAX_COMPILATION_CACHE_DIR": str(worker_cache)}):
        tune = ["evodemo", "tune", "ppo", "--config", "configs/quick.yaml", "--config", "tests/tiny.yaml"]
        tune += ["--config", "tests/tune-tiny-jax.yaml", "--backend", "jax", "--out", str(out), "--address", "auto"]
        submit(cluster, job, tune)
        # Each node compiles its programs (no cache of its own yet): minutes when the machine is busy.
        assert_succeeded(cluster, job, timeout=4 * WAIT_S)

    summary = json.loads((out / "summary.json").read_text())
    assert summary["statuses"] == {"finished": 2} and summary["selection"]["runs"] == 1, summary
    trials = [d for d in (out / "ray_tune" / "study").iterdir() if d.is_dir()]
    last_results = [json.loads((d / "result.json").read_text().splitlines()[-1]) for d in trials]
    assert sorted(r["node_ip"] for r in last_results) == sorted([cluster.head_ip, worker_ip])
    assert all(jax_runtime.THREAD_FLAGS in r["xla_flags"] for r in last_results), last_results
    (retrained,) = (out / "selection").glob("*/ppo/run-1/metrics.json")
    assert json.loads(retrained.read_text())["backend"] == "jax"
    for cache in (cluster.jax_cache, worker_cache):
        assert any(cache.iterdir()), f"no compiled program in {cache}"
