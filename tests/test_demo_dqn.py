"""dqn_sym and dqfd: demonstrations kept apart, mixed into every batch, dqfd's losses at work."""

from dataclasses import replace

import numpy as np
import pytest
import torch

import envs
from orchestrator.config import load_config
from orchestrator.demo_sweep import generate
from orchestrator.store import DemoStore
from orchestrator.train_runs import load_demonstrations
from workloads.demos import Transitions
from workloads.learners import registry
from workloads.learners.sb3.demo_dqn import DemoDQN, DemoDQNSettings, n_step_targets
from workloads.learners.shared.loading import load_agent
from workloads.learners.shared.training_job import TrainingJob

TINY = load_config(["configs/quick.yaml", "tests/tiny.yaml"])


@pytest.fixture(scope="module")
def demonstrations(tmp_path_factory):
    location = str(tmp_path_factory.mktemp("demo-dqn") / "demos")
    generate(TINY, DemoStore(location, create=True), use_ray=False, progress=False)
    return load_demonstrations(TINY, location)[0]


def model(demonstrations, dqfd: bool, **kwargs) -> DemoDQN:
    return DemoDQN(
        "MlpPolicy",
        envs.SortingPlantEnv(seed_pool=[20000, 20001]),
        demonstrations=demonstrations,
        demo=DemoDQNSettings(),
        dqfd=dqfd,
        device="cpu",
        seed=0,
        **kwargs,
    )


def test_n_step_targets_stop_at_the_episode_end():
    obs = np.arange(3 * 33, dtype=np.float32).reshape(3, 33)
    demo = Transitions(
        step=np.arange(3),
        obs=obs,
        action=np.zeros(3, np.int8),
        reward=np.ones(3),
        next_obs=obs + 1,
        terminated=np.zeros(3, bool),
        truncated=np.array([False, False, True]),
    )
    returns, bootstrap, discounts = n_step_targets(demo, 0.5, 2)
    np.testing.assert_allclose(returns, [1.5, 1.5, 1.0])
    np.testing.assert_allclose(discounts, [0.25, 0.25, 0.5])  # the cut at the horizon still bootstraps
    np.testing.assert_array_equal(bootstrap, demo.next_obs[[1, 2, 2]])


@pytest.mark.slow
def test_margin_loss_pushes_demonstrated_actions_above_the_others(demonstrations):
    dqfd = model(demonstrations, dqfd=True, learning_rate=1e-3, target_update_interval=100)
    obs = torch.as_tensor(demonstrations.obs)
    actions = torch.as_tensor(demonstrations.action.astype(np.int64))

    def agreement_and_gap():
        with torch.no_grad():
            q = dqfd.q_net(obs)
        chosen = q.gather(1, actions[:, None]).squeeze(1)
        other = q.gather(1, (1 - actions)[:, None]).squeeze(1)
        return float((q.argmax(dim=1) == actions).float().mean()), float((chosen - other).mean())

    agreement_before, gap_before = agreement_and_gap()
    history = dqfd.pretrain(600)
    agreement_after, gap_after = agreement_and_gap()
    print(
        f"demo-action agreement {agreement_before:.2f} -> {agreement_after:.2f}, Q gap {gap_before:.3f} -> "
        f"{gap_after:.3f}, margin loss {history[0]['margin']:.3f} -> {history[-1]['margin']:.3f}"
    )
    assert agreement_after > agreement_before + 0.05
    assert gap_after > gap_before
    assert np.mean([h["margin"] for h in history[-50:]]) < np.mean([h["margin"] for h in history[:50]])


def test_demonstrations_survive_a_full_online_buffer(demonstrations):
    sym = model(demonstrations, dqfd=False, buffer_size=300, learning_starts=50)
    before = sym.demo_buffer.obs.clone()
    sym.learn(900)
    assert sym.replay_buffer.full  # online experience has wrapped around its 300 places
    assert len(sym.demo_buffer) == len(demonstrations)
    torch.testing.assert_close(sym.demo_buffer.obs, before, rtol=0, atol=0)


def test_every_batch_mixes_the_demonstration_share(demonstrations, monkeypatch):
    sym = model(demonstrations, dqfd=False, learning_starts=10, batch_size=32)
    sym.learn(40)
    drawn = []
    original = sym.demo_buffer.sample
    monkeypatch.setattr(sym.demo_buffer, "sample", lambda size: drawn.append(size) or original(size))
    online = []
    replay_sample = sym.replay_buffer.sample
    monkeypatch.setattr(sym.replay_buffer, "sample", lambda size, env=None: online.append(size) or replay_sample(size))
    sym.train(gradient_steps=3, batch_size=32)
    assert drawn == [16, 16, 16] and online == [16, 16, 16]


@pytest.mark.slow
@pytest.mark.parametrize("name", ["dqn_sym", "dqfd"])
def test_demo_dqn_learners_train_and_their_artifacts_load(name, tmp_path, demonstrations):
    settings = replace(TINY.train, demo_dqn=DemoDQNSettings(pretrain_steps=50))
    metrics = registry.get(name).train(
        TrainingJob(
            run_dir=tmp_path / name,
            settings=settings,
            train_seeds=TINY.train_seeds,
            eval_seeds=TINY.eval_seeds,
            demonstrations=demonstrations,
        )
    )
    assert metrics["demonstration_transitions"] == len(demonstrations)
    assert ("pretrain_steps" in metrics) == (name == "dqfd")
    agent = load_agent(tmp_path / name, expected_learner=name)
    assert agent.predict(np.zeros(33))[0] in (0, 1)
