"""One cache of the plant's compiled code for every copy of the source on this machine.

numba caches a compiled function beside its source file (`__pycache__`) and keys the cache
by the file's path. Every copy of this project's source then compiles the plant again, about
20 s a process: a fresh clone, and every Ray worker of a `ray job submit`, which runs from
its own unpacked copy of the working directory. numba already checks a cache entry against a
hash of the source's content, so the cache can live anywhere: this locator puts the entries
of `envs` and `workloads` under `$NUMBA_CACHE_DIR` if it is set, else under
`~/.cache/evodemo/numba/`, in a folder per source file and content, so that two copies of
the same file share their compiled code and two versions of it never overwrite each other's.
Where that folder cannot be written, numba's own locators take over (`__pycache__`).
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

from numba.core import caching

PACKAGES = ("envs", "workloads")
"""The packages whose compiled functions are cached here."""


def cache_root() -> Path:
    """This machine's cache of compiled code: $NUMBA_CACHE_DIR, default ~/.cache/evodemo/numba."""
    return Path(os.environ.get("NUMBA_CACHE_DIR") or Path.home() / ".cache" / "evodemo" / "numba").expanduser()


class SharedSourceLocator(caching.UserProvidedCacheLocator):
    """numba's locator for a user-given cache directory, with the folder named after the
    source file's package, name and content instead of its path."""

    def __init__(self, py_func, py_file) -> None:
        super().__init__(py_func, py_file)
        content = hashlib.sha256(Path(py_file).read_bytes()).hexdigest()[:16]
        package = py_func.__module__.split(".", 1)[0]
        self._cache_path = str(cache_root() / f"{package}-{Path(py_file).stem}-{content}")

    @classmethod
    def from_function(cls, py_func, py_file):
        if py_func.__module__.split(".", 1)[0] not in PACKAGES or not os.path.isfile(py_file):
            return None
        locator = cls(py_func, py_file)
        try:
            locator.ensure_cache_path()
        except OSError:  # not writable here: numba's next locator
            return None
        return locator


def install() -> None:
    """Make `SharedSourceLocator` the first locator numba asks (once; `import envs` does it,
    before any njit(cache=True) function of `PACKAGES` is defined)."""
    if SharedSourceLocator not in caching.CacheImpl._locator_classes:
        caching.CacheImpl._locator_classes.insert(0, SharedSourceLocator)


install()
