"""Two nodes that share nothing but a bucket: a head and a worker on loopback aliases, each
with a cache of its own, and an S3 API on loopback (moto). `evodemo run` submitted as a job,
with its store and run directory on the bucket, trains runs on both nodes, benchmarks and
reports, and everything it wrote is on the bucket."""

import json

import pytest
from ray_cluster import REPO, LocalCluster
from s3_server import s3_server  # noqa: F401  (the session fixture)

from orchestrator.run_storage import CACHE_ENV
from workloads.learners import registry
from workloads.run_layout import BUCKET_CHECKPOINTS

CONFIGS = ["--config", "configs/quick.yaml", "--config", "tests/tiny.yaml", "--config", "tests/tiny-study.yaml"]


@pytest.mark.cluster
@pytest.mark.slow
def test_a_study_on_two_nodes_that_share_only_a_bucket(tmp_path, s3_server):  # noqa: F811
    bucket = s3_server.create_bucket()
    out = s3_server.s3_uri(bucket, "study")
    caches = {"head": tmp_path / "cache-head", "worker": tmp_path / "cache-worker"}
    cluster = LocalCluster(tmp_path, multi_node=True)
    cluster.head_ip = "127.0.0.12"  # aliases of its own, apart from the other two-node tests
    shared = dict(cluster.env)
    local_before = sorted(p.name for p in REPO.iterdir())
    try:
        cluster.env = {**shared, CACHE_ENV: str(caches["head"])}
        cluster.start_head(num_cpus=1)
        cluster.env = {**shared, CACHE_ENV: str(caches["worker"])}
        cluster.add_worker("127.0.0.13", num_cpus=1)
        cluster.wait_for_nodes(2)
        node_ids = {"head": cluster.node_ids[cluster.head_ip], "worker": cluster.node_ids["127.0.0.13"]}
        cluster.env = shared
        result = cluster.submit(
            ["evodemo", "run", *CONFIGS, "--runs", "1", "--out", out, "--address", "auto"], timeout=900
        )
        assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    finally:
        cluster.stop()

    client = s3_server.client()
    listing = client.list_objects_v2(Bucket=bucket, Prefix="study/").get("Contents", [])
    stored = {item["Key"] for item in listing}
    for name in ("config.yaml", "report.md", "report.html", "summary.json", "figures/fig5_agents.png"):
        assert f"study/{name}" in stored, name
    assert not [key for key in stored if f"/{BUCKET_CHECKPOINTS}/" in key]
    trained_on = {}
    for learner in registry.paper_learners():
        for run in (0,):
            key = f"study/models/{learner}/run-{run}/metrics.json"
            assert key in stored, key
            trained_on[(learner, run)] = json.loads(client.get_object(Bucket=bucket, Key=key)["Body"].read())["node_id"]
    assert set(trained_on.values()) == set(node_ids.values()), trained_on  # runs trained on both nodes

    # Each node trained in its own cache: a run is in the cache of the node that trained it,
    # finished there (the head's also holds every run, pulled for the benchmark and report);
    # and nothing was written into the checkout.
    for (learner, run), node in trained_on.items():
        cache = caches["worker" if node == node_ids["worker"] else "head"]
        assert list(cache.rglob(f"study/models/{learner}/run-{run}/metrics.json")), (learner, node)
    assert sorted(p.name for p in REPO.iterdir()) == local_before
    summary = json.loads(client.get_object(Bucket=bucket, Key="study/summary.json")["Body"].read())
    assert {row["agent"] for row in summary["agents"]} >= {*registry.paper_learners(), "ga"}
