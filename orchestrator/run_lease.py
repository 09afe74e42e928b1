"""One writer per run directory: the lease a command holds on a directory while it writes it.

A command that writes a run directory (`evodemo run`, `train`, `benchmark`, `tune`, `report`)
holds a lease on it, `DIR/.lease.json`, naming its holder: host, PID (with the process's start
time, so that a reused PID is not taken for the holder), command and start time. A second
writer is refused in one line that names the holder; readers (`compare`, store queries) take
no lease. The lease belongs to the driver process, which is alive for as long as the command
writes; Ray workers never take it.

- On a local (or shared) disk the lease file is read and written under an exclusive lock of the
  file itself (`orchestrator.store.files.locked_file`), so two commands that start together
  cannot both take it.
- On object storage (S3 has no conditional put through pyarrow) the holder writes the lease
  object, waits `SETTLE_S` and reads it back: of writers racing for one lease the last one wins
  and the others back off, as long as none takes longer than `SETTLE_S` between reading the
  lease and writing its own.

A lease whose holder is gone is taken over with a message on stderr: on the holder's own host
when its process is no longer running, from another host when it was not renewed for
`EXPIRE_S` (the holder renews it every `RENEW_S`, so clocks must agree within their difference).
Leases are re-entrant within one process: the stages of `evodemo run` do not refuse their own
command.
"""

from __future__ import annotations

import contextlib
import json
import os
import socket
import sys
import threading
import time
import uuid
from dataclasses import asdict, dataclass
from pathlib import Path

from orchestrator.errors import UserError
from orchestrator.run_dir import RunDir
from orchestrator.run_storage import RemoteDir

LEASE_FILE = ".lease.json"
RENEW_S = 20.0
"""How often the holder renews its lease (seconds)."""
EXPIRE_S = 60.0
"""How long a lease lasts unrenewed (seconds): after that another host may take it over."""
SETTLE_S = 1.0
"""Object storage: how long a writer waits before reading its lease back (seconds)."""
FORMAT = "evodemo-lease"


@dataclass(frozen=True)
class Holder:
    """Who holds a lease: a process (host, PID, its start time and boot) running `command`."""

    token: str
    command: str
    host: str
    pid: int
    pid_started: str | None
    boot: str | None
    started: float
    expires: float

    @classmethod
    def this_process(cls, command: str) -> Holder:
        now = time.time()
        return cls(
            uuid.uuid4().hex,
            command,
            socket.gethostname(),
            os.getpid(),
            _process_start(os.getpid()),
            _boot_id(),
            now,
            now + EXPIRE_S,
        )

    @classmethod
    def parse(cls, data: bytes) -> Holder | None:
        """The holder a lease's bytes name; None when they are not a whole lease (a writer that
        died while writing it)."""
        try:
            record = json.loads(data.decode())
            if record.pop("format") != FORMAT:
                return None
            return cls(**record)
        except (ValueError, TypeError, KeyError, AttributeError):
            return None

    def renewed(self) -> Holder:
        return Holder(**{**asdict(self), "expires": time.time() + EXPIRE_S})

    def encode(self) -> bytes:
        return json.dumps({"format": FORMAT, **asdict(self)}, indent=1).encode()

    def described(self) -> str:
        return f"`{self.command}` (PID {self.pid} on host {self.host}, since {_utc(self.started)})"

    def gone(self) -> str | None:
        """Why this holder no longer writes (a reason for taking over its lease), or None while
        it may still be writing."""
        if self.host == socket.gethostname():
            running = _running(self.pid, self.pid_started, self.boot)
            return None if running else f"{self.described()} is no longer running"
        if time.time() > self.expires:
            return f"{self.described()} has not renewed it since {_utc(self.expires - EXPIRE_S)}"
        return None


def _utc(seconds: float) -> str:
    return time.strftime("%Y-%m-%d %H:%M:%S UTC", time.gmtime(seconds))


def _boot_id() -> str | None:
    try:
        return Path("/proc/sys/kernel/random/boot_id").read_text().strip()
    except OSError:
        return None


def _process_stat(pid: int) -> list[str] | None:
    """The fields of /proc/PID/stat after the command name (state first), or None."""
    try:
        text = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    return text.rsplit(")", 1)[-1].split()


def _process_start(pid: int) -> str | None:
    """When process `pid` started (clock ticks since boot), to tell it from a later process
    given the same PID; None where /proc does not say."""
    fields = _process_stat(pid)
    return fields[19] if fields is not None and len(fields) > 19 else None


def _running(pid: int, pid_started: str | None, boot: str | None) -> bool:
    """Whether the process `pid` that started at `pid_started` (in boot `boot`) runs on this host."""
    if boot is not None and _boot_id() is not None and boot != _boot_id():
        return False
    fields = _process_stat(pid)
    if fields is not None:
        if fields[0] in ("Z", "X"):  # killed, not yet reaped by its parent
            return False
        return pid_started is None or len(fields) <= 19 or fields[19] == pid_started
    if Path("/proc").is_dir():
        return False
    try:  # no /proc (macOS): whether some process has this PID
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _judge(shown: str, lease_shown: str, current: Holder | None, unreadable: bool, ours: Holder) -> None:
    """Refuse when `current` (the holder of the lease of `shown`) may still be writing there;
    say so on stderr when its lease is taken over."""
    if current is not None and current.token == ours.token:
        return
    if current is None:
        if unreadable:
            print(f"taking over the lease of {shown}: its lease file is incomplete", file=sys.stderr)
        return
    reason = current.gone()
    if reason is None:
        lapse = "" if current.host == socket.gethostname() else f"; its lease lapses at {_utc(current.expires)}"
        raise UserError(
            f"run directory {shown} is being written by {current.described()}; wait for it to finish or stop it "
            f"(if it is no longer running, remove {lease_shown}{lapse})"
        )
    print(f"taking over the lease of {shown}: {reason}", file=sys.stderr)


class _Place:
    """The lease file of one run directory, read and replaced through the directory's storage
    (RunDir.updating: under a lock of the file on a disk, written whole and read back after
    SETTLE_S on object storage)."""

    def __init__(self, directory: RunDir) -> None:
        self.directory = directory
        self.shown = directory.shown  # credentials masked
        self.key = directory.identity
        self.lease_shown = str(directory.located(LEASE_FILE))
        self.made: tuple[Path, ...] = ()
        """What taking the lease made of the directory (on a disk: it and its missing parents)."""

    def take(self, holder: Holder) -> None:
        self.made = self.directory.make()
        try:
            with self.directory.updating(LEASE_FILE) as lease_file:
                current = _holder_in(lease_file.data)
                _judge(self.shown, self.lease_shown, current, lease_file.data is not None and current is None, holder)
                lease_file.write(holder.encode())
            back = _holder_in(lease_file.settled(SETTLE_S))
            if back is None or back.token != holder.token:
                # Another writer wrote after us: it holds the lease (or it is gone already).
                if back is not None and back.gone() is None:
                    _judge(self.shown, self.lease_shown, back, False, holder)
                raise UserError(
                    f"{self.shown}: another command took the lease at the same time; run this one again "
                    "once it has finished"
                )
        except UserError:
            self.directory.remove_if_empty(self.made)
            raise

    def renew(self, holder: Holder) -> Holder | None:
        with self.directory.updating(LEASE_FILE) as lease_file:
            current = _holder_in(lease_file.data)
            if current is None or current.token != holder.token:
                return None
            renewed = holder.renewed()
            lease_file.write(renewed.encode())
            return renewed

    def release(self, holder: Holder) -> None:
        with self.directory.updating(LEASE_FILE) as lease_file:
            current = _holder_in(lease_file.data)
            if current is not None and current.token == holder.token:
                lease_file.delete()
        self.directory.remove_if_empty(self.made)


def _holder_in(data: bytes | None) -> Holder | None:
    return Holder.parse(data) if data is not None else None


class _Lease:
    """A lease this process took, renewed by a daemon thread until it is released."""

    def __init__(self, place: _Place, holder: Holder) -> None:
        self.place, self.holder, self.depth = place, holder, 1
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._keep, name=f"lease {place.shown}", daemon=True)
        self._thread.start()

    def _keep(self) -> None:
        while not self._stop.wait(RENEW_S):
            try:
                renewed = self.place.renew(self.holder)
            except Exception as error:  # a failed renewal is tried again; the lease lasts EXPIRE_S
                print(f"warning: could not renew the lease of {self.place.shown}: {error}", file=sys.stderr)
                continue
            if renewed is None:
                print(
                    f"warning: another command took over the lease of {self.place.shown}; this command and it "
                    "may now overwrite each other's files there: stop one of them",
                    file=sys.stderr,
                )
                return
            self.holder = renewed

    def release(self) -> None:
        self._stop.set()
        self._thread.join()
        self.place.release(self.holder)


_held: dict[str, _Lease] = {}
_held_guard = threading.Lock()


@contextlib.contextmanager
def hold_lease(*locations: str | os.PathLike | RunDir | RemoteDir, command: str):
    """Hold the lease of each directory in `locations` (RunDirs, local paths, URIs or RemoteDirs) while
    the block runs, for `command` (as a person would name it: 'evodemo train'); directories
    are made as needed. UserError, before anything is written there, when another process
    holds one of them; a lease whose holder is gone is taken over with a message on stderr.
    A lease this process holds already is held again (released when the outermost block ends).
    Each lease is released at the end of its block, whatever ends it."""
    with contextlib.ExitStack() as stack:
        for location in locations:
            stack.enter_context(_hold(_Place(RunDir.at(location, "run directory")), command))
        yield


@contextlib.contextmanager
def _hold(place: _Place, command: str):
    with _held_guard:
        lease = _held.get(place.key)
        if lease is not None:
            lease.depth += 1
        else:
            holder = Holder.this_process(command)
            place.take(holder)
            lease = _held[place.key] = _Lease(place, holder)
    try:
        yield
    finally:
        with _held_guard:
            lease.depth -= 1
            if lease.depth == 0:
                del _held[place.key]
                lease.release()
