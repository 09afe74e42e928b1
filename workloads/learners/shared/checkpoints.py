"""The checkpoints that let a killed training resume: published whole in RUN_DIR/checkpoint/,
found again only by the training they were made for."""

from __future__ import annotations

import json
import pickle
import random
import shutil
import time
import warnings
import zipfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from workloads.artifacts import publish_directory, published_directory, remove_published, write_json
from workloads.learners.shared.keep_best import KeepBest
from workloads.learners.shared.training_job import TrainingJob, training_identity
from workloads.run_layout import CHECKPOINT_DIR, CHECKPOINT_MANIFEST, CHECKPOINT_STATE, METRICS_FILE

CHECKPOINT_FORMAT = 1


@dataclass(frozen=True)
class Resumed:
    """The checkpoint a training resumes from."""

    step: int
    """Budget units done when it was written (env steps, plant steps, or epochs for bc)."""
    directory: Path
    """The complete checkpoint directory, for the learner's own files in it."""
    state: dict
    """Its state.pt: the learner's tensors and counters (the generators are restored by
    `Checkpoints.restore_random_state`)."""
    extra: dict
    """What the learner recorded of its setup when it started (for metrics.json)."""


class Checkpoints:
    """The checkpoints of one training run, in RUN_DIR/checkpoint/, and its resumption.

    A checkpoint holds `checkpoint.json` (the step, the training's identity, the learning
    curve and best return so far, how often the run was resumed, the learner's setup record),
    `state.pt` (torch.save of tensors and plain data, read with weights_only: the learner's
    state, the best snapshot of state-dict learners, and the python, numpy and torch global
    generators) and the learner's own files (SB3: model.zip, replay_buffer.pkl,
    best_model.zip). It is published whole (`workloads.artifacts.publish_directory`): a kill
    leaves the previous checkpoint or the new one, never half of one.

    Made when a learner starts. A run that finished (metrics.json present) is being trained
    again: its metrics.json and any checkpoint are removed. Otherwise a complete checkpoint
    made for this same training (learner, budget, every setting it reads but
    checkpoint_every, seeds, plant, demonstrations, BC start) is `resumed`; one made for
    another training is removed with a warning, and the training starts from scratch.
    """

    def __init__(self, job: TrainingJob, learner: str) -> None:
        self.job, self.learner = job, learner
        self.every = job.settings.checkpoint_every
        self.directory = job.run_dir / CHECKPOINT_DIR
        self.identity = training_identity(job, learner)
        self.resumed_from_step: int | None = None
        self.resumes = 0
        self.last_step = 0
        self.started = time.perf_counter()
        """perf_counter() at the start of the run, earlier by the time trained before a resume."""
        self._manifest: dict | None = None
        self.resumed = self._find()

    def _find(self) -> Resumed | None:
        import torch

        if (self.job.run_dir / METRICS_FILE).is_file():
            (self.job.run_dir / METRICS_FILE).unlink()
            remove_published(self.directory)
            return None
        found = published_directory(self.directory)
        if found is None:
            return None
        manifest = _read_manifest(found)
        problem = None
        if manifest is None:
            problem = "unreadable (no complete checkpoint.json)"
        elif manifest.get("format") != CHECKPOINT_FORMAT or manifest.get("learner") != self.learner:
            problem = f"of another learner or format ({manifest.get('learner')!r}, format {manifest.get('format')!r})"
        elif manifest.get("identity") != self.identity:
            problem = "of another training (a setting it reads, its seeds, demonstrations or BC start differ)"
        else:
            try:
                state = torch.load(found / CHECKPOINT_STATE, map_location="cpu", weights_only=True)
            except (OSError, RuntimeError, EOFError, pickle.UnpicklingError, zipfile.BadZipFile) as error:
                problem = f"damaged ({type(error).__name__} reading {CHECKPOINT_STATE})"
        if problem is not None:
            self._set_aside(found, problem)
            return None
        self.resumes = manifest["resumes"] + 1
        self.resumed_from_step = self.last_step = manifest["step"]
        self.started -= manifest["elapsed_s"]
        # Counted in the checkpoint itself, so that a run killed twice before its next
        # checkpoint still counts both resumes.
        write_json(found / CHECKPOINT_MANIFEST, {**manifest, "resumes": self.resumes})
        if self.job.checkpoint_published is not None:
            self.job.checkpoint_published(found, [CHECKPOINT_MANIFEST])
        self._manifest = manifest
        return Resumed(step=manifest["step"], directory=found, state=state, extra=manifest["extra"])

    def _set_aside(self, found: Path, problem: str) -> None:
        warnings.warn(f"{found}: checkpoint {problem}; training {self.learner} from the start", stacklevel=4)
        remove_published(self.directory)

    def discard_resumed(self, problem: str) -> None:
        """The checkpoint this run was to resume from is damaged in a file its backend reads
        itself (`problem` says which and how): it is removed with a warning, as a damaged
        state.pt is, and the run starts from the beginning."""
        if self.resumed is None:
            return
        self._set_aside(self.resumed.directory, problem)
        self.resumed, self._manifest = None, None
        self.resumes, self.resumed_from_step, self.last_step = 0, None, 0
        self.started = time.perf_counter()

    def due(self, step: int) -> bool:
        """A checkpoint is due at `step`: checkpoint_every is not 0 and a multiple of it was
        passed since the last checkpoint (or the start, or the resumed step)."""
        return self.every > 0 and step // self.every > self.last_step // self.every

    def save(
        self,
        step: int,
        keeper: KeepBest,
        state: dict,
        write_files: Callable[[Path], None] | None = None,
        extra: dict | None = None,
    ) -> None:
        """Publish a checkpoint at `step`: the learner's `state` (tensors, numbers, lists and
        dicts of them), KeepBest's curve and best so far, the global generators, and whatever
        `write_files(directory)` writes; `extra` is the learner's setup record."""
        import torch

        state = {**state, "random": random_state()}
        best = None
        if isinstance(keeper.best, Path):
            best = {"file": keeper.best.name}
        elif keeper.best is not None:
            best = {"state": True}
            state["best"] = keeper.best
        now = time.perf_counter()
        manifest = {
            "format": CHECKPOINT_FORMAT,
            "learner": self.learner,
            "step": int(step),
            "identity": self.identity,
            "resumes": self.resumes,
            "resumed_from_step": self.resumed_from_step,
            "elapsed_s": now - self.started,
            "curve_elapsed_s": now - keeper.curve.started,
            "curve": keeper.curve.rows,
            "best_mean": keeper.best_mean,
            "best": best,
            "extra": extra or {},
        }

        def fill(directory: Path) -> None:
            if best is not None and "file" in best:
                shutil.copyfile(keeper.best, directory / best["file"])
            if write_files is not None:
                write_files(directory)
            torch.save(state, directory / CHECKPOINT_STATE)
            write_json(directory / CHECKPOINT_MANIFEST, manifest)

        publish_directory(self.directory, fill)
        if self.job.checkpoint_published is not None:
            self.job.checkpoint_published(self.directory, None)
        self.last_step = int(step)

    def restore_keeper(self, keeper: KeepBest, progress_steps: int | None = None) -> None:
        """KeepBest as it was at the checkpoint: its curve (wall seconds continuing), best
        return and best snapshot (a snapshot file is copied back where it was); the progress
        callback hears the resumed step."""
        manifest, resumed = self._manifest, self.resumed
        keeper.curve.rows = [dict(row) for row in manifest["curve"]]
        keeper.curve.started = time.perf_counter() - manifest["curve_elapsed_s"]
        keeper.best_mean = float(manifest["best_mean"])
        best = manifest["best"]
        if best is None:
            keeper.best = None
        elif "file" in best:
            target = self.job.run_dir / best["file"]
            shutil.copyfile(resumed.directory / best["file"], target)
            keeper.best = target
        else:
            keeper.best = resumed.state["best"]
        self.job.report(self.learner, timesteps=resumed.step if progress_steps is None else progress_steps)

    def restore_random_state(self) -> None:
        """The python, numpy and torch global generators as they were at the checkpoint (call
        it after building models, which seed them)."""
        set_random_state(self.resumed.state["random"])


def _read_manifest(directory: Path) -> dict | None:
    try:
        manifest = json.loads((directory / CHECKPOINT_MANIFEST).read_text())
    except (OSError, ValueError):
        return None
    if not isinstance(manifest, dict) or not (directory / CHECKPOINT_STATE).is_file():
        return None
    return manifest


def random_state() -> dict:
    """The python, numpy (legacy) and torch global generators, as data torch.load reads with
    weights_only."""
    import torch

    kind, keys, position, has_gauss, cached = np.random.get_state()
    return {
        "python": random.getstate(),
        "numpy": [kind, keys.tolist(), int(position), int(has_gauss), float(cached)],
        "torch": torch.get_rng_state(),
    }


def set_random_state(state: dict) -> None:
    import torch

    random.setstate(state["python"])
    kind, keys, position, has_gauss, cached = state["numpy"]
    np.random.set_state((kind, np.asarray(keys, dtype=np.uint32), position, has_gauss, cached))
    torch.set_rng_state(state["torch"])
