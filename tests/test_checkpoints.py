"""Training survives a kill: every learner checkpoints while it trains, and a rerun of a killed
training resumes from its last checkpoint with its budget met exactly, one continuous
learning curve, and (for bc and bcpi, whose training is deterministic) the result of an
uninterrupted run bit for bit."""

import base64
import json
import os
import signal
import subprocess
import sys
import time
import zipfile
from dataclasses import replace
from functools import cache
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
import torch
from checkpoint_probe import checkpoint_step

from orchestrator.config import load_config
from orchestrator.errors import UserError
from orchestrator.train_runs import load_demonstrations
from workloads.artifacts import CHECKPOINT_DIR, publish_directory, published_directory
from workloads.learners import registry
from workloads.learners.sb3 import dqn_ppo as sb3
from workloads.learners.sb3 import ppo_kl
from workloads.learners.sb3.demo_dqn import DemoDQNSettings
from workloads.learners.shared.checkpoints import Checkpoints
from workloads.learners.shared.loading import _artifact_file, load_agent
from workloads.learners.shared.train_settings import TrainSettings
from workloads.learners.shared.training_job import TrainingJob
from workloads.learners.torch_only.bcpi import BCPISettings, plant_steps_per_episode

REPO = Path(__file__).resolve().parent.parent
TINY = load_config([REPO / "configs/quick.yaml", REPO / "tests/tiny.yaml"])
BUDGET = 800
EVAL_FREQ = 200
EPISODE = plant_steps_per_episode(100)
# Per learner: its budget in its own unit and the step of the checkpoint at half of it.
BUDGETS = {"bc": 4, "bcpi": 4 * EPISODE}
HALF = {"bc": 2, "bcpi": 2 * EPISODE}
WAIT_S = 90


def settings_for(name: str) -> TrainSettings:
    """Tiny budgets; one checkpoint at half the budget (bc: at every evaluation, every epoch)."""
    train = replace(TINY.train, timesteps=BUDGET, eval_freq=EVAL_FREQ, checkpoint_every=BUDGET // 2)
    if name == "bc":
        train = train.with_section("bc", replace(train.bc, epochs=BUDGETS["bc"]))
    if name == "bcpi":
        bcpi = BCPISettings(simulator_steps=BUDGETS["bcpi"], seeds_per_iteration=1, epochs=2)
        train = replace(train.with_section("bcpi", bcpi), checkpoint_every=HALF["bcpi"])
    if name == "dqfd":
        train = train.with_section("demo_dqn", DemoDQNSettings(pretrain_steps=20))
    return train


@cache
def demonstrations(store: str):
    return load_demonstrations(TINY, store)


def training_job(name: str, run_dir: Path, root: Path, progress=None, settings=None) -> TrainingJob:
    """The job of learner `name` on the tiny config, its demonstrations and BC from ROOT."""
    spec = registry.get(name)
    transitions, fingerprint = demonstrations(str(root / "demos")) if spec.depends_on_demonstrations else (None, None)
    return TrainingJob(
        run_dir=Path(run_dir),
        settings=settings or settings_for(name),
        train_seeds=TINY.train_seeds,
        eval_seeds=list(TINY.eval_seeds)[:2],
        plant=TINY.plant,
        demonstrations=transitions if spec.reads_demonstrations else None,
        demo_fingerprint=fingerprint,
        bc_policy=Path(root) / "models" / "bc" if spec.starts_from_bc else None,
        progress=progress,
    )


def train_until_killed(name: str, run_dir: str, root: str, half: int) -> None:
    """What the killed process runs: the training, held still once it has passed a checkpoint
    at `half` or later, so that the kill cannot come after the training finished."""

    def hold_after_the_checkpoint(update: dict) -> None:
        step = checkpoint_step(Path(run_dir))
        if step is not None and step >= half and update.get("timesteps", 0) > step:
            time.sleep(600)

    registry.get(name).train(training_job(name, Path(run_dir), Path(root), hold_after_the_checkpoint))


def kill_at_the_checkpoint(name: str, run_dir: Path, root: Path, log: Path) -> int:
    """Start the training in a subprocess, wait for its checkpoint at half the budget, SIGKILL
    it while it still runs; the checkpoint's step."""
    half = HALF.get(name, BUDGET // 2)
    code = (
        f"import sys; sys.path[:0] = [{str(REPO)!r}, {str(REPO / 'tests')!r}]\n"
        "import test_checkpoints\n"
        f"test_checkpoints.train_until_killed({name!r}, {str(run_dir)!r}, {str(root)!r}, {half})\n"
    )
    with open(log, "w") as output:
        process = subprocess.Popen([sys.executable, "-c", code], cwd=REPO, stdout=output, stderr=subprocess.STDOUT)
    try:
        deadline = time.monotonic() + WAIT_S
        while (step := checkpoint_step(run_dir)) is None or step < half:
            if process.poll() is not None:
                pytest.fail(f"{name} exited ({process.returncode}) before its checkpoint:\n{log.read_text()[-3000:]}")
            if time.monotonic() > deadline:
                pytest.fail(f"{name}: no checkpoint at step {half} or later within {WAIT_S} s")
            time.sleep(0.05)
        assert process.poll() is None, f"{name} finished before it could be killed"
        os.kill(process.pid, signal.SIGKILL)
        assert process.wait(timeout=30) == -signal.SIGKILL
    finally:
        if process.poll() is None:
            os.kill(process.pid, signal.SIGKILL)
            process.wait()
    assert not (run_dir / "metrics.json").exists()
    return checkpoint_step(run_dir)


def curve(run_dir: Path) -> list[dict]:
    return pq.read_table(run_dir / "learning_curve.parquet").to_pylist()


def without_wall_time(rows: list[dict]) -> list[dict]:
    return [{key: value for key, value in row.items() if key != "wall_s"} for row in rows]


def artifact(name: str, run_dir: Path) -> Path:
    return run_dir / _artifact_file(registry.get(name).artifact)


def same_run_metrics(metrics: dict) -> dict:
    """Metrics that do not depend on wall time, where the run went, or how often it was resumed."""
    ignored = {"wall_s", "env_steps_per_s", "resumed_from_step", "resumes"}
    return {key: value for key, value in metrics.items() if key not in ignored}


@pytest.mark.slow
@pytest.mark.parametrize("name", ["bc", "bcpi"])
def test_a_killed_deterministic_training_resumes_to_the_uninterrupted_result_bit_for_bit(name, tmp_path, tiny_bc_run):
    run_dir = tmp_path / "killed"
    step = kill_at_the_checkpoint(name, run_dir, tiny_bc_run, tmp_path / "child.log")
    assert step == HALF[name]
    metrics = registry.get(name).train(training_job(name, run_dir, tiny_bc_run))
    reference = registry.get(name).train(training_job(name, tmp_path / "uninterrupted", tiny_bc_run))

    assert (metrics["resumed_from_step"], metrics["resumes"]) == (step, 1)
    assert reference["resumed_from_step"] is None and reference["resumes"] == 0
    assert artifact(name, run_dir).read_bytes() == artifact(name, tmp_path / "uninterrupted").read_bytes()
    assert without_wall_time(curve(run_dir)) == without_wall_time(curve(tmp_path / "uninterrupted"))
    assert same_run_metrics(metrics) == same_run_metrics(reference)
    assert published_directory(run_dir / CHECKPOINT_DIR) is None


@pytest.mark.slow
@pytest.mark.parametrize("name", ["dqn", "ppo"])
def test_a_killed_sb3_training_resumes_with_its_budget_exact_and_its_curve_continuous(name, tmp_path, tiny_bc_run):
    run_dir = tmp_path / "killed"
    step = kill_at_the_checkpoint(name, run_dir, tiny_bc_run, tmp_path / "child.log")
    assert step == BUDGET // 2
    progress = []
    metrics = registry.get(name).train(training_job(name, run_dir, tiny_bc_run, progress.append))

    assert (metrics["resumed_from_step"], metrics["resumes"]) == (step, 1)
    assert metrics["env_steps"] == metrics["timesteps"] == BUDGET
    assert [row["timesteps"] for row in curve(run_dir)] == list(range(EVAL_FREQ, BUDGET + 1, EVAL_FREQ))
    assert progress[0]["timesteps"] == step
    assert [u["timesteps"] for u in progress] == sorted(u["timesteps"] for u in progress)
    assert published_directory(run_dir / CHECKPOINT_DIR) is None
    load_agent(run_dir, name).predict(np.zeros(33, dtype=np.float32))


class Interrupted(Exception):
    """Raised from the progress callback: a crash just after a checkpoint, in-process."""


def interrupt_after_the_checkpoint(run_dir: Path):
    def interrupt(update: dict) -> None:
        step = checkpoint_step(run_dir)
        if step is not None and update.get("timesteps", 0) > step:
            raise Interrupted(step)

    return interrupt


def sb3_summary(model) -> dict:
    """The state a resumed SB3 model must have kept: counters, exploration, networks,
    optimiser, replay buffer, the demonstration sampler and the generators."""
    summary = {
        name: getattr(model, name)
        for name in ("num_timesteps", "_episode_num", "_n_updates", "_n_calls", "exploration_rate")
        if hasattr(model, name)
    }
    summary["progress_remaining"] = model._current_progress_remaining
    summary["parameters"] = {k: v.clone() for k, v in model.policy.state_dict().items()}
    optimizer = model.policy.optimizer.state_dict()["state"]
    summary["optimizer"] = [value.clone() for state in optimizer.values() for value in state.values()]
    summary["numpy"] = np.random.get_state()[1].copy()
    summary["torch"] = torch.get_rng_state().clone()
    summary["action_space"] = model.action_space.np_random.bit_generator.state
    if hasattr(model, "replay_buffer"):
        buffer = model.replay_buffer
        summary["replay"] = (buffer.pos, buffer.full, buffer.observations[: buffer.pos].copy())
    if hasattr(model, "demo_buffer"):
        summary["demo_rng"] = model.demo_buffer._rng.bit_generator.state
    return summary


def assert_same_summary(before: dict, after: dict) -> None:
    assert before.keys() == after.keys()
    for key in before:
        first, second = before[key], after[key]
        if key == "parameters":
            assert all(torch.equal(first[k], second[k]) for k in first), key
        elif key == "optimizer":
            assert len(first) == len(second) and all(torch.equal(a, b) for a, b in zip(first, second, strict=True))
        elif key == "replay":
            assert first[:2] == second[:2] and np.array_equal(first[2], second[2]), key
        elif isinstance(first, (np.ndarray, torch.Tensor)):
            assert np.array_equal(np.asarray(first), np.asarray(second)), key
        else:
            assert first == second, key


class Probe:
    """Records sb3_summary at a checkpoint (the rollout start where one was just written) and
    at the start of a resumed learn()."""

    def __init__(self) -> None:
        self.at_checkpoint, self.at_resume, self.model = None, None, None

    def install(self, monkeypatch) -> None:
        state, restore, restore_random = (
            sb3.SB3Adapter.checkpoint_state,
            sb3.restore_sb3,
            Checkpoints.restore_random_state,
        )

        def saving(adapter):
            self.at_checkpoint = sb3_summary(adapter.model)  # what the checkpoint is written from
            return state(adapter)

        def restoring(model, resumed, callbacks):
            restore(model, resumed, callbacks)
            self.model = model

        def restoring_random(checkpoints):
            restore_random(checkpoints)  # the lifecycle's last step before learn()
            self.at_resume = sb3_summary(self.model)

        monkeypatch.setattr(sb3.SB3Adapter, "checkpoint_state", saving)
        monkeypatch.setattr(sb3, "restore_sb3", restoring)
        monkeypatch.setattr(Checkpoints, "restore_random_state", restoring_random)


def test_dqfd_resumes_with_its_buffers_generators_and_schedule_and_without_pretraining_again(
    tmp_path, tiny_bc_run, monkeypatch
):
    probe = Probe()
    probe.install(monkeypatch)
    run_dir = tmp_path / "dqfd"
    with pytest.raises(Interrupted):
        registry.get("dqfd").train(training_job("dqfd", run_dir, tiny_bc_run, interrupt_after_the_checkpoint(run_dir)))
    first_record = json.loads((run_dir / CHECKPOINT_DIR / "checkpoint.json").read_text())["extra"]
    pretraining = []
    monkeypatch.setattr("workloads.learners.sb3.demo_dqn.DemoDQN.pretrain", lambda *a, **k: pretraining.append(a))
    metrics = registry.get("dqfd").train(training_job("dqfd", run_dir, tiny_bc_run))

    assert probe.at_checkpoint["num_timesteps"] == BUDGET // 2 == metrics["resumed_from_step"]
    assert_same_summary(probe.at_checkpoint, probe.at_resume)
    assert pretraining == []
    assert metrics["pretrain_final_losses"] == first_record["pretrain_final_losses"]
    assert metrics["env_steps"] == BUDGET


def test_ppobc_kl_resumes_with_its_kl_schedule_continuing(tmp_path, tiny_bc_run, monkeypatch):
    probe = Probe()
    probe.install(monkeypatch)
    decays = []

    class RecordedDecay(ppo_kl.DecayKLCoefficient):
        def __init__(self, *args) -> None:
            super().__init__(*args)
            decays.append(self)

    monkeypatch.setattr(ppo_kl, "DecayKLCoefficient", RecordedDecay)
    run_dir = tmp_path / "ppobc_kl"
    with pytest.raises(Interrupted):
        ppo_kl.train_ppobc_kl(training_job("ppobc_kl", run_dir, tiny_bc_run, interrupt_after_the_checkpoint(run_dir)))
    metrics = ppo_kl.train_ppobc_kl(training_job("ppobc_kl", run_dir, tiny_bc_run))

    assert metrics["resumed_from_step"] == BUDGET // 2
    assert_same_summary(probe.at_checkpoint, probe.at_resume)
    rollout = TINY.train.ppo.n_steps
    kl = settings_for("ppobc_kl").ppo_kl
    steps = range(0, BUDGET + 1, rollout)
    expected = [(s, ppo_kl.kl_coefficient(kl.kl_coef, kl.kl_decay_fraction, s / BUDGET)) for s in steps]
    assert decays[-1].history == expected
    assert decays[-1].model.policy._reference, "the frozen BC reference is rebuilt on resume"


def as_written_before_the_move(archive: Path, value: str, old_class: str) -> None:
    """Rewrite the serialised `value` of a stable-baselines3 archive as a reference to
    `old_class` ("module:name"), a module this version no longer has: what an archive of a run
    killed before workloads/learners/ moved into folders holds (workloads.learners.ppo_kl)."""
    module, name = old_class.split(":")
    with zipfile.ZipFile(archive) as read:
        members = {member: read.read(member) for member in read.namelist()}
    data = json.loads(members["data"])
    data[value][":serialized:"] = base64.b64encode(f"c{module}\n{name}\n.".encode()).decode()
    members["data"] = json.dumps(data).encode()
    with zipfile.ZipFile(archive, "w") as write:
        for member, content in members.items():
            write.writestr(member, content)


@pytest.mark.parametrize(
    ("name", "value", "old_class"),
    [
        ("ppobc_kl", "policy_class", "workloads.learners.ppo_kl:KLToBCPolicy"),
        ("dqfd", "demo_settings", "workloads.learners.demo_dqn_settings:DemoDQNSettings"),
    ],
)
def test_a_killed_run_whose_archives_name_a_module_that_has_moved_since_resumes(
    name, value, old_class, tmp_path, tiny_bc_run
):
    from stable_baselines3.common.save_util import load_from_zip_file

    run_dir = tmp_path / name
    with pytest.raises(Interrupted):
        registry.get(name).train(training_job(name, run_dir, tiny_bc_run, interrupt_after_the_checkpoint(run_dir)))
    checkpoint = published_directory(run_dir / CHECKPOINT_DIR)
    archives = [checkpoint / "model.zip", *checkpoint.glob("best_model.zip"), *run_dir.glob("best_model.zip")]
    for archive in archives:
        as_written_before_the_move(archive, value, old_class)
    with pytest.raises(ModuleNotFoundError):
        load_from_zip_file(checkpoint / "model.zip", device="cpu")

    metrics = registry.get(name).train(training_job(name, run_dir, tiny_bc_run))

    assert metrics["resumed_from_step"] == BUDGET // 2 and metrics["env_steps"] == BUDGET
    assert load_agent(run_dir, expected_learner=name).predict(np.zeros(33, dtype=np.float32))[0] in (0, 1)


def test_a_half_written_checkpoint_is_ignored(tmp_path, tiny_bc_run):
    run_dir = tmp_path / "bcpi"
    partial = run_dir / ".checkpoint.partial"
    partial.mkdir(parents=True)
    (partial / "checkpoint.json").write_text('{"step": 10300, "form')
    assert checkpoint_step(run_dir) is None
    metrics = registry.get("bcpi").train(training_job("bcpi", run_dir, tiny_bc_run))
    assert metrics["resumed_from_step"] is None and metrics["simulator_steps"] == BUDGETS["bcpi"]
    assert not partial.exists()


def test_a_checkpoint_without_its_manifest_is_ignored_with_a_warning(tmp_path, tiny_bc_run):
    run_dir = tmp_path / "bc"
    (run_dir / CHECKPOINT_DIR).mkdir(parents=True)
    (run_dir / CHECKPOINT_DIR / "state.pt").write_bytes(b"")
    with pytest.warns(UserWarning, match="unreadable"):
        checkpoints = Checkpoints(training_job("bc", run_dir, tiny_bc_run), "bc")
    assert checkpoints.resumed is None and published_directory(run_dir / CHECKPOINT_DIR) is None


def test_a_checkpoint_of_another_training_is_not_resumed(tmp_path, tiny_bc_run):
    run_dir = tmp_path / "bcpi"
    with pytest.raises(Interrupted):
        registry.get("bcpi").train(training_job("bcpi", run_dir, tiny_bc_run, interrupt_after_the_checkpoint(run_dir)))
    other = replace(settings_for("bcpi"), seed=1)
    with pytest.warns(UserWarning, match="another training"):
        metrics = registry.get("bcpi").train(training_job("bcpi", run_dir, tiny_bc_run, settings=other))
    assert metrics["resumed_from_step"] is None


def test_checkpoint_every_changes_neither_the_result_nor_which_checkpoint_resumes(tmp_path, tiny_bc_run):
    never = replace(settings_for("bcpi"), checkpoint_every=0)
    checkpointing = tmp_path / "checkpointing"
    checkpointed = registry.get("bcpi").train(training_job("bcpi", checkpointing, tiny_bc_run))
    reference = registry.get("bcpi").train(training_job("bcpi", tmp_path / "never", tiny_bc_run, settings=never))
    assert same_run_metrics(checkpointed) == same_run_metrics(reference)
    assert artifact("bcpi", checkpointing).read_bytes() == artifact("bcpi", tmp_path / "never").read_bytes()
    assert without_wall_time(curve(checkpointing)) == without_wall_time(curve(tmp_path / "never"))

    killed = tmp_path / "killed"
    with pytest.raises(Interrupted):
        registry.get("bcpi").train(training_job("bcpi", killed, tiny_bc_run, interrupt_after_the_checkpoint(killed)))
    metrics = registry.get("bcpi").train(training_job("bcpi", killed, tiny_bc_run, settings=never))
    assert metrics["resumed_from_step"] == HALF["bcpi"]


def test_a_run_killed_between_the_renames_resumes_from_the_previous_checkpoint(tmp_path):
    target = tmp_path / CHECKPOINT_DIR
    publish_directory(target, lambda d: (d / "step").write_text("1"))
    target.rename(tmp_path / ".checkpoint.previous")  # what a kill between the two renames leaves
    (tmp_path / ".checkpoint.partial").mkdir()
    assert (published_directory(target) / "step").read_text() == "1"
    publish_directory(target, lambda d: (d / "step").write_text("2"))
    assert (published_directory(target) / "step").read_text() == "2"
    assert sorted(p.name for p in tmp_path.iterdir()) == [CHECKPOINT_DIR]


def test_checkpoint_every_is_validated_and_read_from_yaml(tmp_path):
    config = tmp_path / "every.yaml"
    config.write_text("train:\n  checkpoint_every: 50000\n")
    assert load_config([REPO / "configs/quick.yaml", config]).train.checkpoint_every == 50_000
    config.write_text("train:\n  checkpoint_every: -1\n")
    with pytest.raises(UserError, match="train.checkpoint_every"):
        load_config([REPO / "configs/quick.yaml", config])
    assert TrainSettings(checkpoint_every=0).checkpoint_every == 0
