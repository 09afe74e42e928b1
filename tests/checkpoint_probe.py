"""Watching a run directory's checkpoint from outside the training, as the resume tests do."""

from pathlib import Path

from workloads.artifacts import CHECKPOINT_DIR, published_directory
from workloads.learners.shared.checkpoints import _read_manifest


def checkpoint_step(run_dir: Path) -> int | None:
    """The step (in the learner's budget unit) of the complete checkpoint in a run directory,
    or None when it holds none: what a rerun of its training resumes from."""
    # A writer in another process may rename the directory between finding and reading it.
    for _ in range(3):
        found = published_directory(Path(run_dir) / CHECKPOINT_DIR)
        if found is None:
            return None
        manifest = _read_manifest(found)  # the reader a resuming training uses: None while incomplete
        if manifest is not None:
            return int(manifest["step"])
    return None
