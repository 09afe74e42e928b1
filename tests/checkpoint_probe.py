"""Watching a run directory's checkpoint from outside the training, as the resume tests do."""

import json
from pathlib import Path

from workloads.artifacts import CHECKPOINT_DIR, published_directory
from workloads.learners.checkpoints import CHECKPOINT_MANIFEST, CHECKPOINT_STATE


def checkpoint_step(run_dir: Path) -> int | None:
    """The step (in the learner's budget unit) of the complete checkpoint in a run directory,
    or None when it holds none: what a rerun of its training resumes from."""
    # A writer in another process may rename the directory between finding and reading it.
    for _ in range(3):
        found = published_directory(Path(run_dir) / CHECKPOINT_DIR)
        if found is None:
            return None
        try:
            manifest = json.loads((found / CHECKPOINT_MANIFEST).read_text())
        except (OSError, ValueError):
            continue
        if isinstance(manifest, dict) and (found / CHECKPOINT_STATE).is_file():
            return int(manifest["step"])
    return None
