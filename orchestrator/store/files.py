"""Where a store lives and how its files are published: whole or not at all.

A location is a local path or a URI any pyarrow filesystem opens (`s3://bucket/demos?region=...`).
Sub-paths shown to people are built from the parsed location, so that a URI keeps its query
string after the path and can be pasted back into a command.

A URI may carry credentials (`s3://KEY:SECRET@bucket/demos?...`, or query parameters such as
`secret_key=`). They are used to open the filesystem and never leave it: everything printed or
written shows the location as `printable` makes it (credentials as ***), and what identifies a
store (`store_identity`) holds none, so that two locations differing only in credentials are
one store.

Publishing a file: on filesystems with a rename (local disks, HDFS) a file is written under a
temporary name starting with '.', which readers skip, and renamed when complete. Object stores
(S3, GCS, Azure) have no rename (a move is a copy and a delete), but an object only appears when
its upload completes, so the complete bytes are uploaded under the final key in one write: a
writer that dies mid-upload leaves an unfinished multipart upload that no listing shows.
"""

from __future__ import annotations

import contextlib
import ctypes
import errno
import os
import re
import shlex
import sys
import uuid
from dataclasses import dataclass
from pathlib import Path
from urllib.parse import unquote_plus, urlsplit, urlunsplit

import numpy as np
import pyarrow as pa
import pyarrow.fs as pafs
import pyarrow.parquet as pq

from orchestrator.errors import UserError

# Filesystems whose objects appear only when their upload completes (pyarrow type names).
OBJECT_STORES = frozenset({"s3", "gcs", "abfs"})
TEMPORARY_PREFIX = ".tmp-"
MASK = "***"
# A query parameter carries a credential when its name (lower case, letters and digits only)
# contains one of these words or is one of the short names.
_SECRET_WORDS = ("secret", "password", "token", "credential", "signature", "accesskey", "accountkey", "apikey")
_SECRET_NAMES = frozenset({"sig", "key", "pwd", "passwd", "auth", "sas"})
# A URI in a message ends at a space or quote; punctuation after it belongs to the message.
_URI_IN_TEXT = re.compile(r"[A-Za-z][A-Za-z0-9+.-]*://[^\s'\"<>`]*[^\s'\"<>`.,;:)]")
CREDENTIALS_HINT = (
    "credentials in a location are shown as ***: give them through the environment "
    "(AWS_ACCESS_KEY_ID, AWS_SECRET_ACCESS_KEY) or a profile instead"
)


class StoreError(UserError):
    """A store that cannot be opened or read: names the path or file and what is wrong."""


def first_line(error: BaseException) -> str:
    return redact((str(error).splitlines() or [type(error).__name__])[0])


def _secret_parameter(name: str) -> bool:
    plain = "".join(c for c in unquote_plus(name).lower() if c.isalnum())
    return plain in _SECRET_NAMES or any(word in plain for word in _SECRET_WORDS)


def _credential_parts(text: str) -> tuple[str, bool, str, list[str]] | None:
    """(scheme, whether it has user-info, authority and path without user-info, query
    parameters) of a URI; None for a local path."""
    if "://" not in text:
        return None
    scheme, rest = text.split("://", 1)
    head, has_query, query = rest.partition("?")
    authority = re.split(r"[/#]", head, maxsplit=1)[0]
    if "@" in authority:
        cut = authority.rindex("@")
    elif "@" in head and ":" in authority and not authority.rpartition(":")[2].isdigit():
        # A secret with an unescaped '/' (AWS secrets may hold one) ends the authority early,
        # as 'KEY:SECRET-START' (no port): the '@' further on still ends the user-info.
        cut = head.rindex("@")
    else:
        cut = -1
    return scheme, cut >= 0, head[cut + 1 :], query.split("&") if has_query else []


def opening_text(location) -> str:
    """The text that opens `location`: a Location's or RemoteDir's own `text` (their str() masks
    credentials), else str(location)."""
    text = getattr(location, "text", None)
    return text if isinstance(text, str) else str(location)


def printable(location) -> str:
    """`location` (a path or URI, a Location or a RemoteDir) as it may be printed or written
    anywhere: a URI's user-info (`KEY:SECRET@`) becomes `***@` and the value of each query
    parameter naming a credential (access_key, secret_key, session_token, password, token,
    signature, sig, ...) becomes ***. Local paths and URIs without credentials come back
    unchanged, character for character; a masked URI no longer opens (the credentials must then
    come from the environment or a profile)."""
    text = opening_text(location)
    parts = _credential_parts(text)
    if parts is None:
        return text
    scheme, has_userinfo, head, parameters = parts
    masked = [
        f"{name}={MASK}" if has_value and _secret_parameter(name) else name + has_value + value
        for name, has_value, value in (p.partition("=") for p in parameters)
    ]
    if not has_userinfo and masked == parameters:
        return text
    query = "?" + "&".join(masked) if parameters else ""
    return f"{scheme}://{MASK + '@' if has_userinfo else ''}{head}{query}"


def store_identity(location) -> str:
    """What names the store or directory at `location` whatever credentials reach it: the URI
    without user-info and without credential query parameters (two locations that differ only
    in credentials have one identity); local paths and URIs without credentials unchanged."""
    text = opening_text(location)
    parts = _credential_parts(text)
    if parts is None:
        return text
    scheme, has_userinfo, head, parameters = parts
    kept = [p for p in parameters if not ("=" in p and _secret_parameter(p.partition("=")[0]))]
    if not has_userinfo and kept == parameters:
        return text
    return f"{scheme}://{head}" + ("?" + "&".join(kept) if kept else "")


def has_credentials(location) -> bool:
    """Whether `location` carries credentials (printable masks something in it)."""
    return printable(location) != opening_text(location)


def redact(message: object) -> str:
    """`str(message)` with every URI in it in its printable form (for errors of libraries, which
    may quote the location they were given)."""
    return _URI_IN_TEXT.sub(lambda match: printable(match.group()), str(message))


@contextlib.contextmanager
def locked_file(path: str):
    """The local file at `path` (made if missing), open for reading and appending, held under an
    exclusive lock among the processes that lock it this way (on this machine, and on a shared
    filesystem whose locks work); the kernel drops the lock when its holder dies. A file removed
    by its holder while another process waited for it is locked again under its new inode."""
    import fcntl

    while True:
        # O_NOFOLLOW: a link in the file's place is refused (ELOOP), never locked and written through.
        descriptor = os.open(path, os.O_RDWR | os.O_CREAT | os.O_APPEND | os.O_NOFOLLOW, 0o666)
        with open(descriptor, "a+") as handle:  # closing it drops the lock
            fcntl.flock(handle, fcntl.LOCK_EX)
            try:
                current = os.fstat(handle.fileno()).st_ino == os.stat(path).st_ino
            except FileNotFoundError:
                current = False
            if current:
                yield handle
                return


def exchange_directories(first: str, second: str) -> bool:
    """Swap two local directories in one step (Linux renameat2 RENAME_EXCHANGE), so that a reader
    of either path sees the old or the new directory, never a mix; False where the operating system
    or the filesystem cannot do it (nothing changed then)."""
    if not sys.platform.startswith("linux"):
        return False
    libc = ctypes.CDLL(None, use_errno=True)
    renameat2 = getattr(libc, "renameat2", None)
    if renameat2 is None:
        return False
    renameat2.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_uint]
    at_cwd, rename_exchange = -100, 2
    if renameat2(at_cwd, os.fsencode(first), at_cwd, os.fsencode(second), rename_exchange) == 0:
        return True
    code = ctypes.get_errno()
    if code in (errno.EINVAL, errno.ENOSYS, errno.EOPNOTSUPP, errno.ENOTSUP, errno.EXDEV):
        return False
    raise OSError(code, os.strerror(code), first)


@dataclass(frozen=True)
class Location:
    """A store location as the user wrote it (`text`, credentials included: only for opening
    it), the filesystem it names and the path inside it; `printable` and `str()` are what may
    be shown."""

    text: str
    fs: pafs.FileSystem
    path: str

    @classmethod
    def parse(cls, location: str | os.PathLike) -> Location:
        """The location of a local path or a filesystem URI; StoreError if pyarrow cannot open it."""
        text = opening_text(location)
        if "://" not in text:
            return cls(text, pafs.LocalFileSystem(), str(Path(text).expanduser().resolve()))
        try:
            fs, path = pafs.FileSystem.from_uri(text)
        except (pa.ArrowInvalid, pa.ArrowNotImplementedError, OSError) as error:
            raise StoreError(f"store {printable(text)!r}: cannot open this location: {redact(str(error))}") from None
        return cls(text, fs, path.rstrip("/"))

    @property
    def printable(self) -> str:
        """The location as it may be printed or written (credentials masked, see `printable`)."""
        return printable(self.text)

    @property
    def is_uri(self) -> bool:
        return "://" in self.text

    @property
    def local(self) -> bool:
        """On this machine's filesystem (where a file lock works)."""
        return isinstance(self.fs, pafs.LocalFileSystem)

    @property
    def object_store(self) -> bool:
        """On an object store: no rename, objects appear whole when their upload completes."""
        return self.fs.type_name in OBJECT_STORES

    def child(self, *names: str) -> Location:
        """The location of a sub-path, written the way the user wrote this one."""
        path = "/".join([self.path, *names])
        if not self.is_uri:
            return Location(os.path.join(self.text, *names), self.fs, path)
        parts = urlsplit(self.text)
        return Location(urlunsplit(parts._replace(path="/".join([parts.path.rstrip("/"), *names]))), self.fs, path)

    def shown(self, path: str) -> str:
        """A path inside this location's filesystem as a person should see it: local paths as
        they are, paths under a URI as a URI with the same query string (credentials masked)."""
        if not self.is_uri or self.local:
            return path
        if path == self.path:
            return self.printable
        if path.startswith(self.path + "/"):
            return self.child(*path[len(self.path) + 1 :].split("/")).printable
        return path

    def quoted(self) -> str:
        """The location as a shell word, for commands in messages (a URI query holds '&'),
        credentials masked."""
        return shlex.quote(self.printable)

    def command_hint(self) -> str:
        """What a message suggesting a command with this location adds: '' when it pastes as
        it is, else how to give the masked credentials."""
        return f" ({CREDENTIALS_HINT})" if has_credentials(self.text) else ""

    def __str__(self) -> str:
        return self.printable


class ParquetDirectory:
    """Tables as directories of Parquet part files (`<table>/part-<id>.parquet`), each published whole."""

    def __init__(self, location: str | os.PathLike) -> None:
        self.place = Location.parse(location)
        self.location = self.place.printable  # for messages; self.place.text opens it
        self.fs, self.root, self.local = self.place.fs, self.place.path, self.place.local
        try:
            kind = self.fs.get_file_info(self.root).type
        except OSError as error:
            raise StoreError(f"store {self.location!r}: cannot reach it: {first_line(error)}") from None
        if kind == pafs.FileType.File:
            raise StoreError(f"store {self.location!r} is a file; a store is a directory, give another path")

    def _write_atomic(self, path: str, payload: bytes) -> None:
        """Publish `payload` at `path`: readers see all of it or nothing."""
        directory, name = path.rsplit("/", 1)
        if self.place.object_store:
            self._upload_whole(path, payload)
            return
        self.fs.create_dir(directory, recursive=True)
        temporary = f"{directory}/{TEMPORARY_PREFIX}{uuid.uuid4().hex}-{name}"
        with self.fs.open_output_stream(temporary) as stream:
            stream.write(payload)
        self._rename(temporary, path)

    def write_table_atomic(self, table: pa.Table, path: str, row_group_size: int | None = None) -> None:
        """Publish `table` as a zstd Parquet file at `path`: readers see all of it or nothing."""
        if self.place.object_store:
            # Serialised first: closing a stream completes its upload, so an error in the middle
            # of pq.write_table on an open stream would still publish a partial file.
            sink = pa.BufferOutputStream()
            pq.write_table(table, sink, compression="zstd", row_group_size=row_group_size)
            self._upload_whole(path, sink.getvalue())
            return
        directory, name = path.rsplit("/", 1)
        self.fs.create_dir(directory, recursive=True)
        temporary = f"{directory}/{TEMPORARY_PREFIX}{uuid.uuid4().hex}-{name}"
        pq.write_table(table, temporary, filesystem=self.fs, compression="zstd", row_group_size=row_group_size)
        self._rename(temporary, path)

    def _upload_whole(self, path: str, payload) -> None:
        # One write hands the stream every byte; the object appears when close() completes
        # the upload (a failed part makes close() raise, and nothing appears).
        stream = self.fs.open_output_stream(path)
        stream.write(payload)
        stream.close()

    def _rename(self, source: str, target: str) -> None:
        """Publish a complete file (atomic on local and POSIX filesystems)."""
        self.fs.move(source, target)

    def _listing(self, table: str) -> dict[str, pafs.FileInfo]:
        """{part id: file info} of the visible part files of a table."""
        selector = pafs.FileSelector(f"{self.root}/{table}", allow_not_found=True)
        files = {}
        for info in self.fs.get_file_info(selector):
            name = info.base_name
            if info.type == pafs.FileType.File and name.startswith("part-") and name.endswith(".parquet"):
                files[name[len("part-") : -len(".parquet")]] = info
        return files

    def part_files(self, table: str) -> dict[str, str]:
        """{part id: file path} of the visible files of a table."""
        return {part: info.path for part, info in self._listing(table).items()}

    @staticmethod
    def new_part_id() -> str:
        return f"{np.datetime64('now', 's').astype(int):010d}-{uuid.uuid4().hex[:12]}"
