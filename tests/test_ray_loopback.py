"""A local Ray that evodemo starts binds loopback only, whatever the process imported first."""

import json
import os
import shutil
import subprocess
import sys
import tempfile

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

LOCAL_RAY = """
import json, ipaddress
import psutil
import ray  # first, as a user's script or `from ray import tune` does: Ray reads its variables now
from orchestrator.ray_session import ray_session

with ray_session(workers=1) as ray:
    sockets = []
    for child in psutil.Process().children(recursive=True):
        try:
            sockets += [c.laddr.ip for c in child.net_connections(kind="inet") if c.status == psutil.CONN_LISTEN]
        except psutil.Error:
            pass
    print(json.dumps({"node": ray.nodes()[0]["NodeManagerAddress"], "listening": sorted(set(sockets))}))
"""


def _fresh_environment(tmp_path) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("RAY_")}
    env.update(PYTHONPATH=ROOT, RAY_TMPDIR=str(tmp_path), RAY_USAGE_STATS_ENABLED="0")
    return env


def test_importing_the_orchestrator_keeps_the_ray_it_will_start_on_loopback(tmp_path):
    code = "import os, orchestrator; print(os.environ.get('RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER'))"
    out = subprocess.run(
        [sys.executable, "-c", code], env=_fresh_environment(tmp_path), capture_output=True, text=True, check=True
    )
    assert out.stdout.strip() == "0"


@pytest.mark.cluster
@pytest.mark.slow
def test_a_local_ray_started_after_ray_was_imported_listens_on_loopback_only(tmp_path):
    ray_files = tempfile.mkdtemp(prefix="ray", dir="/tmp")  # Ray's socket paths must stay short
    try:
        out = subprocess.run(
            [sys.executable, "-c", LOCAL_RAY],
            env=_fresh_environment(ray_files),
            capture_output=True,
            text=True,
            timeout=300,
            cwd=tmp_path,
        )
    finally:
        shutil.rmtree(ray_files, ignore_errors=True)
    assert out.returncode == 0, out.stderr[-2000:]
    seen = json.loads(out.stdout.strip().splitlines()[-1])
    assert seen["node"] == "127.0.0.1"
    assert seen["listening"], "no listening socket of the local Ray was found"
    outside = [ip for ip in seen["listening"] if not ip.removeprefix("::ffff:").startswith("127.")]
    assert not outside, f"the local Ray listens beyond loopback on {outside}"
