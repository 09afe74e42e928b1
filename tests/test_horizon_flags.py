"""The published code's episode-end flags, reproducible for the DQNRB question: the horizon as a
termination in DQN's online transitions and in the preloaded demonstrations."""

from dataclasses import replace

import numpy as np
import pytest

from orchestrator.config import load_config
from orchestrator.train_runs import load_demonstrations
from workloads.learners.sb3.dqn_ppo import DQNSettings, preload_replay_buffer, sb3_model
from workloads.learners.shared.training_job import TrainingJob

TINY = load_config(["configs/quick.yaml", "tests/tiny.yaml"])


def dqn(tmp_path, horizon_as_termination: bool):
    settings = replace(TINY.train, dqn=replace(TINY.train.dqn, horizon_as_termination=horizon_as_termination))
    job = TrainingJob(tmp_path, settings, TINY.train_seeds, TINY.eval_seeds)
    return sb3_model(job, "DQN")


@pytest.mark.parametrize("as_termination", [False, True])
def test_preloaded_demonstrations_end_as_the_flag_says(tmp_path, tiny_bc_run, as_termination):
    demonstrations = load_demonstrations(TINY, str(tiny_bc_run / "demos"))[0]
    model = dqn(tmp_path, as_termination)
    n = preload_replay_buffer(model, demonstrations, as_termination)
    buffer = model.replay_buffer
    terminal = buffer.dones[:n, 0] * (1 - buffer.timeouts[:n, 0])  # what stops SB3's bootstrap
    episodes = len(set(demonstrations.seed.tolist()))
    assert buffer.dones[:n, 0].sum() == episodes
    assert terminal.sum() == (episodes if as_termination else 0)
    np.testing.assert_array_equal(terminal.astype(bool), demonstrations.truncated & as_termination)


@pytest.mark.parametrize("as_termination", [False, True])
def test_online_episodes_end_as_the_flag_says(tmp_path, as_termination):
    env = dqn(tmp_path, as_termination).get_env()
    env.reset()
    for _ in range(99):
        _, _, dones, infos = env.step(np.array([0]))
        assert not dones[0]
    _, _, dones, infos = env.step(np.array([0]))
    assert dones[0]
    # SB3's VecEnv marks a truncation with TimeLimit.truncated; a termination has none.
    assert infos[0].get("TimeLimit.truncated", False) is (not as_termination)


def test_the_flag_is_a_dqn_setting_off_by_default_and_not_tuned(tmp_path):
    (tmp_path / "flags.yaml").write_text("train:\n  dqn:\n    horizon_as_termination: true\n")
    assert DQNSettings().horizon_as_termination is False
    assert load_config(["configs/quick.yaml", str(tmp_path / "flags.yaml")]).train.dqn.horizon_as_termination
    assert "horizon_as_termination" not in DQNSettings().sb3_kwargs()
