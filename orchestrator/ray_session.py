"""Starting or joining Ray, kept on loopback, streaming task results as they finish, and fanning
work out on Ray or serially with one error path."""

from __future__ import annotations

import contextlib
import os
import socket
from collections.abc import Callable, Iterable, Iterator, Sequence
from typing import Any

from orchestrator.errors import UserError
from workloads.compiled import start_compiling

CONNECT_TIMEOUT_S = 10.0
"""How long a cluster address may take to accept a connection, and again to answer in Ray's
protocol, before a command gives up: a Ray head answers in well under a second, while ray.init
retries an address where nothing answers for many minutes."""


def check_cluster_address(address: str, timeout_s: float | None = None) -> None:
    """UserError, within 2 x timeout_s (default CONNECT_TIMEOUT_S), unless something answers
    Ray's protocol (gRPC, as a head's GCS or a Ray Client server does) at `address`: HOST:PORT,
    ray://HOST:PORT, or 'auto' (resolved as ray.init resolves it). Nothing is started and
    nothing is written."""
    timeout_s = CONNECT_TIMEOUT_S if timeout_s is None else timeout_s
    if address == "local":  # ray.init starts a new local Ray for it
        return
    target = address.removeprefix("ray://")
    if target == "auto":
        from ray._private.services import canonicalize_bootstrap_address

        try:
            target = canonicalize_bootstrap_address("auto")
        except (ConnectionError, ValueError):
            target = None
        if target is None:
            raise UserError(
                f"--address {address}: no Ray cluster runs on this machine (nor at RAY_ADDRESS); "
                "start one with `ray start --head`, or give the head's HOST:PORT"
            )
    host, colon, port = target.rpartition(":")
    host = host.strip("[]")
    if not colon or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise UserError(
            f"--address {address!r}: expected the HOST:PORT of a Ray head (e.g. 127.0.0.1:6379), "
            "ray://HOST:PORT, or auto"
        )
    advice = f"check that `ray start --head --port={port}` runs on {host} and that the host and port are right"
    try:
        with socket.create_connection((host, int(port)), timeout=timeout_s):
            pass
    except OSError as error:
        reason = "timed out" if isinstance(error, TimeoutError) else (error.strerror or type(error).__name__)
        raise UserError(f"--address {address}: no Ray cluster answers there ({reason.lower()}); {advice}") from None
    if os.environ.get("RAY_USE_TLS", "0").lower() in ("1", "true"):
        return  # a TLS head does not answer a plain channel; ray.init itself tells
    import grpc

    channel = grpc.insecure_channel(f"{host}:{port}")
    try:
        grpc.channel_ready_future(channel).result(timeout=timeout_s)
    except grpc.FutureTimeoutError:
        raise UserError(
            f"--address {address}: something listens there but does not answer as a Ray cluster "
            f"within {timeout_s:.0f} s; {advice}"
        ) from None
    finally:
        channel.close()


@contextlib.contextmanager
def ray_session(address: str | None = None, workers: int | None = None, env_vars: dict[str, str] | None = None):
    """Use the running Ray (tests start one), join `address`, or start a local one.

    A local Ray uses `workers` CPUs (default: all) and binds to 127.0.0.1 with no dashboard.
    Ray is shut down on exit only if this session started it. An `address` where no cluster
    answers is a UserError within seconds (see check_cluster_address), before Ray is asked.
    `env_vars` is the environment every worker of this session's job starts with (its
    runtime_env, which Ray merges into each task's and actor's own), for work whose libraries
    read it when they load, such as Ray Tune's trials; a Ray this process runs already must
    have it (UserError otherwise: it cannot be given to a job that started).
    """
    import ray

    if ray.is_initialized():
        _check_job_environment(ray, env_vars or {})
        yield ray
        return
    runtime_env = {"env_vars": dict(env_vars)} if env_vars else None
    if address:
        check_cluster_address(address)
    try:
        if address:
            ray.init(address=address, log_to_driver=False, runtime_env=runtime_env)
        else:
            # While Ray starts, the plant's kernels compile once in a child process, so that the
            # workers load them from the shared cache instead of each compiling them.
            compiling = start_compiling()
            try:
                _keep_local_ray_on_loopback()
                ray.init(
                    num_cpus=workers or os.cpu_count(),
                    include_dashboard=False,
                    log_to_driver=False,
                    configure_logging=True,
                    logging_level="WARNING",
                    runtime_env=runtime_env,
                )
            except BaseException:
                compiling.kill()
                raise
            finally:
                compiling.wait()
    except (ConnectionError, RuntimeError, ValueError) as error:
        target = address or "a local Ray"
        raise UserError(f"cannot start or join Ray at {target}: {str(error).splitlines()[0]}") from None
    try:
        yield ray
    finally:
        ray.shutdown()


def _keep_local_ray_on_loopback() -> None:
    """A process that imported Ray before evodemo's package set RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER
    (a user's script, `from ray import tune` first) read it unset, and a Ray it started would bind
    the machine's address; where the variable says 0, this process's Ray keeps to loopback all
    the same (the processes Ray starts read the variable themselves)."""
    from ray._private import ray_constants

    if os.environ.get(ray_constants.ENABLE_RAY_CLUSTERS_ENV_VAR) == "0":
        ray_constants.ENABLE_RAY_CLUSTER = False


def _check_job_environment(ray, env_vars: dict[str, str]) -> None:
    """UserError when the job of the Ray this process already runs does not give its workers
    `env_vars`."""
    if not env_vars:
        return
    given = ray.get_runtime_context().runtime_env.get("env_vars") or {}
    missing = sorted(key for key, value in env_vars.items() if given.get(key) != value)
    if missing:
        raise UserError(
            f"the Ray this process already started does not start its workers with {', '.join(missing)} set "
            "as this work needs; run it in a new process, which starts or joins Ray with them"
        )


def node_id() -> str:
    """The Ray node this runs on, or 'local:<host>' outside a Ray worker."""
    try:
        import ray

        if ray.is_initialized():
            return ray.get_runtime_context().get_node_id()
    except Exception:  # outside a Ray worker the node is just this machine
        pass
    return f"local:{os.uname().nodename}"


def cluster_cpus(ray) -> int:
    return max(1, int(ray.cluster_resources().get("CPU", 1)))


def stream_results(ray, submit: Callable, items: Iterable, max_in_flight: int) -> Iterator[tuple[object, object]]:
    """Submit `submit(item)` for each item with at most `max_in_flight` running; yield
    (item, result) in completion order, or (item, exception) when a task failed for good."""
    pending: dict = {}
    iterator = iter(items)
    exhausted = False
    while pending or not exhausted:
        while not exhausted and len(pending) < max_in_flight:
            try:
                item = next(iterator)
            except StopIteration:
                exhausted = True
                break
            pending[submit(item)] = item
        if not pending:
            break
        done, _ = ray.wait(list(pending), num_returns=1)
        for ref in done:
            item = pending.pop(ref)
            try:
                yield item, ray.get(ref)
            except Exception as error:  # a task that failed after its retries; the sweep goes on
                yield item, error


class FanOut:
    """Runs one task over many items, as Ray tasks (inside a `fan_out(use_ray=True)` session) or
    one after another in this process, with the same error path: an item whose task raises
    yields that exception as its outcome, and the other items go on."""

    def __init__(self, ray=None) -> None:
        self.ray = ray
        """The Ray module of the session, or None when the items run in this process."""

    @property
    def workers(self) -> int:
        """Tasks that run at once: the cluster's CPUs on Ray, 1 in this process."""
        return 1 if self.ray is None else cluster_cpus(self.ray)

    def run(
        self, task: Callable, items: Sequence, shared: dict[str, Any] | None = None, retries: int = 0
    ) -> Iterator[tuple[Any, Any]]:
        """`task(item, **shared)` for each item; yields (item, its result, or the exception it
        raised), in completion order on Ray (at most 2 x workers tasks in flight, each on one CPU
        and run again up to `retries` times when its worker dies; the `shared` values are put in
        Ray's object store once), in item order in this process."""
        shared = shared or {}
        if self.ray is None:
            for item in items:
                try:
                    outcome = task(item, **shared)
                except Exception as error:  # this item's failure, as on Ray; the others go on
                    outcome = error
                yield item, outcome
            return
        remote = self.ray.remote(num_cpus=1, max_retries=retries)(task)
        refs = {name: self.ray.put(value) for name, value in shared.items()}
        yield from stream_results(
            self.ray, lambda item: remote.remote(item, **refs), items, max_in_flight=2 * self.workers
        )


@contextlib.contextmanager
def fan_out(use_ray: bool, address: str | None = None, workers: int | None = None) -> Iterator[FanOut]:
    """A FanOut on Ray (a `ray_session(address, workers)` held while it is open) when `use_ray`,
    else one that runs the items in this process."""
    if not use_ray:
        yield FanOut()
        return
    with ray_session(address, workers) as ray:
        yield FanOut(ray)
