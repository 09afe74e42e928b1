"""A real Ray head (and worker nodes) on loopback for integration tests, stopped by process group."""

from __future__ import annotations

import contextlib
import os
import secrets
import shutil
import signal
import socket
import subprocess
import tempfile
import time
from pathlib import Path


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class LocalCluster:
    """`ray start --block` processes, each in its own process group, with their own token and
    temporary directory; `stop()` ends exactly these processes."""

    def __init__(self, root: Path, multi_node: bool = False) -> None:
        """One node binds 127.0.0.1 (Ray's single-node mode); several nodes each get their own
        loopback alias, the head 127.0.0.2, since Ray rewrites 127.0.0.1 in multi-node mode."""
        self.root = root
        self.head_ip = "127.0.0.2" if multi_node else "127.0.0.1"
        # Ray's socket paths must stay under 107 bytes, so its files go to a short directory.
        self.ray_dir = Path(tempfile.mkdtemp(prefix="rc-", dir="/tmp"))
        self.token_path = root / "auth_token"
        self.token_path.write_text(secrets.token_hex(32))
        self.env = dict(
            os.environ,
            RAY_AUTH_TOKEN_PATH=str(self.token_path),
            RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER="1" if multi_node else "0",
            RAY_USAGE_STATS_ENABLED="0",
        )
        self.env.pop("RAY_ADDRESS", None)
        self.processes: list[subprocess.Popen] = []
        self.gcs_port = free_port()
        self.dashboard_port = free_port()

    @property
    def dashboard_url(self) -> str:
        return f"http://127.0.0.1:{self.dashboard_port}"

    def _start(self, args: list[str], log_name: str) -> None:
        # Ports of their own, so that no node collides with another Ray on this machine.
        args = [
            *args,
            f"--dashboard-agent-listen-port={free_port()}",
            f"--dashboard-agent-grpc-port={free_port()}",
            f"--metrics-export-port={free_port()}",
            f"--runtime-env-agent-port={free_port()}",
            f"--node-manager-port={free_port()}",
            f"--object-manager-port={free_port()}",
        ]
        with open(self.root / log_name, "w") as log:
            self.processes.append(
                subprocess.Popen(
                    ["ray", "start", "--block", "--disable-usage-stats", *args],
                    env=self.env,
                    stdout=log,
                    stderr=subprocess.STDOUT,
                    start_new_session=True,
                )
            )

    def start_head(self, num_cpus: int = 2, resources: str | None = None) -> None:
        args = [
            "--head",
            f"--node-ip-address={self.head_ip}",
            f"--port={self.gcs_port}",
            f"--num-cpus={num_cpus}",
            f"--temp-dir={self.ray_dir}",
            "--dashboard-host=127.0.0.1",
            f"--dashboard-port={self.dashboard_port}",
            "--include-dashboard=true",
        ]
        if resources:
            args.append(f"--resources={resources}")
        self._start(args, "head.log")
        self.wait_for_nodes(1)

    def add_worker(self, ip: str, num_cpus: int = 1) -> None:
        self._start(
            [
                f"--address={self.head_ip}:{self.gcs_port}",
                f"--node-ip-address={ip}",
                f"--num-cpus={num_cpus}",
                "--dashboard-host=127.0.0.1",
            ],
            f"worker-{ip}.log",
        )

    def run(self, args: list[str], timeout: float = 300, cwd: str | None = None) -> subprocess.CompletedProcess:
        return subprocess.run(args, env=self.env, capture_output=True, text=True, timeout=timeout, cwd=cwd)

    def submit(self, entrypoint: list[str], timeout: float = 600) -> subprocess.CompletedProcess:
        """`ray job submit --working-dir .` of an entrypoint, waiting for it to finish; retried
        while the head's job agent is still starting."""
        command = ["ray", "job", "submit", "--address", self.dashboard_url, "--working-dir", ".", "--", *entrypoint]
        deadline = time.time() + 60
        while True:
            result = self.run(command, timeout=timeout)
            starting = "No available agent to submit job" in result.stdout + result.stderr
            if not starting or time.time() > deadline:
                return result
            time.sleep(2)

    def wait_for_nodes(self, count: int, timeout: float = 90) -> None:
        deadline = time.time() + timeout
        script = (
            f"import ray; ray.init(address='{self.head_ip}:{self.gcs_port}', _node_ip_address='{self.head_ip}', "
            "log_to_driver=False); print(sum(1 for n in ray.nodes() if n['Alive']))"
        )
        while time.time() < deadline:
            for p in self.processes:
                if p.poll() is not None:
                    raise RuntimeError(f"a ray node exited early; see {self.root}")
            result = self.run(["python", "-c", script], timeout=60)
            if result.returncode == 0 and result.stdout.strip().splitlines()[-1:] == [str(count)]:
                return
            time.sleep(1)
        raise TimeoutError(f"{count} Ray node(s) did not come up in {timeout} s; see {self.root}")

    def stop(self) -> None:
        for p in reversed(self.processes):
            if p.poll() is None:
                os.killpg(p.pid, signal.SIGTERM)
        deadline = time.time() + 20
        for p in self.processes:
            with contextlib.suppress(subprocess.TimeoutExpired):
                p.wait(timeout=max(0.1, deadline - time.time()))
            with contextlib.suppress(ProcessLookupError):
                os.killpg(p.pid, signal.SIGKILL)
            p.wait(timeout=10)
        shutil.rmtree(self.ray_dir, ignore_errors=True)
