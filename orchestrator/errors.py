"""Errors meant for the person at the keyboard: one line, what was wrong, where, what to do."""

from __future__ import annotations

import errno
import re
from pathlib import Path

from envs.settings import EvodemoError


class UserError(EvodemoError):
    """Bad input from the user (arguments, config, store); the CLI prints it as one line."""


# What the machine or the storage refused, by errno: (what could not be done, the cause, what to do).
_REFUSED_BY_ERRNO = {
    errno.ENOSPC: ("write", "no space left on the device", "free some space or choose another location"),
    errno.EDQUOT: ("write", "the disk quota is exceeded", "free some space or choose another location"),
    errno.EFBIG: (
        "write",
        "a file grew past the file-size limit of this process or volume",
        "raise the limit (ulimit -f) or choose another location",
    ),
    errno.EROFS: ("write", "the file system is read-only", "choose a writable location"),
    errno.EACCES: ("access", "permission denied", "fix its permissions, or choose a location you may use"),
    errno.EPERM: ("access", "operation not permitted", "fix its permissions, or choose a location you may use"),
}
# An object store that refuses a request says so in the message of pyarrow's OSError (no errno).
_REFUSED_BY_OBJECT_STORE = re.compile(
    r"ACCESS_DENIED|AccessDenied|Access Denied|PERMISSION_DENIED|AuthorizationFailure|Forbidden"
    r"|HTTP status 403|QuotaExceeded|InsufficientStorage"
)


def environment_refusal(error: BaseException) -> tuple[str, str, str] | None:
    """(what could not be done: 'write' or 'access', the cause, what to do) when `error` is the
    machine or the storage refusing (a full disk, a file-size limit, a quota, permissions, a
    read-only file system, a bucket refusing a request); None for anything else."""
    if not isinstance(error, OSError):
        return None
    if error.errno in _REFUSED_BY_ERRNO:
        return _REFUSED_BY_ERRNO[error.errno]
    found = _REFUSED_BY_OBJECT_STORE.search(str(error))
    if error.errno is None and found:
        return (
            "write",
            f"the object store refused the request ({found.group()})",
            "check that the credentials may write there",
        )
    return None


def output_directory(path: str | Path, option: str = "--out") -> Path:
    """`path` resolved, for a local --out directory; UserError if it names an existing file,
    or a URI: a location a command cannot write to as given is refused, never reinterpreted as a
    local folder (the commands that write run directories accept URIs through
    orchestrator.run_storage.run_location instead)."""
    if "://" in str(path):
        raise UserError(
            f"{option} {str(path)!r}: this command writes to a local directory; give a path (run directories "
            "of evodemo run, train, benchmark, report and tune may be on object storage)"
        )
    directory = Path(path).resolve()
    if directory.exists() and not directory.is_dir():
        raise UserError(f"{option} {str(directory)!r} is a file; give a directory")
    return directory
