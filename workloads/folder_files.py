"""Reading and writing the files of a folder that may come from elsewhere (a results folder, a
run directory on a shared disk): never through a symbolic link, never a special file, and
every write whole under a new temporary name, then renamed.

A folder from another machine is data, not a place to be led from: a link inside it could send
a write over a file elsewhere or a read into a private file, and a FIFO in place of a file would
block its reader forever. The folder itself may be a link the user made (`--out` on another
disk); what is below it is refused when it is a link, in one line naming it.
"""

from __future__ import annotations

import contextlib
import os
import secrets
import stat
from pathlib import Path

from envs.settings import EvodemoError


class ForeignFileError(EvodemoError, ValueError):
    """A file of a folder that is a symbolic link or a special file (FIFO, device, socket)."""


def check_plain(path: Path, root: Path | None = None) -> None:
    """ForeignFileError when `path`, or a folder between `root` and it, is a symbolic link, or
    when `path` exists and is neither a regular file nor a directory."""
    path = Path(path)
    between = [path]
    if root is not None:
        with contextlib.suppress(ValueError):
            relative = path.relative_to(root)
            between = [Path(root).joinpath(*relative.parts[: i + 1]) for i in range(len(relative.parts))]
    for part in between:
        if part.is_symlink():
            raise ForeignFileError(
                f"{part}: a symbolic link (to {os.readlink(part)!r}); a folder's files are read and written only "
                "inside it: replace the link with the file itself"
            )
    try:
        mode = path.lstat().st_mode
    except FileNotFoundError:
        return
    if not (stat.S_ISREG(mode) or stat.S_ISDIR(mode)):
        raise ForeignFileError(f"{path}: not a regular file (a FIFO, device or socket); replace it with the file")


def read_plain(path: Path, root: Path | None = None) -> bytes | None:
    """The bytes of the regular file `path`, None when there is none; ForeignFileError when it
    (or a folder between `root` and it) is a link or it is a special file (check_plain)."""
    path = Path(path)
    check_plain(path, root)
    try:
        # O_NONBLOCK: a FIFO put there after the check opens without waiting for a writer.
        handle = os.open(path, os.O_RDONLY | os.O_NOFOLLOW | os.O_NONBLOCK)
    except FileNotFoundError:
        return None
    with os.fdopen(handle, "rb") as file:
        if not stat.S_ISREG(os.fstat(file.fileno()).st_mode):
            return None if stat.S_ISDIR(os.fstat(file.fileno()).st_mode) else _special(path)
        return file.read()


def _special(path: Path):
    raise ForeignFileError(f"{path}: not a regular file (a FIFO, device or socket); replace it with the file")


def write_whole(path: Path, data: bytes, root: Path | None = None) -> None:
    """Write `data` as the file `path`: into a new file of a random temporary name beside it
    (created exclusively, so never an existing file or a link), then renamed over
    `path`. A reader sees the old file or the new one, whole; a link at `path` is replaced,
    never written through; ForeignFileError when a folder between `root` and `path` is a link."""
    path = Path(path)
    if root is not None:
        check_plain(path.parent, root)
    temporary = path.with_name(f".{path.name}.{secrets.token_hex(4)}.tmp")
    handle = os.open(temporary, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW, 0o666)
    try:
        with os.fdopen(handle, "wb") as file:
            file.write(data)
        os.replace(temporary, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(temporary)
        raise


def write_text_whole(path: Path, text: str, root: Path | None = None) -> None:
    """write_whole of `text` in UTF-8."""
    write_whole(path, text.encode(), root)


def save_whole(path: Path, save) -> None:
    """Have `save(target)` write the file `path` whole: into a new temporary folder beside it,
    under its own name (a format that records the name it is saved under, as torch's does,
    stays the same), then renamed over `path` (a link there is replaced, never written
    through)."""
    path = Path(path)
    folder = path.with_name(f".{path.name}.{secrets.token_hex(4)}.partial")
    folder.mkdir()
    try:
        save(folder / path.name)
        os.replace(folder / path.name, path)
    finally:
        with contextlib.suppress(OSError):
            for leftover in folder.iterdir():
                leftover.unlink()
            folder.rmdir()
