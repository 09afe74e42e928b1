"""PPO compiled in JAX (workloads/learners/compiled/ppo.py) against stable-baselines3 2.2's PPO.

What is SB3's is checked against SB3 itself: GAE against RolloutBuffer, the networks and
their initialisation against a freshly built ActorCriticPolicy, the gradient steps against
PPO.train on the same rollout, the budget and evaluation schedule against PPO.learn. The
compiled training is checked as a program: chunks and resumes are bit for bit one long
training, seeds decide everything, evaluation equals the numba core's replay, and a short
training on the plant learns. One small trainer is compiled for the module.
"""

import dataclasses

import gymnasium as gym
import jax
import jax.numpy as jnp
import numpy as np
import pytest
import torch

import envs
from workloads.learners.compiled import arrays as jax_arrays
from workloads.learners.compiled import ppo as jax_ppo
from workloads.learners.sb3.dqn_ppo_settings import PPOSettings

SMALL = {"n_steps": 128, "batch_size": 32, "n_epochs": 2, "learning_rate": 1e-3}
TRAIN_SEEDS = list(range(100, 140))
EVAL_SEEDS = list(range(20000, 20008))


@pytest.fixture(scope="module")
def trainer():
    return jax_ppo.make_train(SMALL, TRAIN_SEEDS, EVAL_SEEDS, budget=20_000)


def arrays(state) -> dict:
    return jax_arrays.state_arrays(state)


def assert_same_bits(a: dict, b: dict) -> None:
    assert a.keys() == b.keys()
    for name in a:
        assert a[name].tobytes() == b[name].tobytes(), f"{name} differs"


def sb3_ppo(**kwargs):
    from stable_baselines3 import PPO

    settings = PPOSettings(**kwargs)
    return PPO("MlpPolicy", envs.SortingPlantEnv(), seed=0, device="cpu", verbose=0, **settings.sb3_kwargs())


def observations(n: int, seed: int = 0) -> np.ndarray:
    """Observations of a random policy on a few scenarios (the core's, float32)."""
    actions = np.random.default_rng(seed).integers(0, 2, (4, 100))
    rollouts = [envs.simulate(s, actions[i], observations=True).observations[0] for i, s in enumerate([1, 2, 3, 4])]
    return np.concatenate(rollouts)[:n]


# The program: chunks, resumes and seeds.


def test_chunks_of_updates_equal_one_long_training_bit_for_bit(trainer):
    start = trainer.init_state(7)
    long, _ = trainer.train_chunk(start, 5)
    state, _ = trainer.train_chunk(start, 2)
    state, _ = trainer.train_chunk(state, 1)
    state, _ = trainer.train_chunk(state, 2)
    assert int(state.updates) == 5
    assert_same_bits(arrays(long), arrays(state))


def test_a_saved_state_resumes_bit_for_bit_and_loads_without_pickle(trainer, tmp_path):
    start = trainer.init_state(7)
    long, _ = trainer.train_chunk(start, 4)
    half, _ = trainer.train_chunk(start, 2)
    jax_arrays.save_state(tmp_path / "state.npz", half)
    with np.load(tmp_path / "state.npz", allow_pickle=False) as stored:
        assert all(stored[name].dtype != object for name in stored.files)
    resumed = trainer.load_state(tmp_path / "state.npz", trainer.init_state(0))
    assert_same_bits(arrays(half), arrays(resumed))
    resumed, _ = trainer.train_chunk(resumed, 2)
    assert_same_bits(arrays(long), arrays(resumed))


def test_a_state_of_other_settings_is_refused(trainer, tmp_path):
    jax_arrays.save_state(tmp_path / "state.npz", trainer.init_state(0))
    template = trainer.init_state(0)
    first = {"kernel": jnp.zeros((33, 64)), "bias": jnp.zeros(64)}
    wider = template._replace(params={**template.params, "pi": [first, *template.params["pi"][1:]]})
    with pytest.raises(ValueError, match=r"'params/pi/0/bias' is float32\[32\], expected float32\[64\]"):
        trainer.load_state(tmp_path / "state.npz", wider)


def test_the_same_seed_gives_the_same_training_and_another_seed_another(trainer):
    first, _ = trainer.train_chunk(trainer.init_state(3), 2)
    again, _ = trainer.train_chunk(trainer.init_state(3), 2)
    other, _ = trainer.train_chunk(trainer.init_state(4), 2)
    assert_same_bits(arrays(first), arrays(again))
    assert arrays(first)["params/action/kernel"].tobytes() != arrays(other)["params/action/kernel"].tobytes()


# SB3's semantics.


def test_gae_of_a_hand_worked_rollout_equals_sb3s_rollout_buffer():
    from stable_baselines3.common.buffers import RolloutBuffer

    gamma, lam = 0.9, 0.8
    rewards = np.array([1.0, -2.0, 0.5], np.float32)
    values = np.array([0.3, -0.1, 0.7], np.float32)
    dones = np.array([False, True, False])  # the episode ends at step 1; step 2 starts a new one
    last_value = np.float32(0.25)
    # By hand, backwards: step 2 bootstraps on last_value, step 1 is terminal, step 0 on V(s1).
    a2 = 0.5 + gamma * 0.25 - 0.7
    a1 = -2.0 - (-0.1)
    a0 = (1.0 + gamma * -0.1 - 0.3) + gamma * lam * a1
    buffer = RolloutBuffer(3, envs.SortingPlantEnv().observation_space, gym.spaces.Discrete(2), "cpu", lam, gamma)
    episode_starts = [True, False, True]  # SB3 stores the previous step's done
    for t in range(3):
        buffer.add(
            np.zeros((1, 33), np.float32),
            np.array([[0]]),
            rewards[t : t + 1],
            np.array([episode_starts[t]]),
            torch.tensor(values[t : t + 1]),
            torch.tensor([0.0]),
        )
    buffer.compute_returns_and_advantage(torch.tensor([[last_value]]), np.array([dones[-1]]))
    advantages, returns = jax_ppo.compute_gae(
        jnp.asarray(rewards), jnp.asarray(values), jnp.asarray(dones), last_value, gamma, lam
    )
    np.testing.assert_allclose(np.asarray(advantages), [a0, a1, a2], atol=1e-6)
    np.testing.assert_allclose(np.asarray(advantages), buffer.advantages[:, 0], atol=1e-6)
    np.testing.assert_allclose(np.asarray(returns), buffer.returns[:, 0], atol=1e-6)


def test_a_truncated_step_bootstraps_on_the_value_of_its_terminal_observation(trainer):
    state = trainer.init_state(1)
    rollout, rewards, _, _ = jax.tree.map(np.asarray, trainer.rollout(state))
    cut = np.flatnonzero(rollout.done)
    assert cut.tolist() == [99] and rollout.truncated[99]  # episodes of 100 steps, cut by the time limit
    terminal_value = np.asarray(jax_ppo.value_of(state.params, jnp.asarray(rollout.next_obs[99])))
    assert rewards[99] == pytest.approx(rollout.reward[99] + 0.99 * terminal_value, abs=1e-6)
    np.testing.assert_array_equal(np.delete(rewards, 99), np.delete(rollout.reward, 99))
    # After the cut the rollout goes on from a reset plant: the first observation of any episode.
    np.testing.assert_array_equal(rollout.obs[100], rollout.obs[0])


def test_a_termination_does_not_bootstrap():
    terminating = jax_ppo.make_train(SMALL, TRAIN_SEEDS, EVAL_SEEDS, 20_000, horizon_as_termination=True)
    rollout, rewards, _, _ = jax.tree.map(np.asarray, terminating.rollout(terminating.init_state(1)))
    assert np.flatnonzero(rollout.done).tolist() == [99] and not rollout.truncated.any()
    np.testing.assert_array_equal(rewards, rollout.reward)


def test_initial_networks_have_sb3s_shapes_and_orthogonal_gains():
    policy = sb3_ppo().policy
    ours = jax_ppo.init_params(jax.random.PRNGKey(0), (32, 32), (32, 32))
    layers = {
        "mlp_extractor.policy_net.0": ours["pi"][0],
        "mlp_extractor.policy_net.2": ours["pi"][1],
        "mlp_extractor.value_net.0": ours["vf"][0],
        "mlp_extractor.value_net.2": ours["vf"][1],
        "action_net": ours["action"],
        "value_net": ours["value"],
    }
    theirs = policy.state_dict()
    assert set(theirs) == {f"{name}.{kind}" for name in layers for kind in ("weight", "bias")}
    for name, layer in layers.items():
        weight = theirs[f"{name}.weight"].numpy()
        assert np.asarray(layer["kernel"]).T.shape == weight.shape
        # Orthogonal with gain g: every singular value is g (sqrt(2), 0.01 for actions, 1 for values).
        np.testing.assert_allclose(
            np.linalg.svd(np.asarray(layer["kernel"]), compute_uv=False),
            np.linalg.svd(weight, compute_uv=False),
            rtol=1e-5,
            err_msg=name,
        )
        assert not np.asarray(layer["bias"]).any() and not theirs[f"{name}.bias"].numpy().any()
    gains = {name: np.linalg.svd(np.asarray(layer["kernel"]), compute_uv=False) for name, layer in layers.items()}
    np.testing.assert_allclose(gains["mlp_extractor.policy_net.0"], np.sqrt(2), rtol=1e-5)
    np.testing.assert_allclose(gains["action_net"], 0.01, rtol=1e-5)
    np.testing.assert_allclose(gains["value_net"], 1.0, rtol=1e-5)


def test_the_networks_compute_sb3s_probabilities_values_and_deterministic_actions():
    policy = sb3_ppo().policy
    params = jax_ppo.params_from_state_dict(policy.state_dict(), (32, 32), (32, 32))
    obs = observations(200)
    with torch.no_grad():
        values, log_probs, entropy = policy.evaluate_actions(
            torch.as_tensor(obs), torch.ones(len(obs), dtype=torch.long)
        )
        probabilities = policy.get_distribution(torch.as_tensor(obs)).distribution.probs.numpy()
    actions, _ = policy.predict(obs, deterministic=True)
    np.testing.assert_allclose(np.asarray(jax_ppo.action_probabilities(params, obs)), probabilities, atol=1e-6)
    np.testing.assert_allclose(np.asarray(jax_ppo.value_of(params, obs)), values.numpy()[:, 0], atol=1e-5)
    np.testing.assert_array_equal(np.asarray(jax_ppo.act(params, obs)), actions)


def test_gradient_steps_equal_sb3s_ppo_train_on_the_same_rollout():
    """Three epochs of one whole-rollout minibatch (so SB3's shuffle only reorders it), with
    the losses' every term active: clipping, entropy, value loss, gradient clipping."""
    n = 64
    model = sb3_ppo(n_steps=n, batch_size=n, n_epochs=3, learning_rate=3e-3)
    from stable_baselines3.common.logger import configure

    model.set_logger(configure(None, []))
    params = jax_ppo.params_from_state_dict(model.policy.state_dict(), (32, 32), (32, 32))
    rng = np.random.default_rng(0)
    obs = observations(n, seed=1)
    actions = rng.integers(0, 2, n)
    with torch.no_grad():
        values, log_probs, _ = model.policy.evaluate_actions(torch.as_tensor(obs), torch.as_tensor(actions))
    old_log_probs = log_probs.numpy() + rng.normal(0, 0.3, n).astype(np.float32)  # ratios beyond the clip range
    advantages = rng.normal(1.0, 2.0, n).astype(np.float32)
    returns = (values.numpy()[:, 0] + rng.normal(0, 5.0, n)).astype(np.float32)
    buffer = model.rollout_buffer
    buffer.observations[:, 0] = obs
    buffer.actions[:, 0, 0] = actions
    buffer.values[:, 0] = values.numpy()[:, 0]
    buffer.log_probs[:, 0] = old_log_probs
    buffer.advantages[:, 0] = advantages
    buffer.returns[:, 0] = returns
    buffer.full, buffer.pos = True, n
    model.train()

    config = jax_ppo.PPOConfig.from_settings({**SMALL, "n_steps": n, "batch_size": n, "learning_rate": 3e-3})
    batch = jax_ppo.Minibatch(
        *(jnp.asarray(x) for x in (obs, actions, values.numpy()[:, 0], old_log_probs, advantages, returns))
    )
    opt_state = jax_ppo._optimizer(config).init(params)
    step = jax.jit(jax_ppo.minibatch_update, static_argnums=4)
    clipped = False
    for _ in range(3):
        params, opt_state, stats, going = step(params, opt_state, batch, jnp.ones(n), config)
        clipped |= float(stats["clip_fraction"]) > 0
        assert bool(going)
    assert clipped
    theirs = jax_ppo.params_from_state_dict(model.policy.state_dict(), (32, 32), (32, 32))
    for (path, ours_leaf), their_leaf in zip(
        jax.tree_util.tree_flatten_with_path(params)[0], jax.tree.leaves(theirs), strict=True
    ):
        np.testing.assert_allclose(np.asarray(ours_leaf), np.asarray(their_leaf), atol=2e-6, err_msg=str(path))


def test_a_last_shorter_minibatch_has_the_loss_of_the_samples_it_holds():
    """SB3's RolloutBuffer.get yields a shorter last minibatch when batch_size does not
    divide n_steps: padding masked out gives the loss of the real samples alone."""
    config = jax_ppo.PPOConfig.from_settings({"n_steps": 10, "batch_size": 4})
    params = jax_ppo.init_params(jax.random.PRNGKey(2), (32, 32), (32, 32))
    rng = np.random.default_rng(3)
    obs = observations(4, seed=2)
    batch = jax_ppo.Minibatch(
        jnp.asarray(obs),
        jnp.array([0, 1, 1, 0]),
        *(jnp.asarray(rng.normal(size=4).astype(np.float32)) for _ in range(4)),
    )
    two = jax.tree.map(lambda x: x[:2], batch)
    loss = jax.jit(jax_ppo.ppo_loss, static_argnums=3)
    padded, _ = loss(params, batch, jnp.array([1.0, 1.0, 0.0, 0.0]), config)
    alone, _ = loss(params, two, jnp.ones(2), config)
    assert float(padded) == pytest.approx(float(alone), rel=1e-6)


def test_target_kl_stops_before_the_step_that_would_exceed_it():
    """PPO.train checks approx_kl > 1.5 target_kl before the optimiser step and stops there."""
    params = jax_ppo.init_params(jax.random.PRNGKey(2), (32, 32), (32, 32))
    config = jax_ppo.PPOConfig(target_kl=0.01)
    obs = jnp.asarray(observations(8, seed=3))
    actions = jnp.asarray(np.random.default_rng(4).integers(0, 2, 8))
    log_probs = jax.nn.log_softmax(jax_ppo.logits_and_value(params, obs)[0])[jnp.arange(8), actions]
    advantages = jnp.asarray(np.random.default_rng(5).normal(size=8).astype(np.float32))
    batch = jax_ppo.Minibatch(obs, actions, jnp.zeros(8), log_probs, advantages, jnp.zeros(8))
    opt_state = jax_ppo._optimizer(config).init(params)
    step = jax.jit(jax_ppo.minibatch_update, static_argnums=4)
    stepped, _, _, going = step(params, opt_state, batch, jnp.ones(8), config)  # ratio 1: approx_kl 0
    assert bool(going)
    assert not np.array_equal(np.asarray(stepped["action"]["kernel"]), np.asarray(params["action"]["kernel"]))
    far = batch._replace(old_log_probs=log_probs - 1.0)  # approx_kl = e - 2 > 1.5 * 0.01
    kept, kept_opt_state, stats, going = step(params, opt_state, far, jnp.ones(8), config)
    assert not bool(going) and float(stats["approx_kl"]) == pytest.approx(np.e - 2, rel=1e-5)
    assert_same_bits(jax_arrays.state_arrays(kept), jax_arrays.state_arrays(params))
    assert int(kept_opt_state[0].count) == 0


def test_the_budget_and_evaluation_schedule_are_sb3s():
    from stable_baselines3.common.callbacks import BaseCallback

    n_steps, budget, eval_freq = 64, 200, 50
    seen = []

    class Record(BaseCallback):
        def _on_step(self) -> bool:
            if self.num_timesteps % eval_freq == 0:
                seen.append((self.num_timesteps, self.model._n_updates // self.model.n_epochs))
            return True

    model = sb3_ppo(n_steps=n_steps, batch_size=32, n_epochs=1)
    model.learn(budget, callback=Record())
    ours = jax_ppo.make_train({"n_steps": n_steps, "batch_size": 32}, TRAIN_SEEDS, EVAL_SEEDS, budget)
    assert model.num_timesteps == ours.units * ours.steps_per_unit == 256
    assert seen == ours.evaluation_points(eval_freq)
    assert jax_arrays.total_units(100_000, 2048) == 49


def test_config_reads_every_ppo_setting():
    settings = PPOSettings(n_steps=512, batch_size=128, pi_arch=[16], ent_coef=0.0)
    config = jax_ppo.PPOConfig.from_settings(settings)
    for field in dataclasses.fields(PPOSettings):
        value = getattr(settings, field.name)
        assert getattr(config, field.name) == (tuple(value) if isinstance(value, list) else value), field.name
    assert (config.max_grad_norm, config.clip_range_vf, config.normalize_advantage, config.target_kl) == (
        0.5,
        None,
        True,
        None,
    )


# Evaluation and learning on the plant.


def test_evaluation_returns_equal_the_cores_replay_of_the_same_actions(trainer):
    # A trained policy: its deterministic actions follow the observations (an untrained one's are constant).
    params = trainer.train_chunk(trainer.init_state(5), trainer.units)[0].params
    actions = np.asarray(trainer.evaluate(params)[0])
    assert 0.1 < actions.mean() < 0.9
    core = jax_arrays.core_returns(EVAL_SEEDS, actions)
    np.testing.assert_allclose(trainer.eval_returns(params), core, rtol=0, atol=1e-9)
    # The episodes are the policy's on the core's observations: the same actions, step for step.
    for n, seed in enumerate(EVAL_SEEDS):
        seen = envs.simulate(seed, actions[n], observations=True).observations[0, :-1]
        np.testing.assert_array_equal(np.asarray(jax_ppo.act(params, seen)), actions[n])


def test_the_gymnasium_evaluation_of_the_agent_equals_the_compiled_one(trainer):
    from workloads.learners.shared.keep_best import evaluate

    params = trainer.train_chunk(trainer.init_state(5), trainer.units)[0].params
    agent = jax_ppo.JaxPolicyAgent(params)
    np.testing.assert_allclose(evaluate(agent, EVAL_SEEDS), trainer.eval_returns(params), rtol=0, atol=1e-9)


def test_a_short_training_beats_the_initial_policy_and_every_constant_one(trainer):
    state = trainer.init_state(0)
    before = trainer.eval_returns(state.params).mean()
    constant = max(jax_arrays.core_returns(EVAL_SEEDS, np.full((len(EVAL_SEEDS), 100), mode)).mean() for mode in (0, 1))
    state, metrics = trainer.train_chunk(state, trainer.units)
    assert int(state.updates) * trainer.steps_per_unit >= 20_000
    after = trainer.eval_returns(state.params).mean()
    assert after > max(before, constant) + 10, (before, constant, after)


# Warm start from BC (ppobc).


def test_a_warm_start_from_bc_has_bcs_action_probabilities(trainer):
    from workloads.learners.torch_only.bc import bc_policy_for

    bc = bc_policy_for(envs.SortingPlantEnv(), seed=3)
    params = jax_ppo.params_from_state_dict(bc.state_dict(), (32, 32), (32, 32))
    obs = observations(300)
    with torch.no_grad():
        probabilities = bc.get_distribution(torch.as_tensor(obs)).distribution.probs.numpy()
    np.testing.assert_allclose(np.asarray(jax_ppo.action_probabilities(params, obs)), probabilities, atol=1e-5)
    state = trainer.init_state(0, params=params)
    np.testing.assert_array_equal(
        jax_arrays.state_arrays(state)["params/pi/0/kernel"], np.asarray(params["pi"][0]["kernel"])
    )
    assert int(state.opt_state[0].count) == 0  # a fresh Adam, as ppobc's PPO has


def test_a_bc_state_of_another_shape_is_refused():
    from workloads.learners.torch_only.bc import bc_policy_for

    bc = bc_policy_for(envs.SortingPlantEnv(), seed=3)
    with pytest.raises(ValueError, match="mlp_extractor.policy_net.0.weight.*expected \\(64, 33\\)"):
        jax_ppo.params_from_state_dict(bc.state_dict(), (64, 64), (32, 32))


def test_a_value_network_of_another_width_than_bcs_keeps_ppos_own_start(trainer):
    """A tuned PPOBC may choose its value network's width: BC never trained its own (its
    loss reads no values), so PPO's initial value network is kept and BC's policy copied."""
    from workloads.learners.torch_only.bc import bc_policy_for

    bc = bc_policy_for(envs.SortingPlantEnv(), seed=3)
    with pytest.raises(ValueError, match="mlp_extractor.value_net.0.weight.*expected \\(64, 33\\)"):
        jax_ppo.params_from_state_dict(bc.state_dict(), (32, 32), (64, 64))
    wide = jax_ppo.make_train({**SMALL, "vf_arch": (64, 64)}, TRAIN_SEEDS, EVAL_SEEDS, budget=20_000)
    initial = wide.init_state(0).params
    params = jax_ppo.params_from_state_dict(bc.state_dict(), (32, 32), (64, 64), initial=initial)
    assert params["vf"] is initial["vf"] and params["value"] is initial["value"]
    obs = observations(50)
    with torch.no_grad():
        probabilities = bc.get_distribution(torch.as_tensor(obs)).distribution.probs.numpy()
    np.testing.assert_allclose(np.asarray(jax_ppo.action_probabilities(params, obs)), probabilities, atol=1e-5)
    same_width = jax_ppo.params_from_state_dict(
        bc.state_dict(), (32, 32), (32, 32), initial=trainer.init_state(0).params
    )
    np.testing.assert_array_equal(
        np.asarray(same_width["vf"][0]["kernel"]), bc.state_dict()["mlp_extractor.value_net.0.weight"].numpy().T
    )
