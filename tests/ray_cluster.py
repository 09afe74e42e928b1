"""A real Ray head (and worker nodes) on loopback for integration tests, stopped by process group.

Ray picks every port it can itself (the GCS port, the dashboard's, the agents', the node
managers'), so no port is chosen here and released before Ray binds it; the GCS address and the
dashboard URL are read back from the running head. The one port Ray cannot pick, the Ray client
server's, is a free port chosen just before the start, and a head that fails to bind it is
started again with another.
"""

from __future__ import annotations

import contextlib
import ipaddress
import json
import os
import secrets
import shutil
import signal
import socket
import subprocess
import tempfile
import time
import urllib.request
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
START_ATTEMPTS = 3
BIND_FAILURES = ("address already in use", "failed to bind", "errno 98")


def free_port() -> int:
    """A port free at this moment (another process may take it before it is used: retry then)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _process_table() -> dict[int, tuple[str, int, int, int]]:
    """pid -> (state, parent pid, process group, session) of every process (Linux)."""
    table = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                state, parent, group, session = (entry / "stat").read_text().rsplit(")", 1)[1].split()[:4]
                table[int(entry.name)] = (state, int(parent), int(group), int(session))
            except (OSError, ValueError):
                continue
    return table


def _descendants(root: int, table: dict | None = None) -> set[int]:
    """`root` and every process below it."""
    children: dict[int, list[int]] = {}
    for pid, (_, parent, _, _) in (table or _process_table()).items():
        children.setdefault(parent, []).append(pid)
    found, todo = set(), [root]
    while todo:
        pid = todo.pop()
        if pid not in found:
            found.add(pid)
            todo.extend(children.get(pid, []))
    return found


def _proc_address(text: str) -> str:
    """An address of /proc/net/tcp{,6} (32-bit words in host order) as text."""
    words = [bytes.fromhex(text[i : i + 8])[::-1] for i in range(0, len(text), 8)]
    return str(ipaddress.ip_address(b"".join(words)))


def listening_sockets(root: int) -> list[tuple[str, str, int]]:
    """(program, address, port) of every TCP socket listening in process `root` or below it (Linux)."""
    listening = {}
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        with contextlib.suppress(OSError):
            for line in Path(table).read_text().splitlines()[1:]:
                fields = line.split()
                if fields[3] == "0A":  # LISTEN
                    address, port = fields[1].split(":")
                    listening[fields[9]] = (_proc_address(address), int(port, 16))
    found = []
    for pid in sorted(_descendants(root)):
        try:
            program = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")[0].decode(errors="replace")
            links = [os.readlink(f"/proc/{pid}/fd/{fd}") for fd in os.listdir(f"/proc/{pid}/fd")]
        except OSError:
            continue
        for link in links:
            if link.startswith("socket:[") and link[8:-1] in listening:
                found.append((os.path.basename(program), *listening[link[8:-1]]))
    return found


def is_loopback(address: str) -> bool:
    ip = ipaddress.ip_address(address)
    mapped = getattr(ip, "ipv4_mapped", None)
    return ip.is_loopback or (mapped is not None and mapped.is_loopback)


def _node_processes(root: int) -> set[int]:
    """The processes of a node started as session leader `root`: every process below it, and
    any process of its session or group that was reparented (whose parent exited)."""
    table = _process_table()
    members = {pid for pid, (_, _, group, session) in table.items() if root in (group, session)}
    return _descendants(root, table) | members


def _gone(pid: int) -> bool:
    """The process has ended (no longer listed, or a zombie waiting to be reaped)."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] in ("Z", "X")
    except (OSError, IndexError):
        return True


def _tail(path: Path, lines: int) -> str:
    """The last lines of a log, without Ray's periodic state dumps."""
    try:
        text = path.read_text(errors="replace").splitlines()
        return "\n".join([line for line in text if "[state-dump]" not in line][-lines:])
    except OSError as error:
        return f"({error})"


class NodeExited(RuntimeError):
    """A `ray start` process ended while the cluster was coming up."""


class LocalCluster:
    """`ray start --block` processes, each in its own process group, with their own token and
    a temporary directory for each node; `stop()` ends exactly these processes, `kill_node()`
    a worker node's as a crash would."""

    def __init__(self, root: Path, multi_node: bool = False) -> None:
        """One node binds 127.0.0.1 (Ray's single-node mode); several nodes each get their own
        loopback alias, the head 127.0.0.2, since Ray rewrites 127.0.0.1 in multi-node mode."""
        self.root = root
        self.head_ip = "127.0.0.2" if multi_node else "127.0.0.1"
        # Ray's socket paths must stay under 107 bytes, so its files go to a short directory.
        self.ray_dir = Path(tempfile.mkdtemp(prefix="rc-", dir="/tmp"))
        self.temp_dirs = [self.ray_dir]
        """Every node's temporary directory, the head's first."""
        self.token_path = root / "auth_token"
        self.token_path.write_text(secrets.token_hex(32))
        self.env = dict(
            os.environ,
            RAY_AUTH_TOKEN_PATH=str(self.token_path),
            RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER="1" if multi_node else "0",
            RAY_USAGE_STATS_ENABLED="0",
        )
        if multi_node:
            # A node killed by a test is declared dead after 5 missed health checks a second
            # apart (Ray's default: 3 s apart), each still given Ray's 10 s to answer.
            self.env["RAY_health_check_period_ms"] = "1000"
        self.env.pop("RAY_ADDRESS", None)
        self.processes: list[subprocess.Popen] = []
        self.nodes: dict[str, subprocess.Popen] = {}
        """The running `ray start` process of each node, by node IP."""
        self.node_ids: dict[str, str] = {}
        """Ray's node id of each alive node, by node IP, as of the last wait_for_nodes."""
        self._gcs_address: str | None = None
        self._dashboard_url: str | None = None

    @property
    def gcs_address(self) -> str:
        """host:port of the head's GCS, which the head chose and wrote into its temporary directory."""
        if self._gcs_address is None:
            written = self.ray_dir / "ray_current_cluster"
            address = written.read_text().strip() if written.is_file() else ""
            if not address:
                raise RuntimeError(f"the head has not written its address yet; see {self.root}")
            self._gcs_address = address
        return self._gcs_address

    @property
    def dashboard_url(self) -> str:
        if self._dashboard_url is None:
            raise RuntimeError("the dashboard URL is known once the head is up (start_head)")
        return self._dashboard_url

    def _start(self, args: list[str], log_name: str, ip: str, env: dict | None = None) -> subprocess.Popen:
        """`ray start` of a node; `env`: variables of this node's processes only (its raylet's,
        which its workers inherit), as another machine would have its own."""
        with open(self.root / log_name, "w") as log:
            process = subprocess.Popen(
                ["ray", "start", "--block", "--disable-usage-stats", *args],
                env={**self.env, **(env or {})},
                stdout=log,
                stderr=subprocess.STDOUT,
                start_new_session=True,
            )
        self.processes.append(process)
        self.nodes[ip] = process
        return process

    def _start_retrying_bind_failures(self, args_for, log_name: str, nodes: int, env: dict | None = None) -> None:
        """Start a node with `args_for()` (fresh ports each time) until it binds its ports."""
        for attempt in range(START_ATTEMPTS):
            process = self._start(args_for(), log_name, self.head_ip, env)
            try:
                self.wait_for_nodes(nodes)
                return
            except NodeExited:
                log = (self.root / log_name).read_text().lower()
                if attempt + 1 == START_ATTEMPTS or not any(failure in log for failure in BIND_FAILURES):
                    raise
                self._stop_process(process)
                self.processes.remove(process)
                self._gcs_address = None
                (self.ray_dir / "ray_current_cluster").unlink(missing_ok=True)

    def start_head(self, num_cpus: int = 2, resources: str | None = None, env: dict | None = None) -> None:
        def args() -> list[str]:
            head = [
                "--head",
                f"--node-ip-address={self.head_ip}",
                "--port=0",
                f"--num-cpus={num_cpus}",
                f"--temp-dir={self.ray_dir}",
                "--dashboard-host=127.0.0.1",
                "--dashboard-port=0",
                "--include-dashboard=true",
                "--dashboard-agent-listen-port=0",
                f"--ray-client-server-port={free_port()}",
            ]
            return [*head, f"--resources={resources}"] if resources else head

        self._start_retrying_bind_failures(args, "head.log", 1, env)

    def add_worker(self, ip: str, num_cpus: int = 1, env: dict | None = None) -> None:
        """Start a worker node (`env`: its own variables, see _start); `wait_for_nodes` says
        when it has joined."""
        if ip in self.nodes:
            raise ValueError(f"a node already runs on {ip}")
        # A directory of its own, as on another machine: a node that shared the head's would
        # unpack a job's working directory again over the one the head's processes run in.
        temp_dir = Path(tempfile.mkdtemp(prefix="rc-", dir="/tmp"))
        self.temp_dirs.append(temp_dir)
        self._start(
            [
                f"--address={self.gcs_address}",
                f"--node-ip-address={ip}",
                f"--num-cpus={num_cpus}",
                f"--temp-dir={temp_dir}",
                "--dashboard-agent-listen-port=0",
            ],
            f"worker-{ip}.log",
            ip,
            env,
        )

    def node_pids(self, ip: str) -> set[int]:
        """The processes of the node on `ip` (its `ray start`, raylet, agents and workers)."""
        return _node_processes(self.nodes[ip].pid)

    def kill_node(self, ip: str, timeout: float = 30) -> None:
        """SIGKILL the worker node on `ip`, as if its machine died: its `ray start` process, its
        process group and every process below it (raylet, agents, the workers running its
        tasks), found by PID; nothing drains or says goodbye to the head. Returns once they
        have all ended; the head notices the node's death by its own health checks."""
        if ip == self.head_ip:
            raise ValueError("kill_node kills worker nodes; stop() stops the head")
        process = self.nodes.pop(ip)
        self.processes.remove(process)
        # Stopped first, until no new one is found, so none forks or is reparented in between.
        stopped: set[int] = set()
        while found := _node_processes(process.pid) - stopped:
            for pid in found:
                with contextlib.suppress(ProcessLookupError):
                    os.kill(pid, signal.SIGSTOP)
            stopped |= found
        with contextlib.suppress(ProcessLookupError):
            os.killpg(process.pid, signal.SIGKILL)
        for pid in stopped:
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGKILL)
        process.wait(timeout=timeout)
        deadline = time.time() + timeout
        while alive := [pid for pid in stopped if not _gone(pid)]:
            if time.time() > deadline:
                raise TimeoutError(f"processes {alive} of the node on {ip} outlived SIGKILL for {timeout} s")
            time.sleep(0.1)

    def run(self, args: list[str], timeout: float = 300, cwd: str | None = None) -> subprocess.CompletedProcess:
        return subprocess.run(args, env=self.env, capture_output=True, text=True, timeout=timeout, cwd=cwd)

    def submit(
        self,
        entrypoint: list[str],
        timeout: float = 600,
        submission_id: str | None = None,
        options: tuple[str, ...] = (),
    ) -> subprocess.CompletedProcess:
        """`ray job submit --working-dir .` (this checkout) of an entrypoint, with more `ray job
        submit` options, waiting for it to finish (with a `submission_id`: only submitted,
        `wait_for_job` waits); retried while the head's job agent is still starting."""
        command = ["ray", "job", "submit", "--address", self.dashboard_url, "--working-dir", ".", *options]
        if submission_id is not None:
            command += ["--no-wait", "--submission-id", submission_id]
        command += ["--", *entrypoint]
        deadline = time.time() + 60
        while True:
            result = self.run(command, timeout=timeout, cwd=str(REPO))
            starting = "No available agent to submit job" in result.stdout + result.stderr
            if not starting or time.time() > deadline:
                return result
            time.sleep(2)

    def api(self, path: str, timeout: float = 10) -> dict:
        """GET of the dashboard's HTTP API (`path` like /api/jobs/ID), authenticated by the token."""
        request = urllib.request.Request(
            self.dashboard_url + path, headers={"Authorization": f"Bearer {self.token_path.read_text().strip()}"}
        )
        opener = urllib.request.build_opener(urllib.request.ProxyHandler({}))  # loopback, never a proxy
        with opener.open(request, timeout=timeout) as response:
            return json.loads(response.read())

    def job_logs(self, submission_id: str) -> str:
        try:
            return self.api(f"/api/jobs/{submission_id}/logs")["logs"]
        except (OSError, ValueError, KeyError) as error:
            return f"(no job logs: {error})"

    def wait_for_job(self, submission_id: str, timeout: float = 300) -> str:
        """Wait until a submitted job has ended; its status (SUCCEEDED, FAILED or STOPPED)."""
        deadline = time.time() + timeout
        while time.time() < deadline:
            try:
                status = self.api(f"/api/jobs/{submission_id}")["status"]
            except (OSError, ValueError, KeyError):
                status = None  # a busy dashboard; asked again
            if status in ("SUCCEEDED", "FAILED", "STOPPED"):
                return status
            time.sleep(1)
        raise TimeoutError(
            f"job {submission_id} did not end in {timeout} s; its logs:\n{self.job_logs(submission_id)[-3000:]}\n"
            + self.log_tails()
        )

    def log_tails(self, lines: int = 15) -> str:
        """The last lines of each node's `ray start` output, and of the Ray logs that tell why a
        node, a task or a job failed: for failure messages."""
        logs = sorted(self.root.glob("*.log"))
        for temp_dir in self.temp_dirs:
            for pattern in ("gcs_server*.out", "raylet*.out", "job-driver-*.log"):
                logs += sorted((temp_dir / "session_latest" / "logs").glob(pattern))
        return "\n".join(f"--- {path}:\n{_tail(path, lines)}" for path in logs)

    def wait_for_nodes(self, count: int, timeout: float = 90) -> None:
        """Wait until `count` nodes are alive; NodeExited when a node's process ends first."""
        deadline = time.time() + timeout
        while time.time() < deadline:
            for p in self.processes:
                if p.poll() is not None:
                    raise NodeExited(f"a ray node exited early (code {p.returncode}); see {self.root}")
            try:
                address = self.gcs_address
            except RuntimeError:
                time.sleep(0.5)
                continue
            alive = self._alive_nodes(address)
            if alive is not None and len(alive) == count:
                self.node_ids = alive
                return
            time.sleep(0.5 if self._dashboard_url else 1)
        raise TimeoutError(f"{count} Ray node(s) did not come up in {timeout} s; see {self.root}\n{self.log_tails()}")

    def _alive_nodes(self, address: str) -> dict[str, str] | None:
        """Node id of each alive node by node IP, None when the cluster does not answer: asked
        of the dashboard once it is known (a request), else of a driver (which finds it)."""
        if self._dashboard_url is not None:
            try:
                nodes = self.api("/api/v0/nodes?detail=false&limit=1000")["data"]["result"]["result"]
            except (OSError, ValueError, KeyError):
                return None
            return {node["node_ip"]: node["node_id"] for node in nodes if node["state"] == "ALIVE"}
        script = (
            f"import json, ray; context = ray.init(address='{address}', _node_ip_address='{self.head_ip}', "
            "log_to_driver=False); print('NODES', json.dumps({'alive': {n['NodeManagerAddress']: n['NodeID'] "
            "for n in ray.nodes() if n['Alive']}, 'dashboard': context.dashboard_url}), flush=True)"
        )
        result = self.run(["python", "-c", script], timeout=60)
        # Ray may print warnings of its own (a busy machine's lagging heartbeats) around it.
        lines = [line for line in result.stdout.splitlines() if line.startswith("NODES ")]
        if result.returncode != 0 or not lines:
            return None
        state = json.loads(lines[-1].removeprefix("NODES "))
        if state["dashboard"]:
            self._dashboard_url = f"http://{state['dashboard']}"
        return state["alive"]

    @staticmethod
    def _stop_process(p: subprocess.Popen, grace_s: float = 20) -> None:
        # `ray start` stops its own processes in order on SIGTERM; a signal to the whole group
        # would stop the GCS first, and the node would wait half a minute to drain through it.
        if p.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                os.kill(p.pid, signal.SIGTERM)
        with contextlib.suppress(subprocess.TimeoutExpired):
            p.wait(timeout=grace_s)
        with contextlib.suppress(ProcessLookupError):
            os.killpg(p.pid, signal.SIGKILL)
        p.wait(timeout=10)

    def stop(self) -> None:
        """Stop the worker nodes, then the head (a node drains through the head's GCS)."""
        for p in reversed(self.processes):
            self._stop_process(p)
        self.processes.clear()
        self.nodes.clear()
        for temp_dir in self.temp_dirs:
            shutil.rmtree(temp_dir, ignore_errors=True)
