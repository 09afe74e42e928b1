"""A run directory wherever it lives: one type for a local path and a URI alike, which knows
the layout (workloads.run_layout) and is the only writer of it.

`RunDir.at(location)` is a directory a command writes (checked and resolved); `RunDir.named`
is one as the user wrote it, for messages. Its parts are RunDirs too (`models`, `benchmark`,
`demos`), and a training run below a models directory is a `TrainingRun`. Whether the bytes
are on this node's disk or on a bucket behind a node-local cache is the backend's business
(orchestrator.run_storage); nothing outside these two modules asks.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

import pyarrow.fs as pafs
import yaml

from orchestrator.errors import UserError, output_directory
from orchestrator.run_storage import LocalDir, RemoteDir
from orchestrator.store.files import Location, first_line
from workloads.artifacts import write_json
from workloads.folder_files import write_text_whole
from workloads.run_layout import (
    ARTIFACT_FILES,
    BENCHMARK_DIR,
    CONFIG_FILE,
    DEMONSTRATIONS_FILE,
    DEMOS_DIR,
    METRICS_FILE,
    MODELS_DIR,
    RESTORED_FILE,
    run_key,
    run_name,
)


@dataclass(frozen=True)
class RunDir:
    """A directory of the run layout: a study's run directory, a models directory, or a part of
    either. `text` opens it (a path, or a URI with its credentials); `shown` and `str()` are
    what may be printed."""

    storage: LocalDir | RemoteDir

    @classmethod
    def at(cls, location: str | os.PathLike | RunDir, option: str = "--out") -> RunDir:
        """Where a command writes: a local directory (resolved; UserError if it is a file) or
        one on object storage (UserError when it cannot be reached or its bucket does not
        exist); a URI pyarrow cannot open is refused, never read as a local folder."""
        if isinstance(location, RunDir):
            return location
        remote = RemoteDir.parse(location)
        if remote is not None:
            return cls(_reachable(remote, option))
        text = str(location)
        if "://" in text:  # file:// and other local URIs: their path
            return cls(LocalDir(output_directory(Location.parse(text).path, option)))
        return cls(LocalDir(output_directory(location, option)))

    @classmethod
    def named(cls, location: str | os.PathLike | RunDir) -> RunDir:
        """The directory as the user wrote it (a local path unresolved), for reading and for
        messages; UserError when a URI cannot be opened."""
        if isinstance(location, RunDir):
            return location
        remote = RemoteDir.parse(location)
        return cls(remote if remote is not None else LocalDir(Path(location)))

    @property
    def text(self) -> str:
        return self.storage.text

    @property
    def shown(self) -> str:
        return self.storage.shown

    def __str__(self) -> str:
        return self.shown

    @property
    def name(self) -> str:
        return self.storage.name

    def child(self, *names: str) -> RunDir:
        return RunDir(self.storage.child(*names))

    def parent(self) -> RunDir:
        return RunDir(self.storage.parent())

    def located(self, relative: str) -> Path | str:
        """Where `relative` is for the user: a path on this node, or a URI (credentials masked)."""
        return self.storage.located(relative)

    # Files, by path relative to the directory.

    def exists(self, relative: str = "") -> bool:
        return self.storage.exists(relative)

    def is_dir(self) -> bool:
        return self.storage.is_dir()

    def is_file(self, relative: str) -> bool:
        return self.storage.is_file(relative)

    def read_bytes(self, relative: str) -> bytes | None:
        return self.storage.read_bytes(relative)

    def read_text(self, relative: str) -> str | None:
        """The file's text, or None when there is none."""
        return self.storage.read_text(relative)

    def write_text(self, relative: str, text: str) -> None:
        """Write a file whole: it appears complete or not at all."""
        self.storage.write_text(relative, text)

    def write_bytes(self, relative: str, data: bytes) -> None:
        """Write a file whole: it appears complete or not at all."""
        self.storage.write_bytes(relative, data)

    def files(self, relative: str = "") -> list[str]:
        """The paths (relative to `relative`) of every file below it."""
        return list(self.storage.files(relative))

    def updating(self, relative: str):
        """A context manager over one small file read and replaced as one step as far as the
        storage allows. It yields an update with `data` (the bytes, None when there is no file),
        `write(data)` (whole), `delete()` and, after the block, `settled(settle_s)`: what the
        file holds once other writers had `settle_s` seconds. On a disk the file is under an
        exclusive lock for the block, so no other writer comes between and `settled` is what
        the block left; on object storage (no conditional put) the last writer wins and
        `settled` reads the object again after waiting."""
        return self.storage.updating(relative)

    # Making the directory and removing what was made of it.

    @property
    def identity(self) -> str:
        """What names the directory whatever credentials reach it (a resolved path on a disk)."""
        return self.storage.identity

    def make(self) -> tuple[Path, ...]:
        """Make the directory where directories are made (on a disk, with its missing parents);
        what was made, for `remove_if_empty`."""
        return self.storage.make()

    def remove_if_empty(self, made: tuple[Path, ...]) -> None:
        """Remove what `make` made while it is still empty."""
        self.storage.remove_if_empty(made)

    # The working copy on this node: the directory itself, or its copy in the node's cache.

    @property
    def here(self) -> Path:
        """This node's copy, as it is now (nothing is fetched)."""
        return self.storage.local

    def pull(self, exact: bool = False) -> Path:
        """This node's copy brought up to date (training checkpoints left out); with `exact`,
        files the directory no longer holds are dropped from it."""
        return self.storage.pull(exact=exact)

    def push(self, names: list[str] | tuple[str, ...] | None = None, skip: tuple[str, ...] = ()) -> None:
        """Write this node's copy (or only its top-level `names`) back, `skip` left out."""
        self.storage.push(list(names) if names is not None else None, skip=skip)

    def fetch(self, relative: str) -> Path | None:
        """A fresh copy of one file on this node, or None when there is none."""
        return self.storage.fetch(relative)

    def drop_cached(self, relative: str) -> None:
        """Forget this node's cached copy of `relative` (nothing, for a local directory)."""
        self.storage.drop_cached(relative)

    def tune_location(self) -> tuple[str, dict]:
        """(path, filesystem keyword) as Ray Tune's Tuner.can_restore and restore take them."""
        return self.storage.tune_location()

    def tune_run_options(self) -> dict:
        """Ray Tune's RunConfig keywords for a study kept in this directory."""
        return self.storage.tune_run_options()

    # The layout of a study's run directory.

    @property
    def models(self) -> RunDir:
        return self.child(MODELS_DIR)

    @property
    def benchmark(self) -> RunDir:
        return self.child(BENCHMARK_DIR)

    @property
    def demos(self) -> RunDir:
        return self.child(DEMOS_DIR)

    def results_location(self) -> str | None:
        """Where the benchmark results store of this run directory is (None when it has none)."""
        return self.benchmark.text if self.exists(BENCHMARK_DIR) else None

    def write_config(self, text: str) -> None:
        """The resolved config of the study, written whole."""
        self.write_text(CONFIG_FILE, text)

    def config(self):
        """The ExperimentConfig this run directory was made with (its config.yaml), or None
        when it has none: the one reader of a run's config."""
        from orchestrator.config import load_config

        path = self.fetch(CONFIG_FILE)
        return load_config(path) if path is not None else None

    def run_directory_of_models(self) -> RunDir | None:
        """The run directory this is the models directory of (RUN for RUN/models), or None."""
        if self.name != MODELS_DIR or self.parent().storage.is_root:
            return None
        return self.parent()

    # The layout of a models directory.

    def run(self, learner: str, run: int) -> TrainingRun:
        """Run `run` of `learner` below this models directory: <learner>/run-<run>/."""
        return TrainingRun(self.child(learner, run_name(run)), run_key(learner, run))


@dataclass(frozen=True)
class TrainingRun:
    """One training run of a learner (`key`: 'learner/run-k'): trained in this node's copy of
    its directory, finished exactly when its metrics.json is there."""

    directory: RunDir
    key: str

    @property
    def here(self) -> Path:
        """This node's copy of the run (what a learner's job writes into)."""
        return self.directory.here

    def finished(self) -> bool:
        return self.directory.is_file(METRICS_FILE)

    def restored(self) -> bool:
        """Taken from a results folder (evodemo run --from): finished, its records here and its
        weights not."""
        return (
            self.finished()
            and self.directory.is_file(RESTORED_FILE)
            and not any(self.directory.is_file(name) for name in ARTIFACT_FILES)
        )

    def forget_restored(self) -> None:
        """Make a restored run unfinished, so that it trains (metrics.json goes first: a run
        without it is not finished, whatever else it holds)."""
        for name in (METRICS_FILE, RESTORED_FILE):
            self.directory.storage.delete(name)

    def decided_by(self) -> dict | None:
        """The record of what decided the finished run (its config.yaml), None when it has not
        finished or holds none."""
        if not self.finished():
            return None
        text = self.directory.read_text(CONFIG_FILE)
        if text is None:
            return None
        try:
            decided = yaml.safe_load(text)
        except yaml.YAMLError as error:
            decided = error
        if not isinstance(decided, dict):
            # Said, not trained over: the run's records may be all that is left of it.
            raise UserError(
                f"{self.directory.located(CONFIG_FILE)}: not the plain YAML mapping evodemo writes "
                f"({type(decided).__name__}); the run is damaged: remove its folder so that it trains again"
            )
        return decided

    def metrics(self) -> dict | None:
        """Its metrics.json, None before it finished."""
        text = self.directory.read_text(METRICS_FILE)
        return None if text is None else json.loads(text)

    def pull(self) -> Path:
        """This node's copy, ready to train: on a bucket, mirrored exactly (an earlier
        attempt's leftovers dropped) with the last complete checkpoint where the learner looks."""
        return self.directory.storage.training_run().pull()

    def pull_artifacts(self) -> Path:
        """This node's copy of what the run holds, to read (checkpoints left out)."""
        return self.directory.pull()

    @property
    def checkpoint_published(self):
        """What a learner's job calls when it published a checkpoint (None: nothing to do)."""
        return self.directory.storage.training_run().checkpoint_published

    def record_start(self, decided_by: dict, demo_fingerprint: dict | None) -> None:
        """Write what decides the run, and the demonstrations' fingerprint, into this node's copy."""
        here = self.here
        here.mkdir(parents=True, exist_ok=True)
        write_text_whole(here / CONFIG_FILE, yaml.safe_dump(decided_by, sort_keys=False))
        if demo_fingerprint is not None:
            write_json(here / DEMONSTRATIONS_FILE, demo_fingerprint)

    def push_finished(self) -> None:
        """Write the finished run back (on a bucket metrics.json last, then its checkpoints go)."""
        self.directory.storage.training_run().push_finished()


def _reachable(remote: RemoteDir, option: str) -> RemoteDir:
    """`remote`, once its filesystem answered and its bucket (first path part) exists."""
    bucket = remote.path.lstrip("/").split("/", 1)[0]
    try:
        bucket_kind = remote.fs.get_file_info(bucket).type
        kind = remote.fs.get_file_info(remote.path).type
    except OSError as error:
        raise UserError(
            f"{option} {remote.shown!r}: cannot reach it ({first_line(error)}); check the endpoint and the credentials"
        ) from None
    if bucket_kind == pafs.FileType.NotFound:
        raise UserError(f"{option} {remote.shown!r}: bucket {bucket!r} does not exist; create it first")
    if kind == pafs.FileType.File:
        raise UserError(f"{option} {remote.shown!r} is a file; give a directory")
    return remote


def refuse_overlap(output: RunDir | str | os.PathLike, output_option: str, source, source_option: str) -> None:
    """UserError when the directory a command writes (`output`) is the one it reads (`source`),
    or lies inside it or around it: writing there would replace or mix into its own input
    (`export F --out F` would replace F by an export of an empty study)."""
    written, read = _identity(RunDir.named(output)), _identity(RunDir.named(source))
    if written == read or written.startswith(read.rstrip("/") + "/") or read.startswith(written.rstrip("/") + "/"):
        how = "is" if written == read else "lies inside or around"
        raise UserError(
            f"{output_option} {str(output)!r} {how} {source_option} {str(source)!r}: the command would write into "
            f"its own input; give {output_option} a directory outside it"
        )


def _identity(place: RunDir) -> str:
    """What names a directory for refuse_overlap: its resolved path (links followed once, as the
    user made them), or the URI without credentials or query."""
    if isinstance(place.storage, LocalDir):
        return str(place.storage.path.resolve())
    return place.identity.split("?", 1)[0]
