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
from urllib.parse import urlsplit

from orchestrator.errors import UserError
from orchestrator.run_storage import RemoteDir
from orchestrator.store.files import locked_file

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


class _LocalPlace:
    """A lease file on a local (or shared) disk, read and written under its own lock."""

    def __init__(self, directory: Path) -> None:
        self.directory = directory
        self.path = directory / LEASE_FILE
        self.shown = str(directory)
        self.key = f"file:{directory}"
        self.lease_shown = str(self.path)
        self.made: list[Path] = []
        """The directories taking the lease made (it and its missing parents), deepest first."""

    @contextlib.contextmanager
    def _locked(self):
        """The lease file under its lock: (handle, its holder or None, whether it is not empty)."""
        with locked_file(str(self.path)) as handle:
            handle.seek(0)
            data = handle.read()
            yield handle, (Holder.parse(data.encode()) if data else None), bool(data)

    @staticmethod
    def _write(handle, holder: Holder) -> None:
        handle.truncate(0)
        handle.write(holder.encode().decode())
        handle.flush()
        os.fsync(handle.fileno())

    def take(self, holder: Holder) -> None:
        self.made = [d for d in (self.directory, *self.directory.parents) if not d.exists()]
        self.directory.mkdir(parents=True, exist_ok=True)
        try:
            with self._locked() as (handle, current, nonempty):
                _judge(self.shown, self.lease_shown, current, nonempty and current is None, holder)
                self._write(handle, holder)
        except UserError:
            self._remove_if_made_empty()
            raise

    def renew(self, holder: Holder) -> Holder | None:
        with self._locked() as (handle, current, _):
            if current is None or current.token != holder.token:
                return None
            renewed = holder.renewed()
            self._write(handle, renewed)
            return renewed

    def release(self, holder: Holder) -> None:
        with self._locked() as (_, current, nonempty):
            # An empty lease file is nobody's: a writer fills it before it lets go of the lock.
            if not nonempty or (current is not None and current.token == holder.token):
                self.path.unlink()
        self._remove_if_made_empty()

    def _remove_if_made_empty(self) -> None:
        """Leave no empty directory that only the lease made (a parent only once it is empty too)."""
        for directory in self.made:
            try:
                directory.rmdir()
            except OSError:  # not empty: the command wrote there, or another did
                break


class _RemotePlace:
    """A lease object on object storage, written whole and read back."""

    def __init__(self, remote: RemoteDir) -> None:
        self.remote = remote
        self.shown = str(remote)  # credentials masked
        self.key = f"{self.shown}|{remote.path}"
        self.lease_shown = str(remote.child(LEASE_FILE))

    def _read(self) -> tuple[Holder | None, bool]:
        """The holder the lease object names (None when there is none or it is not whole), and
        whether there is an object that is not a whole lease."""
        data = self.remote.read_bytes(LEASE_FILE)
        current = Holder.parse(data) if data is not None else None
        return current, data is not None and current is None

    def take(self, holder: Holder) -> None:
        current, unreadable = self._read()
        _judge(self.shown, self.lease_shown, current, unreadable, holder)
        self.remote.write_bytes(LEASE_FILE, holder.encode())
        time.sleep(SETTLE_S)
        back, _ = self._read()
        if back is None or back.token != holder.token:
            # Another writer wrote after us: it holds the lease (or it is gone already).
            if back is not None and back.gone() is None:
                _judge(self.shown, self.lease_shown, back, False, holder)
            raise UserError(
                f"{self.shown}: another command took the lease at the same time; run this one again "
                "once it has finished"
            )

    def renew(self, holder: Holder) -> Holder | None:
        current, _ = self._read()
        if current is None or current.token != holder.token:
            return None
        renewed = holder.renewed()
        self.remote.write_bytes(LEASE_FILE, renewed.encode())
        return renewed

    def release(self, holder: Holder) -> None:
        current, _ = self._read()
        if current is not None and current.token == holder.token:
            self.remote.delete(LEASE_FILE)


def _place_of(location: str | os.PathLike | RemoteDir) -> _LocalPlace | _RemotePlace:
    if isinstance(location, RemoteDir):
        return _RemotePlace(location)
    remote = RemoteDir.parse(location)
    if remote is not None:
        return _RemotePlace(remote)
    text = str(location)
    return _LocalPlace(Path(urlsplit(text).path if "://" in text else text).expanduser().resolve())


class _Lease:
    """A lease this process took, renewed by a daemon thread until it is released."""

    def __init__(self, place: _LocalPlace | _RemotePlace, holder: Holder) -> None:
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
def hold_lease(*locations: str | os.PathLike | RemoteDir, command: str):
    """Hold the lease of each directory in `locations` (local paths, URIs or RemoteDirs) while
    the block runs, for `command` (as a person would name it: 'evodemo train'); directories
    are made as needed. UserError, before anything is written there, when another process
    holds one of them; a lease whose holder is gone is taken over with a message on stderr.
    A lease this process holds already is held again (released when the outermost block ends).
    Each lease is released at the end of its block, whatever ends it."""
    with contextlib.ExitStack() as stack:
        for location in locations:
            stack.enter_context(_hold(_place_of(location), command))
        yield


@contextlib.contextmanager
def _hold(place: _LocalPlace | _RemotePlace, command: str):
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
