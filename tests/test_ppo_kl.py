"""ppobc_kl: PPO from BC with a KL penalty towards BC that decays as configured."""

from dataclasses import replace

import numpy as np
import pytest
import torch
from stable_baselines3 import PPO

import envs
from orchestrator.config import load_config
from workloads.learners.sb3.dqn_ppo import PPOSettings, copy_bc_into_ppo
from workloads.learners.sb3.ppo_kl import (
    DecayKLCoefficient,
    KLToBCPolicy,
    PPOKLSettings,
    kl_coefficient,
    train_ppobc_kl,
)
from workloads.learners.shared.loading import load_agent, load_bc_state
from workloads.learners.shared.training_job import TrainingJob
from workloads.learners.torch_only.bc import bc_policy_for

TINY = load_config(["configs/quick.yaml", "tests/tiny.yaml"])


@pytest.fixture()
def bc_run(tiny_bc_run):
    return tiny_bc_run / "models"


def test_kl_coefficient_falls_linearly_to_zero():
    assert [kl_coefficient(2.0, 0.5, p) for p in (0.0, 0.25, 0.5, 0.9)] == [2.0, 1.0, 0.0, 0.0]
    assert kl_coefficient(2.0, 0.0, 0.0) == 0.0


def kl_model(bc_run, kl_coef: float, learning_rate: float = 3e-3):
    env = envs.SortingPlantEnv(seed_pool=list(TINY.train_seeds)[:20])
    settings = PPOSettings(n_steps=200, batch_size=50, n_epochs=4, learning_rate=learning_rate)
    model = PPO(KLToBCPolicy, env, device="cpu", seed=0, **settings.sb3_kwargs())
    state = load_bc_state(bc_run / "bc")
    copy_bc_into_ppo(state, model.policy)
    reference = bc_policy_for(env, 0)
    reference.load_state_dict(state)
    model.policy.set_reference(reference, settings.ent_coef)
    return model, DecayKLCoefficient(kl_coef, 0.5, 1600)


def mean_kl(model) -> float:
    obs = torch.as_tensor(envs.simulate(30001, np.zeros((1, 100), int), observations=True).observations[0])
    with torch.no_grad():
        return float(model.policy.kl_to_reference(obs).mean())


def test_the_kl_term_decays_as_configured(bc_run):
    model, decay = kl_model(bc_run, kl_coef=1.0)
    model.learn(1600, callback=decay)
    steps, betas = zip(*decay.history, strict=True)
    expected = [kl_coefficient(1.0, 0.5, s / 1600) for s in steps]
    np.testing.assert_allclose(betas, expected)
    assert betas[0] == 1.0 and betas[-1] == 0.0 and list(betas) == sorted(betas, reverse=True)


@pytest.mark.slow
def test_the_penalty_keeps_the_policy_near_bc(bc_run):
    free, _ = kl_model(bc_run, kl_coef=0.0)
    free.learn(800)
    held, decay = kl_model(bc_run, kl_coef=20.0)
    decay.decay_fraction = 1.0
    held.learn(800, callback=decay)
    assert mean_kl(held) < mean_kl(free)


def test_ppobc_kl_trains_from_a_bc_run_and_its_artifact_loads(bc_run, tmp_path):
    settings = replace(TINY.train, ppo_kl=PPOKLSettings(kl_coef=0.5, kl_decay_fraction=0.5))
    metrics = train_ppobc_kl(
        TrainingJob(
            run_dir=tmp_path / "ppobc_kl",
            settings=settings,
            train_seeds=TINY.train_seeds,
            eval_seeds=TINY.eval_seeds,
            bc_policy=bc_run / "bc",
        )
    )
    assert metrics["kl_coef"] == 0.5 and metrics["warm_start_parameters"] == 12
    agent = load_agent(tmp_path / "ppobc_kl", expected_learner="ppobc_kl")
    assert agent.predict(np.zeros(33))[0] in (0, 1)
