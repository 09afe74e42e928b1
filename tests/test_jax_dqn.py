"""DQN compiled in JAX (workloads/learners/compiled/dqn.py) against stable-baselines3 2.2's DQN.

What is SB3's is checked against SB3 itself: the exploration schedule against DQN.learn's
exploration_rate, the target copies against DQN._on_step, the start of training and the
budget and evaluation schedule against OffPolicyAlgorithm.learn, the network and its
initialisation against a freshly built DQNPolicy, the gradient steps against DQN.train on
the same batch, the stored transitions (truncation, termination, demonstrations) against
SB3's ReplayBuffer. The compiled training is checked as a program: chunks and resumes are
bit for bit one long training, seeds decide everything, evaluation equals the numba core's
replay, and a short training on the plant learns. Three small trainers are compiled for
the module.
"""

import dataclasses
import inspect
import types

import gymnasium as gym
import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest
import torch

import envs
from workloads.demos import Transitions
from workloads.learners.compiled import arrays as jax_arrays
from workloads.learners.compiled import dqn as jax_dqn
from workloads.learners.sb3.dqn_ppo_settings import DQNSettings

TRAIN_SEEDS = list(range(100, 140))
EVAL_SEEDS = list(range(20000, 20008))
SMALL = {
    "buffer_size": 5_000,
    "learning_starts": 500,
    "target_update_interval": 500,
    "exploration_fraction": 0.2,
    "learning_rate": 1e-3,
}
"""A learner of 20,000 steps: the paper's settings scaled down."""
# Compiled once each (op by op, every shape would compile its own small programs).
init_params = jax.jit(jax_dqn.init_params, static_argnums=1)
q_values = jax.jit(jax_dqn.q_values)
td_target = jax.jit(jax_dqn.td_target, static_argnums=2)
dqn_loss = jax.jit(jax_dqn.dqn_loss, static_argnums=3)
EAGER = {"buffer_size": 300, "learning_starts": 0, "target_update_interval": 10, "batch_size": 8}
"""Training from the first round, a target copy in the middle of every third round or so,
and a buffer that wraps within 400 steps."""


@pytest.fixture(scope="module")
def trainer():
    return jax_dqn.make_train(SMALL, TRAIN_SEEDS, EVAL_SEEDS, budget=20_000)


@pytest.fixture(scope="module")
def eager():
    return jax_dqn.make_train(EAGER, TRAIN_SEEDS, EVAL_SEEDS, budget=400)


@pytest.fixture(scope="module")
def terminating():
    return jax_dqn.make_train({**EAGER, "horizon_as_termination": True}, TRAIN_SEEDS, EVAL_SEEDS, budget=400)


@pytest.fixture(scope="module")
def trained(trainer):
    """The small learner's state after its whole budget, and the chunk's metrics."""
    return trainer.train_chunk(trainer.init_state(0), trainer.units)


def arrays(state) -> dict:
    return jax_arrays.state_arrays(state)


def assert_same_bits(a: dict, b: dict) -> None:
    assert a.keys() == b.keys()
    for name in a:
        assert a[name].tobytes() == b[name].tobytes(), f"{name} differs"


def training_env(horizon_as_termination: bool = False) -> gym.Env:
    from workloads.learners.sb3.dqn_ppo import HorizonAsTermination

    env = gym.make(envs.ENV_ID, seed_pool=TRAIN_SEEDS)
    return HorizonAsTermination(env) if horizon_as_termination else env


def sb3_dqn(horizon_as_termination: bool = False, **kwargs):
    from stable_baselines3 import DQN

    settings = DQNSettings(**kwargs)
    env = training_env(horizon_as_termination)
    return DQN("MlpPolicy", env, seed=0, device="cpu", verbose=0, **settings.sb3_kwargs())


def observations(n: int, seed: int = 0) -> np.ndarray:
    """Observations of a random policy on a few scenarios (the core's, float32)."""
    actions = np.random.default_rng(seed).integers(0, 2, (4, 100))
    rollouts = [envs.simulate(s, actions[i], observations=True).observations[0] for i, s in enumerate([1, 2, 3, 4])]
    return np.concatenate(rollouts)[:n]


def demonstrations(n: int, seed: int = 0) -> Transitions:
    """n demonstration steps in episodes of 100, each cut by the horizon."""
    rng = np.random.default_rng(seed)
    steps = np.arange(n, dtype=np.int32) % 100
    return Transitions(
        step=steps,
        obs=rng.random((n, 33), dtype=np.float32),
        action=rng.integers(0, 2, n).astype(np.int8),
        reward=rng.integers(-300, 100, n) / 100,
        next_obs=rng.random((n, 33), dtype=np.float32),
        terminated=np.zeros(n, bool),
        truncated=steps == 99,
    )


def rounds_one_by_one(trainer, state, n: int) -> list:
    states = [state]
    for _ in range(n):
        states.append(trainer.train_chunk(states[-1], 1)[0])
    return states


# The program: chunks, resumes and seeds.


def test_chunks_of_rounds_equal_one_long_training_bit_for_bit(eager):
    start = eager.init_state(7)
    long, _ = eager.train_chunk(start, eager.units)
    state, _ = eager.train_chunk(start, 37)
    state, _ = eager.train_chunk(state, 1)
    state, _ = eager.train_chunk(state, eager.units - 38)
    assert int(state.rounds) == 100 and int(state.timesteps) == 400 and bool(state.buffer.full)
    assert_same_bits(arrays(long), arrays(state))


def test_a_chunk_that_donates_its_buffer_computes_the_same_bits_and_leaves_the_rest_usable(eager):
    copied, _ = eager.train_chunk(eager.init_state(7), 30)
    start = eager.init_state(7)
    donated, _ = eager.train_chunk(start, 30, donate=True)
    assert_same_bits(arrays(copied), arrays(donated))
    assert start.buffer.rows.is_deleted() and int(start.timesteps) == 0
    assert_same_bits(jax_arrays.state_arrays(start.params), jax_arrays.state_arrays(eager.init_state(7).params))


def test_chunks_across_the_start_of_learning_equal_one_long_training(trainer):
    start = trainer.init_state(7)
    long, _ = trainer.train_chunk(start, 130)
    state, _ = trainer.train_chunk(start, 125)  # 500 steps: the last round before learning starts
    state, _ = trainer.train_chunk(state, 5)
    assert_same_bits(arrays(long), arrays(state))


def test_a_saved_state_resumes_bit_for_bit_and_loads_without_pickle(eager, tmp_path):
    start = eager.init_state(7)
    long, _ = eager.train_chunk(start, 100)
    half, _ = eager.train_chunk(start, 40)
    jax_arrays.save_state(tmp_path / "state.npz", half)
    with np.load(tmp_path / "state.npz", allow_pickle=False) as stored:
        assert all(stored[name].dtype != object for name in stored.files)
        assert "buffer/rows" in stored.files and "target_params/2/kernel" in stored.files
    resumed = eager.load_state(tmp_path / "state.npz", eager.init_state(0))
    assert_same_bits(arrays(half), arrays(resumed))
    resumed, _ = eager.train_chunk(resumed, 60)
    assert_same_bits(arrays(long), arrays(resumed))


def test_a_state_of_other_settings_is_refused(eager, tmp_path):
    jax_arrays.save_state(tmp_path / "state.npz", eager.init_state(0))
    larger = eager.init_state(0)._replace(buffer=jax_dqn.empty_buffer(400))
    with pytest.raises(ValueError, match=r"'buffer/rows' is float32\[300, 69\], expected float32\[400, 69\]"):
        eager.load_state(tmp_path / "state.npz", larger)


def test_the_same_seed_gives_the_same_training_and_another_seed_another(eager):
    first, _ = eager.train_chunk(eager.init_state(3), 30)
    again, _ = eager.train_chunk(eager.init_state(3), 30)
    other, _ = eager.train_chunk(eager.init_state(4), 30)
    assert_same_bits(arrays(first), arrays(again))
    assert arrays(first)["params/0/kernel"].tobytes() != arrays(other)["params/0/kernel"].tobytes()


# SB3's semantics: exploration, training and target updates on SB3's steps.


def test_the_exploration_rate_of_every_step_is_sb3s():
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.utils import get_linear_fn

    budget, kwargs = 200, {"buffer_size": 1_000, "learning_starts": 1_000, "exploration_fraction": 0.3}
    seen = []

    class Record(BaseCallback):
        # Called after each step, before _on_step moves the rate on: the rate this step acted with.
        def _on_step(self) -> bool:
            seen.append(self.model.exploration_rate)
            return True

    sb3_dqn(**kwargs).learn(budget, callback=Record())
    config = jax_dqn.DQNConfig(**kwargs)
    ours = np.asarray(jax_dqn.exploration_rate(np.arange(budget), budget, config))
    assert seen[0] == 0.0 and ours[0] == 0.0  # DQN.__init__'s rate, before the first step
    np.testing.assert_allclose(ours, seen, rtol=1e-6, atol=1e-7)
    # Over the paper's budget: linear over its first tenth, then the final rate.
    paper, budget = jax_dqn.DQNConfig(), 1_000_000
    schedule = get_linear_fn(1.0, 0.05, 0.1)
    steps = np.array([1, 1_000, 50_000, 99_999, 100_000, 100_001, 500_000, 999_999])
    np.testing.assert_allclose(
        np.asarray(jax_dqn.exploration_rate(steps, budget, paper)),
        [schedule(1 - k / budget) for k in steps],
        rtol=1e-5,
    )


def test_warm_up_actions_are_uniform_and_later_ones_random_with_probability_epsilon(trainer):
    state, metrics = trainer.train_chunk(trainer.init_state(1), 125)
    assert float(metrics["random_actions"]) == 500 and float(metrics["gradient_steps"]) == 0
    warm_up_actions = np.asarray(state.buffer.transitions().action[:500])
    assert abs(warm_up_actions.mean() - 0.5) < 5 * 0.5 / np.sqrt(500)
    _, metrics = trainer.train_chunk(state, 875)
    epsilons = np.asarray(jax_dqn.exploration_rate(np.arange(500, 4_000), trainer.budget, trainer.config))
    expected, spread = epsilons.sum(), np.sqrt((epsilons * (1 - epsilons)).sum())
    assert abs(float(metrics["random_actions"]) - expected) < 5 * spread


def test_training_starts_with_the_first_round_past_learning_starts(trainer):
    """OffPolicyAlgorithm.learn trains after a round when num_timesteps > learning_starts."""
    model = sb3_dqn(buffer_size=1_000, learning_starts=8)
    model.learn(8)
    assert model._n_updates == 0
    model.learn(4, reset_num_timesteps=False)
    assert model._n_updates == 1
    states = rounds_one_by_one(trainer, trainer.train_chunk(trainer.init_state(2), 124)[0], 2)
    assert [int(s.timesteps) for s in states] == [496, 500, 504]
    assert [int(s.gradient_steps) for s in states] == [0, 0, 1]


def test_target_copies_happen_at_sb3s_steps(eager, monkeypatch):
    """DQN._on_step copies after every target_update_interval-th step: steps 10, 20, 30 and
    40 fall in rounds 3, 5, 8 and 10 of four steps, and a copy takes the network that
    collected the round (trained by the rounds before it)."""
    from stable_baselines3.dqn import dqn

    model = sb3_dqn(**{**EAGER, "buffer_size": 1_000})
    copied_at = []
    polyak_update = dqn.polyak_update

    def recording(params, target_params, tau):
        params = list(params)
        if params:  # the second call copies batch-norm statistics, of which there are none
            copied_at.append(model.num_timesteps)
        polyak_update(params, target_params, tau)

    monkeypatch.setattr(dqn, "polyak_update", recording)
    model.learn(40)
    assert copied_at == [10, 20, 30, 40]

    states = rounds_one_by_one(eager, eager.init_state(5), 10)
    copies = []
    for r in range(1, 11):
        before, after = arrays(states[r - 1]), arrays(states[r])
        changed = after["target_params/0/kernel"].tobytes() != before["target_params/0/kernel"].tobytes()
        if changed:
            copies.append(r)
            for name in before:
                if name.startswith("params/"):
                    assert after["target_" + name].tobytes() == before[name].tobytes(), name
    assert copies == [-(-step // 4) for step in copied_at] == [3, 5, 8, 10]


def test_the_budget_and_evaluation_schedule_are_sb3s():
    from stable_baselines3.common.callbacks import BaseCallback

    budget, eval_freq = 50, 10
    seen = []

    class Record(BaseCallback):
        def _on_step(self) -> bool:
            if self.num_timesteps % eval_freq == 0:
                seen.append((self.num_timesteps, self.model._n_updates))  # one gradient step a round
            return True

    model = sb3_dqn(buffer_size=1_000, learning_starts=0)
    model.learn(budget, callback=Record())
    ours = jax_dqn.make_train({"buffer_size": 1_000, "learning_starts": 0}, TRAIN_SEEDS, EVAL_SEEDS, budget)
    assert model.num_timesteps == ours.units * ours.steps_per_unit == 52
    assert seen == ours.evaluation_points(eval_freq)
    assert jax_arrays.total_units(1_000_000, 4) == 250_000


# SB3's semantics: the network, the loss and the gradient steps.


def test_the_initial_network_is_initialised_as_torch_linear_layers_and_copied_to_the_target(eager):
    """DQNPolicy keeps nn.Linear's default initialisation (no orthogonal one, unlike PPO):
    weights and biases uniform in +-1/sqrt(fan_in)."""
    policy = sb3_dqn(buffer_size=1_000).policy
    theirs = policy.state_dict()
    keys = {
        f"{net}.q_net.{i}.{kind}" for net in ("q_net", "q_net_target") for i in (0, 2, 4) for kind in ("weight", "bias")
    }
    assert set(theirs) == keys
    state = eager.init_state(0)
    ours = jax_dqn.params_from_state_dict(theirs, (64, 64))
    for mine, sb3_layer, fan_in in zip(state.params, ours, (33, 64, 64), strict=True):
        bound = 1 / np.sqrt(fan_in)
        for kind in ("kernel", "bias"):
            assert mine[kind].shape == sb3_layer[kind].shape
            for values in (np.asarray(mine[kind]), np.asarray(sb3_layer[kind])):
                assert np.abs(values).max() <= bound and values.any()
        # Uniform: spread up to the bound, with the standard deviation of U(-b, b), b / sqrt(3).
        for values in (np.asarray(mine["kernel"]), np.asarray(sb3_layer["kernel"])):
            assert np.abs(values).max() > 0.9 * bound
            assert values.std() == pytest.approx(bound / np.sqrt(3), rel=0.15)
    target = jax_dqn.params_from_state_dict(theirs, (64, 64), prefix="q_net_target.q_net")
    assert_same_bits(jax_arrays.state_arrays(target), jax_arrays.state_arrays(ours))
    assert_same_bits(jax_arrays.state_arrays(state.target_params), jax_arrays.state_arrays(state.params))


def test_the_network_computes_sb3s_q_values_and_greedy_actions():
    model = sb3_dqn(buffer_size=1_000)
    params = jax_dqn.params_from_state_dict(model.policy.state_dict(), (64, 64))
    obs = observations(300)
    with torch.no_grad():
        q = model.q_net(torch.as_tensor(obs)).numpy()
    actions, _ = model.predict(obs, deterministic=True)
    np.testing.assert_allclose(np.asarray(q_values(params, obs)), q, atol=1e-6)
    np.testing.assert_array_equal(np.asarray(jax_dqn.act(params, obs)), actions)
    agent_actions, _ = jax_dqn.JaxQAgent(params).predict(obs, deterministic=True)
    np.testing.assert_array_equal(agent_actions, actions)


def test_the_td_target_and_huber_loss_equal_a_hand_computation():
    params = init_params(jax.random.PRNGKey(1), (8,))
    target_params = init_params(jax.random.PRNGKey(2), (8,))
    obs = observations(4, seed=1)
    next_obs = observations(4, seed=2)
    batch = jax_dqn.Batch(
        obs=jnp.asarray(obs),
        action=jnp.array([0, 1, 1, 0]),
        reward=jnp.array([0.5, -3.0, 2.0, 0.25]),
        next_obs=jnp.asarray(next_obs),
        terminal=jnp.array([False, False, True, False]),
    )
    next_q = np.asarray(q_values(target_params, next_obs)).max(axis=1)
    by_hand = np.array([0.5 + 0.9 * next_q[0], -3.0 + 0.9 * next_q[1], 2.0, 0.25 + 0.9 * next_q[3]])
    target = np.asarray(td_target(target_params, batch, 0.9))
    np.testing.assert_allclose(target, by_hand, rtol=1e-6)
    assert target[2] == 2.0  # a termination does not bootstrap
    current = np.asarray(q_values(params, obs))[np.arange(4), [0, 1, 1, 0]]
    differences = current - by_hand
    huber = np.where(np.abs(differences) < 1, 0.5 * differences**2, np.abs(differences) - 0.5)
    loss, _ = dqn_loss(params, target_params, batch, 0.9)
    assert float(loss) == pytest.approx(huber.mean(), rel=1e-6)
    torch_loss = torch.nn.functional.smooth_l1_loss(torch.tensor(current), torch.tensor(by_hand, dtype=torch.float32))
    assert float(loss) == pytest.approx(float(torch_loss), rel=1e-6)
    assert (np.abs(differences) > 1).any() and (np.abs(differences) < 1).any()  # both branches of the Huber loss
    x = jnp.array([-2.0, -0.5, 0.0, 0.5, 1.0, 3.0])
    np.testing.assert_allclose(
        np.asarray(jax.jit(jax_dqn.smooth_l1)(x)),
        torch.nn.functional.smooth_l1_loss(torch.tensor(np.asarray(x)), torch.zeros(6), reduction="none").numpy(),
    )


def test_gradient_steps_equal_sb3s_dqn_train_on_the_same_batch():
    """Three gradient steps of DQN.train on one batch (the replay buffer's sample pinned to
    it), with a target network apart from the online one, both Huber branches and the
    gradient clipped (max_grad_norm 0.5 here)."""
    from stable_baselines3 import DQN
    from stable_baselines3.common.logger import configure

    n, gamma, learning_rate, max_grad_norm = 32, 0.99, 3e-3, 0.5
    settings = DQNSettings(
        buffer_size=1_000, batch_size=n, learning_rate=learning_rate, gamma=gamma, max_grad_norm=max_grad_norm
    )
    model = DQN("MlpPolicy", training_env(), seed=0, device="cpu", **settings.sb3_kwargs())
    model.set_logger(configure(None, []))
    with torch.no_grad():
        for parameter in model.q_net_target.parameters():
            parameter.add_(0.05 * torch.randn_like(parameter))
    rng = np.random.default_rng(0)
    obs, next_obs = observations(n, seed=3), observations(n, seed=4)
    actions = rng.integers(0, 2, n)
    rewards = (rng.integers(-400, 100, n) / 100).astype(np.float32)
    dones = rng.random(n) < 0.2
    timeouts = dones & (rng.random(n) < 0.5)
    for i in range(n):
        model.replay_buffer.add(
            obs[i][None], next_obs[i][None], np.array([[actions[i]]]), rewards[i : i + 1], np.array([dones[i]]),
            [{"TimeLimit.truncated": bool(timeouts[i])}],
        )  # fmt: skip
    model.replay_buffer.sample = lambda batch_size, env=None: model.replay_buffer._get_samples(np.arange(n))
    params = jax_dqn.params_from_state_dict(model.policy.state_dict(), (64, 64))
    target_params = jax_dqn.params_from_state_dict(model.policy.state_dict(), (64, 64), prefix="q_net_target.q_net")
    model.train(gradient_steps=3, batch_size=n)

    config = jax_dqn.DQNConfig(
        buffer_size=1_000, batch_size=n, learning_rate=learning_rate, max_grad_norm=max_grad_norm
    )
    batch = jax_dqn.Batch(
        jnp.asarray(obs),
        jnp.asarray(actions),
        jnp.asarray(rewards),
        jnp.asarray(next_obs),
        jnp.asarray(dones & ~timeouts),
    )
    grads = jax.jit(jax.grad(lambda p: jax_dqn.dqn_loss(p, target_params, batch, gamma)[0]))(params)
    assert float(optax.global_norm(grads)) > max_grad_norm
    current = np.asarray(q_values(params, batch.obs))[np.arange(n), actions]
    differences = current - np.asarray(td_target(target_params, batch, gamma))
    assert (np.abs(differences) > 1).any() and (np.abs(differences) < 1).any()
    opt_state = jax_dqn.init_optimizer(params, config)
    step = jax.jit(jax_dqn.gradient_step, static_argnums=4)
    for _ in range(3):
        params, opt_state, _, _ = step(params, opt_state, target_params, batch, config)
    theirs = jax_dqn.params_from_state_dict(model.policy.state_dict(), (64, 64))
    for (path, ours_leaf), their_leaf in zip(
        jax.tree_util.tree_flatten_with_path(params)[0], jax.tree.leaves(theirs), strict=True
    ):
        np.testing.assert_allclose(np.asarray(ours_leaf), np.asarray(their_leaf), atol=2e-6, err_msg=str(path))
    # DQN.train never touches the target network.
    unchanged = jax_dqn.params_from_state_dict(model.policy.state_dict(), (64, 64), prefix="q_net_target.q_net")
    assert_same_bits(jax_arrays.state_arrays(unchanged), jax_arrays.state_arrays(target_params))


def test_the_config_reads_every_dqn_setting_and_sb3s_defaults():
    from stable_baselines3 import DQN

    settings = DQNSettings(buffer_size=10_000, net_arch=[32], exploration_fraction=0.5, horizon_as_termination=True)
    config = jax_dqn.DQNConfig.from_settings(settings)
    for field in dataclasses.fields(DQNSettings):
        value = getattr(settings, field.name)
        assert getattr(config, field.name) == (tuple(value) if isinstance(value, list) else value), field.name
    defaults = inspect.signature(DQN.__init__).parameters
    for name in [f.name for f in dataclasses.fields(jax_dqn.DQNConfig)]:
        if name in defaults:
            assert getattr(jax_dqn.DQNConfig(), name) == defaults[name].default, name
    assert (jax_dqn.DQNConfig().tau, jax_dqn.DQNConfig().max_grad_norm) == (1.0, 10)
    optimizer = sb3_dqn(buffer_size=1_000).policy.optimizer
    assert type(optimizer) is torch.optim.Adam and optimizer.defaults["eps"] == jax_dqn.ADAM_EPS


# SB3's semantics: what the replay buffer holds.


@pytest.mark.parametrize("horizon_as_termination", [False, True])
def test_the_horizon_is_stored_as_sb3_stores_it(horizon_as_termination, eager, terminating):
    """A step cut by the time limit keeps its terminal observation as next_obs and
    bootstraps (SB3's dones * (1 - timeouts) is 0); under horizon_as_termination it is a
    termination, whose target is the reward alone."""
    trainer = terminating if horizon_as_termination else eager
    model = sb3_dqn(horizon_as_termination, buffer_size=1_000, learning_starts=1_000)
    model.learn(104)
    buffer = model.replay_buffer
    sb3_dones = buffer.dones[:104, 0] * (1 - buffer.timeouts[:104, 0])
    state, _ = trainer.train_chunk(trainer.init_state(0), 26)
    stored = jax.tree.map(np.asarray, state.buffer.transitions())
    ours = stored.terminal[:104].astype(np.float32)
    expected = np.zeros(104, np.float32)
    expected[99] = 1.0 if horizon_as_termination else 0.0
    np.testing.assert_array_equal(sb3_dones, expected)
    np.testing.assert_array_equal(ours, expected)
    # Within an episode next_obs is the next step's obs; at the cut it is the terminal
    # observation, and the next step starts from a reset plant.
    for obs, next_obs in ((buffer.observations[:, 0], buffer.next_observations[:, 0]), (stored.obs, stored.next_obs)):
        np.testing.assert_array_equal(next_obs[:99], obs[1:100])
        assert not np.array_equal(next_obs[99], obs[100])
        np.testing.assert_array_equal(obs[100], obs[0])
    target_params = state.target_params
    cut = jax.tree.map(lambda x: x[99:100], state.buffer.transitions())
    target = float(td_target(target_params, cut, 0.99)[0])
    bootstrap = 0.99 * float(q_values(target_params, stored.next_obs[99]).max())
    assert target == pytest.approx(float(stored.reward[99]) + (0.0 if horizon_as_termination else bootstrap))


def test_samples_are_drawn_uniformly_with_replacement_from_the_stored_transitions_only():
    """BaseBuffer.sample: np.random.randint(0, upper_bound), upper_bound = pos until full."""
    buffer = jax_dqn.empty_buffer(50)
    add = jax.jit(jax_dqn.buffer_add)
    for i in range(7):
        buffer = add(buffer, jnp.full(jax_dqn.ROW_SIZE, float(i)))
    words = jax.random.bits(jax.random.PRNGKey(0), (7_000,), jnp.uint32)
    batch = jax.jit(jax_dqn.buffer_sample)(buffer, words)
    drawn = np.asarray(batch.reward).astype(int)
    counts = np.bincount(drawn, minlength=7)
    assert len(counts) == 7  # never a row not yet written
    assert np.abs(counts - 1_000).max() < 5 * np.sqrt(1_000 * 6 / 7)
    assert np.array_equal(np.asarray(batch.obs[:, 0]).astype(int), drawn)  # whole rows


@pytest.mark.parametrize("horizon_as_termination", [False, True])
@pytest.mark.parametrize("count", [250, 450])
def test_demonstrations_are_preloaded_as_sb3s_and_online_steps_overwrite_them(count, horizon_as_termination):
    """sb3.preload_replay_buffer adds demonstrations with ReplayBuffer.add: they count
    towards the capacity (300 here), the last ones win when there are more, and online
    transitions then overwrite them in circular order."""
    from stable_baselines3.common.buffers import ReplayBuffer

    from workloads.learners.sb3.dqn_ppo import preload_replay_buffer

    capacity, online = 300, 100
    demos = demonstrations(count)
    env = training_env()
    theirs = ReplayBuffer(capacity, env.observation_space, env.action_space, "cpu")
    preload_replay_buffer(types.SimpleNamespace(replay_buffer=theirs), demos, horizon_as_termination)
    ours = jax_dqn.preload_buffer(jax_dqn.empty_buffer(capacity), demos, horizon_as_termination)
    assert int(ours.pos) == theirs.pos == count % capacity and bool(ours.full) == theirs.full == (count >= capacity)
    more = demonstrations(online, seed=1)
    add = jax.jit(jax_dqn.buffer_add)
    for i in range(online):
        terminal = bool(more.truncated[i])  # a termination, as an online step under horizon_as_termination
        theirs.add(
            more.obs[i][None], more.next_obs[i][None], np.array([[more.action[i]]]), np.array([more.reward[i]]),
            np.array([terminal]), [{"TimeLimit.truncated": False}],
        )  # fmt: skip
        row = jax_dqn.Batch(more.obs[i], int(more.action[i]), float(more.reward[i]), more.next_obs[i], terminal).rows()
        ours = add(ours, row)
    assert int(ours.pos) == theirs.pos and bool(ours.full) == theirs.full
    stored = jax.tree.map(np.asarray, ours.transitions())
    np.testing.assert_array_equal(stored.obs, theirs.observations[:, 0])
    np.testing.assert_array_equal(stored.next_obs, theirs.next_observations[:, 0])
    np.testing.assert_array_equal(stored.action, theirs.actions[:, 0, 0])
    np.testing.assert_array_equal(stored.reward, theirs.rewards[:, 0])
    np.testing.assert_array_equal(stored.terminal, theirs.dones[:, 0] * (1 - theirs.timeouts[:, 0]))
    # Which rows hold what: the online steps after the demonstrations, wrapping round.
    online_rows = (count + np.arange(online)) % capacity
    np.testing.assert_array_equal(stored.obs[online_rows], more.obs)
    survivors = [i for i in range(count) if i >= count - capacity and i % capacity not in set(online_rows)]
    np.testing.assert_array_equal(stored.obs[[i % capacity for i in survivors]], demos.obs[survivors])


def test_init_state_preloads_the_demonstrations_and_training_samples_them(eager):
    demos = demonstrations(250)
    state = eager.init_state(0, demonstrations=demos)
    assert int(state.buffer.pos) == 250 and not bool(state.buffer.full)
    stored = jax.tree.map(np.asarray, state.buffer.transitions())
    np.testing.assert_array_equal(stored.obs[:250], demos.obs)
    np.testing.assert_array_equal(stored.terminal[:250], np.zeros(250, bool))  # truncations bootstrap
    state, metrics = eager.train_chunk(state, 1)
    assert int(state.buffer.pos) == 254 and float(metrics["gradient_steps"]) == 1
    assert int(jax_dqn.stored_transitions(state.buffer)) == 254


# Evaluation and learning on the plant.


def test_a_short_training_beats_the_initial_random_and_constant_policies(trainer, trained):
    state, metrics = trained
    assert int(state.timesteps) == 20_000 and int(state.gradient_steps) == 4_875
    before = trainer.eval_returns(trainer.init_state(0).params).mean()
    rng = np.random.default_rng(0)
    random_actions = [rng.integers(0, 2, (len(EVAL_SEEDS), 100)) for _ in range(5)]
    random = np.mean([jax_arrays.core_returns(EVAL_SEEDS, actions) for actions in random_actions])
    constant = max(jax_arrays.core_returns(EVAL_SEEDS, np.full((len(EVAL_SEEDS), 100), mode)).mean() for mode in (0, 1))
    after = trainer.eval_returns(state.params).mean()
    # Random sensor modes return about 5 here, six seeds of this training 12 to 19.
    assert after > max(before, random, constant) + 5, (before, random, constant, after)
    assert float(metrics["episodes"]) == 200


def test_evaluation_equals_the_cores_replay_and_the_gymnasium_evaluation_of_the_agent(trainer, trained):
    from workloads.learners.shared.keep_best import evaluate

    params = trained[0].params
    actions = np.asarray(trainer.evaluate(params)[0])
    assert 0.1 < actions.mean() < 0.9  # a trained policy's actions follow the observations
    np.testing.assert_allclose(trainer.eval_returns(params), jax_arrays.core_returns(EVAL_SEEDS, actions), atol=1e-9)
    agent = jax_dqn.JaxQAgent(params)
    np.testing.assert_allclose(evaluate(agent, EVAL_SEEDS), trainer.eval_returns(params), rtol=0, atol=1e-9)


def test_the_agent_acts_only_greedily():
    agent = jax_dqn.JaxQAgent(init_params(jax.random.PRNGKey(0), (64, 64)))
    with pytest.raises(ValueError, match="deterministic=True"):
        agent.predict(observations(1)[0], deterministic=False)


def test_a_saved_q_network_is_read_back_as_the_agent_agent_json_describes(tmp_path):
    params = init_params(jax.random.PRNGKey(3), (64, 64))
    jax_arrays.save_state(tmp_path / "params.npz", params)
    agent = jax_dqn.JaxQAgent.from_file(tmp_path / "params.npz", {"network": "q_network", "net_arch": [64, 64]})
    assert_same_bits(jax_arrays.state_arrays(agent.params), jax_arrays.state_arrays(params))


def test_a_file_of_other_networks_read_as_a_q_network_is_refused_naming_the_dqn_q_network(tmp_path):
    from workloads.learners.compiled import ppo as jax_ppo

    jax_arrays.save_state(tmp_path / "params.npz", jax_ppo.init_params(jax.random.PRNGKey(0), (32, 32), (32, 32)))
    with pytest.raises(ValueError, match="no array '0/bias'; it holds no DQN Q-network of these settings"):
        jax_dqn.JaxQAgent.from_file(tmp_path / "params.npz", {"network": "q_network", "net_arch": [64, 64]})
