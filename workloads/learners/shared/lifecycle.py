"""One training run from start to `finish`, the same for every backend: the job's process
prepared (`prepare`: numerics, torch threads, the run's folder), the checkpoint found and
resumed (`Checkpoints`), evaluations at the learner's evaluation points with the best kept
(`KeepBest`), checkpoints when due, progress, TensorBoard scalars, the paper's last step (the
final and the best model compared), the artifact, agent.json and metrics.json.

A backend gives a `TrainingAdapter`: what differs between learners (build or restore the
learner, train it for its budget calling back into the `TrainingRun` at its evaluation and
checkpoint points, snapshot the best, save its parameters). The adapter drives its own
training loop (SB3's `learn` with callbacks, a compiled learner's chunks, imitation's epochs,
bcpi's iterations) because that loop decides the trained bits; the run owns everything else.

Progress is reported at the same points for every backend: when a run resumes, at every
evaluation (with its return), at every checkpoint, and when the run finishes.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from pathlib import Path
from types import MappingProxyType

import numpy as np

from workloads.artifacts import BC_POLICY_FILE, write_agent_metadata
from workloads.learners.shared.checkpoints import Checkpoints, Resumed
from workloads.learners.shared.keep_best import (
    POLICY_NETWORK,
    KeepBest,
    restore_state,
    save_policy_file,
    state_snapshot,
)
from workloads.learners.shared.training_job import TrainingJob, finish, prepare
from workloads.run_layout import TENSORBOARD_DIR

EVAL_RETURN_SCALAR = "eval/mean_return"

# The public API (docs/reference/api-*.md renders it from the docstrings).
__all__ = ["PolicyStateAdapter", "TrainingAdapter", "TrainingRun", "train_with"]

Scalars = Callable[[int, dict], None]
"""(step, {tag: value}): TensorBoard scalars at a step."""


class TrainingAdapter:
    """What one backend's learner gives the lifecycle; a backend subclasses it.

    Set `artifact` (the run's artifact file name) and `extra` (the setup record metrics.json
    keeps: preloaded transitions, warm-start parameters); set `scalars` to the learner's own
    TensorBoard logger when it has one (SB3's), else the run writes them itself."""

    artifact: str = ""
    extra: Mapping[str, object] = MappingProxyType({})
    scalars: Scalars | None = None

    def snapshot(self) -> object:
        """The current model as something `restore_snapshot` turns back into an agent (a
        saved file, a copied state dict): a new best during training."""
        raise NotImplementedError

    def restore_snapshot(self, snapshot: object):
        """The agent a `snapshot` holds."""
        raise NotImplementedError

    def restore(self, run: TrainingRun, resumed: Resumed) -> None:
        """Bring the freshly built learner to the checkpoint's state (`run.checkpoints.discard_resumed`
        when its own files are damaged: the run then starts from the beginning)."""
        raise NotImplementedError

    def train(self, run: TrainingRun) -> None:
        """Train the rest of the budget, calling `run.evaluate` or `run.record` at the learner's
        evaluation points and `run.checkpoint` where one may fall due."""
        raise NotImplementedError

    def checkpoint_state(self) -> dict:
        """The learner's state for a checkpoint (tensors, numbers, lists and dicts of them)."""
        return {}

    def write_checkpoint_files(self, directory: Path) -> None:
        """The learner's own files of a checkpoint (model.zip, a replay buffer, arrays)."""

    def final_agent(self):
        """The agent as training left it."""
        raise NotImplementedError

    def save(self, kept, path: Path) -> None:
        """Write the kept agent's parameters as the run's artifact at `path`."""
        raise NotImplementedError

    def agent_metadata(self) -> tuple[object, dict]:
        """(an environment of the plant's spaces, what agent.json says of the networks)."""
        raise NotImplementedError

    def metrics(self) -> dict:
        """The learner's own metrics (after the artifact is saved), before the kept record."""
        return {}


class TrainingRun:
    """One run of `learner` on `job` with its checkpoints, keep-best and scalars; `run` drives
    an adapter through it. Made before the learner is built (`prepare` is called here, so
    that torch's threads are set before any model exists)."""

    def __init__(self, job: TrainingJob, learner: str) -> None:
        prepare(job)
        self.job, self.learner = job, learner
        self.checkpoints = Checkpoints(job, learner)
        self.keeper: KeepBest | None = None
        self.extra: dict = {}
        self._adapter: TrainingAdapter | None = None
        self._writer = None

    @property
    def resumed(self) -> Resumed | None:
        """The checkpoint the run resumes from (None: from the beginning)."""
        return self.checkpoints.resumed

    def run(self, adapter: TrainingAdapter) -> dict:
        """Resume if a checkpoint is there, train, keep the better of final and best, write the
        artifact, agent.json and metrics.json; the metrics."""
        self._adapter = adapter
        self.keeper = KeepBest(self.job, self.learner, adapter.snapshot)
        if self.resumed is not None:
            adapter.restore(self, self.resumed)
        resumed = self.resumed
        self.extra = {**(resumed.extra if resumed is not None else {}), **adapter.extra}
        if resumed is not None:
            self.checkpoints.restore_keeper(self.keeper)
            self.checkpoints.restore_random_state()
        try:
            adapter.train(self)
        finally:
            self._close_writer()
        kept, record = self.keeper.keep_better(adapter.final_agent(), adapter.restore_snapshot)
        adapter.save(kept, self.job.run_dir / adapter.artifact)
        env, network = adapter.agent_metadata()
        write_agent_metadata(self.job.run_dir, self.learner, env, adapter.artifact, self.job.plant, network)
        metrics = {**adapter.metrics(), **record, **self.extra}
        return finish(self.job, self.learner, self.keeper.curve, self.checkpoints.started, metrics, self.checkpoints)

    def evaluate(self, agent, step: int, progress_step: int | None = None) -> float:
        """Evaluate `agent` on the eval seeds at `step` (a new best snapshotted); its mean return."""
        mean = self.keeper.evaluate(agent, step, progress_step)
        self.scalars(step, {EVAL_RETURN_SCALAR: mean})
        return mean

    def record(self, step: int, returns: np.ndarray) -> float:
        """An evaluation at `step` whose returns on the eval seeds were played elsewhere (inside
        a compiled program), recorded as `evaluate` records one."""
        mean = self.keeper.record(step, returns)
        self.scalars(step, {EVAL_RETURN_SCALAR: mean})
        return mean

    def due(self, step: int) -> bool:
        """A checkpoint falls due at `step` (`Checkpoints.due`)."""
        return self.checkpoints.due(step)

    def checkpoint(self, step: int) -> None:
        """Publish a checkpoint at `step` (the budget's units: env or plant steps, epochs for bc;
        the adapter's state and files) and report progress at it."""
        adapter = self._adapter
        self.checkpoints.save(step, self.keeper, adapter.checkpoint_state(), adapter.write_checkpoint_files, self.extra)
        self.job.report(self.learner, timesteps=step)

    def scalars(self, step: int, values: dict) -> None:
        """TensorBoard scalars at `step`: through the learner's logger when it has one, else
        an event file of the run's own in RUN_DIR/tb/<learner>."""
        values = {tag: float(value) for tag, value in values.items() if value is not None}
        if self._adapter is not None and self._adapter.scalars is not None:
            self._adapter.scalars(step, values)
            return
        if self._writer is None:
            from torch.utils.tensorboard import SummaryWriter

            self._writer = SummaryWriter(str(self.job.run_dir / TENSORBOARD_DIR / self.learner))
        for tag, value in values.items():
            self._writer.add_scalar(tag, value, step)

    def _close_writer(self) -> None:
        if self._writer is not None:
            self._writer.close()
            self._writer = None


class PolicyStateAdapter(TrainingAdapter):
    """A torch policy (imitation's FeedForward32Policy) kept as a state dict: the best as a
    copy of its state dict, the artifact bc_policy.pt. A subclass sets `policy` and `env`."""

    artifact = BC_POLICY_FILE
    policy = None
    env = None

    def snapshot(self) -> object:
        return state_snapshot(self.policy)()

    def restore_snapshot(self, snapshot: object):
        return restore_state(self.policy)(snapshot)

    def final_agent(self):
        return self.policy

    def save(self, kept, path: Path) -> None:
        save_policy_file(self.policy, kept, path)

    def agent_metadata(self) -> tuple[object, dict]:
        return self.env, POLICY_NETWORK


def train_with(job: TrainingJob, learner: str, build: Callable[[TrainingRun], TrainingAdapter]) -> dict:
    """Train `learner` on `job` through the adapter `build(run)` makes (after the run is made:
    the process prepared, the checkpoint found); the metrics."""
    run = TrainingRun(job, learner)
    return run.run(build(run))
