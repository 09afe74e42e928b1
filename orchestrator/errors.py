"""Errors meant for the person at the keyboard: one line, what was wrong, where, what to do."""

from __future__ import annotations

from pathlib import Path

from envs.settings import EvodemoError


class UserError(EvodemoError):
    """Bad input from the user (arguments, config, store); the CLI prints it as one line."""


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
