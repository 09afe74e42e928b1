"""The training lifecycle every backend runs through (workloads.learners.shared.lifecycle): progress
at the same points, TensorBoard scalars, resumption handing the adapter its checkpoint, and
the run directory it finishes with. A throwaway adapter (BC's network, no training) drives it."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import pytest
import torch

from orchestrator.config import load_config
from workloads.learners.shared.lifecycle import EVAL_RETURN_SCALAR, PolicyStateAdapter, TrainingRun, train_with
from workloads.learners.shared.training_job import TrainingJob, make_training_env
from workloads.learners.torch_only.bc import bc_policy_for
from workloads.run_layout import AGENT_FILE, BC_POLICY_FILE, METRICS_FILE, TENSORBOARD_DIR

TINY = load_config(["configs/quick.yaml", "tests/tiny.yaml"])
BUDGET, UNIT, EVAL_EVERY, CHECKPOINT_EVERY = 100, 10, 30, 40


class Interrupted(Exception):
    pass


class Counting(PolicyStateAdapter):
    """Units of UNIT steps that change nothing but a counter; an evaluation every EVAL_EVERY
    steps, a loss scalar every unit, a checkpoint where one is due."""

    def __init__(self, run: TrainingRun, scalars=None) -> None:
        self.env = make_training_env(run.job)
        self.policy = bc_policy_for(self.env, run.job.settings.seed)
        self.extra, self.steps, self.restored = {"setup": 1}, 0, None
        if scalars is not None:
            self.scalars = scalars

    def restore(self, run, resumed) -> None:
        self.restored = resumed.state["steps"]
        self.steps = resumed.step

    def train(self, run: TrainingRun) -> None:
        while self.steps < BUDGET:
            self.steps += UNIT
            run.scalars(self.steps, {"train/loss": 1.0 / self.steps})
            if self.steps % EVAL_EVERY == 0:
                run.evaluate(self.policy, self.steps)
            if run.due(self.steps) and self.steps < BUDGET:
                run.checkpoint(self.steps)

    def checkpoint_state(self) -> dict:
        return {"steps": torch.tensor(self.steps)}

    def metrics(self) -> dict:
        return {"env_steps": self.steps}


def job(run_dir: Path, progress=None) -> TrainingJob:
    settings = replace(TINY.train, timesteps=BUDGET, checkpoint_every=CHECKPOINT_EVERY)
    return TrainingJob(
        run_dir=run_dir,
        settings=settings,
        train_seeds=TINY.train_seeds,
        eval_seeds=list(TINY.eval_seeds)[:2],
        plant=TINY.plant,
        progress=progress,
    )


def scalars_in(directory: Path) -> dict[str, list[int]]:
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    events = EventAccumulator(str(directory))
    events.Reload()
    return {tag: [event.step for event in events.Scalars(tag)] for tag in events.Tags()["scalars"]}


def test_progress_is_reported_at_evaluations_checkpoints_and_the_end(tmp_path):
    progress = []
    train_with(job(tmp_path, progress.append), "counting", Counting)

    assert [update["timesteps"] for update in progress] == [30, 40, 60, 80, 90, 100]
    assert [update.get("eval_return") is not None for update in progress[:-1]] == [1, 0, 1, 0, 1]
    assert progress[-1]["done"] is True


def test_the_run_writes_eval_returns_and_the_learners_scalars_to_tensorboard(tmp_path):
    train_with(job(tmp_path), "counting", Counting)

    scalars = scalars_in(tmp_path / TENSORBOARD_DIR / "counting")
    assert scalars[EVAL_RETURN_SCALAR] == [30, 60, 90]
    assert scalars["train/loss"] == list(range(UNIT, BUDGET + 1, UNIT))


def test_a_learner_with_its_own_logger_gets_the_scalars_instead(tmp_path):
    logged = []
    train_with(job(tmp_path), "counting", lambda run: Counting(run, scalars=lambda step, values: logged.append(step)))

    assert sorted(logged) == sorted([*range(UNIT, BUDGET + 1, UNIT), 30, 60, 90])
    assert not (tmp_path / TENSORBOARD_DIR).exists()


def test_a_resumed_run_hands_the_adapter_its_checkpoint_and_ends_as_an_uninterrupted_one(tmp_path):
    def stop_after_the_first_checkpoint(update: dict) -> None:
        if update["timesteps"] > CHECKPOINT_EVERY:
            raise Interrupted

    with pytest.raises(Interrupted):
        train_with(job(tmp_path / "cut", stop_after_the_first_checkpoint), "counting", Counting)
    adapters = []

    def build(run: TrainingRun) -> Counting:
        adapters.append(Counting(run))
        return adapters[-1]

    resumed = train_with(job(tmp_path / "cut"), "counting", build)
    whole = train_with(job(tmp_path / "whole"), "counting", Counting)

    assert int(adapters[0].restored) == CHECKPOINT_EVERY
    assert (resumed["resumed_from_step"], resumed["resumes"], resumed["setup"]) == (CHECKPOINT_EVERY, 1, 1)
    assert resumed["env_steps"] == whole["env_steps"] == BUDGET
    assert (tmp_path / "cut" / BC_POLICY_FILE).read_bytes() == (tmp_path / "whole" / BC_POLICY_FILE).read_bytes()


def test_a_finished_run_has_its_artifact_agent_json_and_metrics_and_no_checkpoint(tmp_path):
    metrics = train_with(job(tmp_path), "counting", Counting)

    assert json.loads((tmp_path / METRICS_FILE).read_text())["kept"] == metrics["kept"]
    assert json.loads((tmp_path / AGENT_FILE).read_text())["artifact"] == BC_POLICY_FILE
    assert not (tmp_path / "checkpoint").exists()
