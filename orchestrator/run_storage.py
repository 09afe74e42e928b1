"""Where a run directory's bytes live: on this node's disk, or on object storage worked on
through a node-local cache. `orchestrator.run_dir.RunDir` is the one type the rest of the
code sees; the two backends here give it the same operations.

A run directory given as a URI (`--out s3://bucket/study?endpoint_override=...`) is the truth;
each node works on a copy of the part it needs under its cache (`$EVODEMO_CACHE_DIR`, default
`~/.cache/evodemo`), pulled before the work and pushed after it, so that a cluster needs no
shared filesystem, only the bucket:

- a training run pulls its own run directory (and the BC run it starts from), publishes each
  checkpoint to `RUN/checkpoints/step-<N>/` (its `checkpoint.json` last, so a checkpoint
  counts only when complete), and at the end pushes its artifacts with `metrics.json` last,
  then deletes its checkpoints: a run on the bucket is finished exactly when its metrics.json
  is there. A run lost with its node resumes on another node from the last complete checkpoint.
- the benchmark pulls the models (never their checkpoints) to fingerprint them; each task
  pulls the run it plays, skipping files its node already holds unchanged;
- the demonstration store and the results store are opened at their URIs directly (they are
  written whole-file by design, see orchestrator/store/files.py);
- the report pulls the models, reads both stores, and pushes report.md, report.html,
  summary.json and figures/.

Every object is written whole (one upload; it appears when complete) and every cached file is
written under a temporary name and renamed, so two tasks of one node pulling the same run at
once both see whole files. A local directory is its own working copy: pulling and pushing it
do nothing.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import shutil
import time
import uuid
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from urllib.parse import urlsplit, urlunsplit

import pyarrow.fs as pafs

from orchestrator.errors import UserError
from orchestrator.store.files import (
    Location,
    StoreError,
    first_line,
    locked_file,
    opening_text,
    printable,
    store_identity,
)
from workloads.folder_files import check_plain, read_plain, write_whole
from workloads.run_layout import BUCKET_CHECKPOINTS, CHECKPOINT_DIR, CHECKPOINT_MANIFEST, METRICS_FILE

CACHE_ENV = "EVODEMO_CACHE_DIR"
REREAD_MAX_BYTES = 1 << 20
"""Objects up to this size are read until two reads agree (RemoteDir.read_bytes)."""
REREADS = 8


def cache_root() -> Path:
    """This node's cache of remote run directories."""
    return Path(os.environ.get(CACHE_ENV) or Path.home() / ".cache" / "evodemo").expanduser()


@dataclass(frozen=True)
class RemoteDir:
    """A directory on a remote filesystem (object storage), as the user wrote its URI (`text`,
    credentials included: only for opening it); `shown` and `str()` are what may be shown."""

    text: str

    @classmethod
    def parse(cls, location: str | os.PathLike | RemoteDir) -> RemoteDir | None:
        """The remote directory a URI (or a RemoteDir) names; None for a local path (or a
        file:// URI, which is a local path too); UserError when the URI cannot be opened."""
        text = opening_text(location)
        if "://" not in text:
            return None
        try:
            place = Location.parse(text)
        except StoreError as error:
            raise UserError(str(error).replace("store ", "", 1)) from None
        if place.local:
            return None
        return cls(text)

    @cached_property
    def place(self) -> Location:
        return Location.parse(self.text)

    def __getstate__(self) -> dict:  # the filesystem is opened again where it is unpickled
        return {"text": self.text}

    def __setstate__(self, state: dict) -> None:
        object.__setattr__(self, "text", state["text"])

    @property
    def shown(self) -> str:
        """The URI as it may be printed or written (credentials masked)."""
        return printable(self.text)

    @property
    def fs(self) -> pafs.FileSystem:
        return self.place.fs

    @property
    def path(self) -> str:
        return self.place.path

    def child(self, *names: str) -> RemoteDir:
        return RemoteDir(self.place.child(*names).text)

    @property
    def name(self) -> str:
        return self.path.rstrip("/").rsplit("/", 1)[-1]

    def parent(self) -> RemoteDir:
        parts = urlsplit(self.text)
        return RemoteDir(urlunsplit(parts._replace(path=parts.path.rstrip("/").rsplit("/", 1)[0])))

    @property
    def local(self) -> Path:
        """Where this node keeps its copy: CACHE/remote/<digest of the filesystem>/<path>; the
        digest is of the store's identity, so the same whatever credentials reach it."""
        parts = urlsplit(store_identity(self.text))
        filesystem = f"{parts.scheme}://{parts.netloc}?{parts.query}"
        digest = hashlib.sha256(filesystem.encode()).hexdigest()[:12]
        return cache_root() / "remote" / digest / self.path.lstrip("/")

    def __str__(self) -> str:
        return self.shown

    # Reading and writing single objects.

    def _key(self, relative: str) -> str:
        return f"{self.path}/{relative}" if relative else self.path

    def exists(self, relative: str = "") -> bool:
        try:
            return self.fs.get_file_info(self._key(relative)).type != pafs.FileType.NotFound
        except OSError as error:
            raise UserError(f"{self.shown}: cannot reach it: {first_line(error)}") from None

    def is_file(self, relative: str) -> bool:
        return self.fs.get_file_info(self._key(relative)).type == pafs.FileType.File

    def read_bytes(self, relative: str) -> bytes | None:
        """The object's bytes as one upload wrote them, or None when there is none.

        Arrow asks for an object's size and then for its bytes, so a read beside a replacement
        of the object can return the new bytes cut to the old size, or the old ones padded with
        zeros. A small object (a lease, a record: what is replaced in place) is read again until
        two reads agree; a large one is written once and read once."""
        data = self._read_once(relative)
        for attempt in range(REREADS):
            if data is None or len(data) > REREAD_MAX_BYTES:
                return data
            time.sleep(0.01 * attempt)  # apart from a writer replacing it often
            again = self._read_once(relative)
            if again == data:
                return data
            data = again
        raise UserError(f"{self.shown}: {relative} changed on every one of {REREADS + 1} reads; try again")

    def _read_once(self, relative: str) -> bytes | None:
        try:
            with self.fs.open_input_stream(self._key(relative)) as stream:
                return stream.read()
        except FileNotFoundError:
            return None

    def read_text(self, relative: str) -> str | None:
        data = self.read_bytes(relative)
        return None if data is None else data.decode()

    def write_bytes(self, relative: str, data: bytes) -> None:
        """Upload `data` whole: the object appears when the upload completes, or not at all."""
        stream = self.fs.open_output_stream(self._key(relative))
        stream.write(data)
        stream.close()

    def write_text(self, relative: str, text: str) -> None:
        self.write_bytes(relative, text.encode())

    def files(self, relative: str = "") -> dict[str, pafs.FileInfo]:
        """{path relative to `relative`: info} of every object below it."""
        root = self._key(relative)
        try:
            infos = self.fs.get_file_info(pafs.FileSelector(root, recursive=True, allow_not_found=True))
        except OSError as error:
            raise UserError(f"{self.shown}: cannot list it: {first_line(error)}") from None
        return {info.path[len(root) + 1 :]: info for info in infos if info.type == pafs.FileType.File}

    def delete(self, relative: str) -> None:
        """Remove an object or everything below a prefix (nothing there is no error)."""
        key = self._key(relative)
        kind = self.fs.get_file_info(key).type
        if kind == pafs.FileType.File:
            self.fs.delete_file(key)
        elif kind == pafs.FileType.Directory:
            self.fs.delete_dir(key)

    @contextlib.contextmanager
    def updating(self, relative: str):
        """One small object, read and replaced (or deleted) by the block: plainly, as object
        storage has no conditional put, so of writers racing for it the last one wins
        (`settled` says which)."""
        yield _ObjectUpdate(self, relative)

    # Mirroring between the bucket and this node's cache.

    def download(self, relative: str, target: Path) -> None:
        """Copy one object to a local file, published by rename (whole or not at all)."""
        data = self.read_bytes(relative)
        if data is None:
            raise FileNotFoundError(self.place.child(*relative.split("/")).printable)
        _write_local(target, data)

    def fetch(self, relative: str) -> Path | None:
        """This node's fresh copy of one object (downloaded now), or None when there is none."""
        if not self.is_file(relative):
            return None
        target = self.local / relative
        self.download(relative, target)
        return target

    def pull(self, skip: tuple[str, ...] = (BUCKET_CHECKPOINTS, CHECKPOINT_DIR), exact: bool = False) -> Path:
        """Bring this node's copy up to date with the bucket and return it: objects missing or
        different (size, or newer than the copy) are downloaded; with `exact`, every object is
        downloaded and local files the bucket does not hold are removed. Paths with a part
        named in `skip` (by default a run's checkpoints, at any depth: a models directory
        holds RUN/checkpoints/ of every run) are left alone."""
        local = self.local
        remote = {name: info for name, info in self.files().items() if not _skipped(name, skip)}
        for name, info in remote.items():
            target = local / name
            if not exact and target.is_file() and target.stat().st_size == info.size and not _newer(info, target):
                continue
            self.download(name, target)
        if exact and local.is_dir():
            for path in sorted(local.rglob("*"), reverse=True):
                relative = path.relative_to(local).as_posix()
                if _skipped(relative, skip):
                    continue
                if path.is_file() and relative not in remote:
                    path.unlink()
                elif path.is_dir() and not any(path.iterdir()):
                    path.rmdir()
        local.mkdir(parents=True, exist_ok=True)
        return local

    def push(self, names: list[str] | None = None, skip: tuple[str, ...] = (), last: tuple[str, ...] = ()) -> None:
        """Upload this node's copy (or only the top-level `names` in it) to the bucket, the
        files of `last` after every other; entries of `skip` are not uploaded."""
        local = self.local
        entries = [local / n for n in names] if names is not None else sorted(local.iterdir())
        files = []
        for entry in entries:
            if entry.name in skip or entry.name.startswith("."):
                continue
            files += sorted(p for p in entry.rglob("*") if p.is_file()) if entry.is_dir() else [entry]
        files.sort(key=lambda p: p.relative_to(local).as_posix() in last)
        for path in files:
            if path.is_file():
                self.write_bytes(path.relative_to(local).as_posix(), path.read_bytes())

    # What a bucket does differently from a local directory (orchestrator.run_dir.RunDir).

    @property
    def is_root(self) -> bool:
        return not self.path.strip("/")

    @property
    def identity(self) -> str:
        """What names the directory whatever credentials reach it."""
        return store_identity(self.text)

    def make(self) -> tuple[Path, ...]:
        """Nothing to make: a prefix is there once an object is below it."""
        return ()

    def remove_if_empty(self, made: tuple[Path, ...]) -> None:
        pass  # a prefix with no object below it is no longer there

    def is_dir(self) -> bool:
        return self.exists()

    def located(self, relative: str) -> str:
        """Where `relative` is, as it may be shown (credentials masked)."""
        return self.child(*relative.split("/")).shown

    def drop_cached(self, relative: str) -> None:
        """Forget this node's copy of `relative`; what the bucket holds stays."""
        shutil.rmtree(self.local / relative, ignore_errors=True)

    def training_run(self) -> RemoteRun:
        return RemoteRun(self)

    def tune_location(self) -> tuple[str, dict]:
        """(path, filesystem keyword) as Ray Tune's Tuner.can_restore and restore take them."""
        return self.path, {"storage_filesystem": self.fs}

    def tune_run_options(self) -> dict:
        """Where a Ray Tune study keeps its state, as RunConfig takes it."""
        from ray import tune

        # Trials run on any node: their files reach the study only through the bucket.
        return {
            "storage_path": self.path,
            "storage_filesystem": self.fs,
            "sync_config": tune.SyncConfig(sync_artifacts=True),
        }


class _ObjectUpdate:
    """One object being updated (RemoteDir.updating); `data` is what it holds as far as this
    update knows (None: no object)."""

    def __init__(self, remote: RemoteDir, relative: str) -> None:
        self.remote, self.relative = remote, relative
        self.data = remote.read_bytes(relative)

    def write(self, data: bytes) -> None:
        self.remote.write_bytes(self.relative, data)
        self.data = data

    def delete(self) -> None:
        self.remote.delete(self.relative)
        self.data = None

    def settled(self, settle_s: float) -> bytes | None:
        """What the object holds `settle_s` seconds after the update: another writer's bytes
        when it wrote after this update."""
        time.sleep(settle_s)
        return self.remote.read_bytes(self.relative)


class _LockedFileUpdate:
    """One local file being updated under its exclusive lock (LocalDir.updating); `data` is
    what it holds as far as this update knows (None: no file, or an empty one)."""

    def __init__(self, path: Path, handle) -> None:
        self.path, self.handle = path, handle
        handle.seek(0)
        # An empty file is nobody's: the lock made it, and a writer fills it before letting go.
        self.data = handle.read().encode() or None

    def write(self, data: bytes) -> None:
        self.handle.truncate(0)
        self.handle.write(data.decode())
        self.handle.flush()
        os.fsync(self.handle.fileno())
        self.data = data

    def delete(self) -> None:
        self.path.unlink()
        self.data = None

    def settled(self, settle_s: float) -> bytes | None:
        """What the file holds after the update: what the update left, as the lock kept every
        other writer out (no wait)."""
        return self.data


def _skipped(relative: str, skip: tuple[str, ...]) -> bool:
    """A path below one named in `skip`, or a learner's temporary checkpoint (.checkpoint.*)."""
    return any(part in skip or part.startswith(f".{CHECKPOINT_DIR}.") for part in relative.split("/"))


def _newer(info: pafs.FileInfo, target: Path) -> bool:
    return info.mtime is not None and info.mtime.timestamp() > target.stat().st_mtime


def _write_local(target: Path, data: bytes) -> None:
    target.parent.mkdir(parents=True, exist_ok=True)
    temporary = target.with_name(f".{target.name}.{uuid.uuid4().hex[:8]}.tmp")
    temporary.write_bytes(data)
    temporary.replace(target)


class RemoteRun:
    """One (learner, run) directory on the bucket, trained in this node's cache.

    `pull()` mirrors the bucket's run directory into the cache exactly (a stale local copy of
    an earlier attempt on this node is dropped) and puts the last complete checkpoint of the
    bucket where the learner looks for it; `checkpoint_published` uploads each new checkpoint;
    `push_finished` uploads the finished run, metrics.json last, and deletes the checkpoints.
    """

    def __init__(self, remote: RemoteDir) -> None:
        self.remote = remote

    def __repr__(self) -> str:
        return f"RemoteRun({self.remote.shown!r})"

    def pull(self) -> Path:
        from workloads.artifacts import publish_directory, remove_published

        local = self.remote.pull(exact=True)
        remove_published(local / CHECKPOINT_DIR)
        step = self.latest_checkpoint()
        if step is not None:
            prefix = f"{BUCKET_CHECKPOINTS}/{step}"
            names = list(self.remote.files(prefix))

            def fill(directory: Path) -> None:
                for name in names:
                    self.remote.download(f"{prefix}/{name}", directory / name)

            publish_directory(local / CHECKPOINT_DIR, fill)
        return local

    def latest_checkpoint(self) -> str | None:
        """The newest complete checkpoint on the bucket (`step-<N>`), or None."""
        complete = [
            name.split("/", 1)[0]
            for name in self.remote.files(BUCKET_CHECKPOINTS)
            if name.split("/", 1)[-1] == CHECKPOINT_MANIFEST
        ]
        return max(complete, key=lambda name: int(name.removeprefix("step-")), default=None)

    def checkpoint_published(self, directory: Path, names: list[str] | None = None) -> None:
        """Upload the checkpoint just published in `directory` (or only its files `names`):
        every file, then checkpoint.json, which makes it count; then remove older ones."""
        manifest = json.loads((directory / CHECKPOINT_MANIFEST).read_text())
        step = f"step-{int(manifest['step']):012d}"
        files = names if names is not None else sorted(p.name for p in directory.iterdir() if p.is_file())
        for name in sorted(files, key=lambda n: n == CHECKPOINT_MANIFEST):
            self.remote.write_bytes(f"{BUCKET_CHECKPOINTS}/{step}/{name}", (directory / name).read_bytes())
        for older in {name.split("/", 1)[0] for name in self.remote.files(BUCKET_CHECKPOINTS)} - {step}:
            self.remote.delete(f"{BUCKET_CHECKPOINTS}/{older}")

    def push_finished(self) -> None:
        """Upload the finished run (metrics.json last), drop what the bucket holds of an earlier
        training that this one no longer has, then its checkpoints."""
        local = self.remote.local
        kept = {p.relative_to(local).as_posix() for p in local.rglob("*") if p.is_file()}
        skip = (CHECKPOINT_DIR, BUCKET_CHECKPOINTS)
        for name in self.remote.files():
            if name.split("/", 1)[0] not in skip and name not in kept and name != METRICS_FILE:
                self.remote.delete(name)
        self.remote.push(skip=skip, last=(METRICS_FILE,))
        self.remote.delete(BUCKET_CHECKPOINTS)


@dataclass(frozen=True)
class LocalDir:
    """A directory on this node's disk: it is its own working copy, so pulling and pushing it
    do nothing. The same operations as RemoteDir, on `path`."""

    path: Path

    @property
    def text(self) -> str:
        return str(self.path)

    @property
    def shown(self) -> str:
        return str(self.path)

    def __str__(self) -> str:
        return self.shown

    @property
    def name(self) -> str:
        return self.path.resolve().name

    def child(self, *names: str) -> LocalDir:
        return LocalDir(self.path.joinpath(*names))

    def parent(self) -> LocalDir:
        return LocalDir(self.path.resolve().parent)

    @property
    def is_root(self) -> bool:
        return self.path == Path(self.path.anchor)

    @property
    def identity(self) -> str:
        """What names the directory: its resolved path."""
        return f"file:{self.path.resolve()}"

    def make(self) -> tuple[Path, ...]:
        """Make the directory (and its missing parents); the directories made, deepest first."""
        made = tuple(d for d in (self.path, *self.path.parents) if not d.exists())
        self.path.mkdir(parents=True, exist_ok=True)
        return made

    def remove_if_empty(self, made: tuple[Path, ...]) -> None:
        """Remove the directories `make` made while they are empty (a parent only once it is
        empty too)."""
        for directory in made:
            try:
                directory.rmdir()
            except OSError:  # not empty: something was written there
                break

    @property
    def local(self) -> Path:
        return self.path

    def exists(self, relative: str = "") -> bool:
        return os.path.lexists(self.path / relative)

    def is_file(self, relative: str) -> bool:
        """Whether `relative` is a file here; ForeignFileError when it or a folder on the way is
        a symbolic link or it is a special file (workloads.folder_files.check_plain)."""
        path = self.path / relative
        check_plain(path, self.path)
        return path.is_file()

    def is_dir(self) -> bool:
        return self.path.is_dir()

    def read_bytes(self, relative: str) -> bytes | None:
        """The file's bytes, None when there is none; never through a link (ForeignFileError)."""
        return read_plain(self.path / relative, self.path)

    def read_text(self, relative: str) -> str | None:
        data = self.read_bytes(relative)
        return None if data is None else data.decode()

    def write_bytes(self, relative: str, data: bytes) -> None:
        """Write the file whole under a temporary name, then rename it."""
        target = self.path / relative
        check_plain(target.parent, self.path)
        target.parent.mkdir(parents=True, exist_ok=True)
        write_whole(target, data, self.path)

    def write_text(self, relative: str, text: str) -> None:
        self.write_bytes(relative, text.encode())

    def files(self, relative: str = "") -> dict[str, Path]:
        """{path relative to `relative`: path} of every file below it."""
        root = self.path / relative
        check_plain(root, self.path)
        found = {}
        for path in sorted(root.rglob("*")):
            check_plain(path)  # a link or a FIFO below is refused, never listed as a file
            if path.is_file():
                found[path.relative_to(root).as_posix()] = path
        return found

    def delete(self, relative: str) -> None:
        target = self.path / relative
        if target.is_dir():
            shutil.rmtree(target)
        elif target.exists():
            target.unlink()

    @contextlib.contextmanager
    def updating(self, relative: str):
        """One small file, read and replaced (or deleted) by the block under an exclusive lock
        of the file (orchestrator.store.files.locked_file), so that no other writer comes
        between; an empty file is no file (one the block leaves empty is removed)."""
        target = self.path / relative
        check_plain(target, self.path)  # a lease that is a link would lock and truncate its target
        with locked_file(str(target)) as handle:
            update = _LockedFileUpdate(target, handle)
            try:
                yield update
            finally:
                if update.data is None and target.is_file() and target.stat().st_size == 0:
                    target.unlink()  # made by the lock and left empty: no file, as on object storage

    def fetch(self, relative: str) -> Path | None:
        path = self.path / relative
        return path if self.is_file(relative) else None

    def pull(self, skip: tuple[str, ...] = (), exact: bool = False) -> Path:
        return self.path

    def push(self, names: list[str] | None = None, skip: tuple[str, ...] = (), last: tuple[str, ...] = ()) -> None:
        pass

    def located(self, relative: str) -> Path:
        return self.path / relative

    def drop_cached(self, relative: str) -> None:
        pass  # nothing is cached: the directory is the truth

    def training_run(self) -> LocalRun:
        return LocalRun(self)

    def tune_location(self) -> tuple[str, dict]:
        return str(self.path), {}

    def tune_run_options(self) -> dict:
        return {"storage_path": str(self.path)}


class LocalRun:
    """One (learner, run) directory on this node's disk, trained in place."""

    def __init__(self, directory: LocalDir) -> None:
        self.directory = directory

    def pull(self) -> Path:
        return self.directory.path

    checkpoint_published = None
    """A local checkpoint needs no upload."""

    def push_finished(self) -> None:
        pass
