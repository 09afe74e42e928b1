"""The compiled learners' float settings are arguments of their programs, not constants
(workloads/learners/compiled/ppo.py `PPOHyper`, compiled/dqn.py `DQNHyper`): trainings of other values
but the same shapes run one program (a tuning trial traces and compiles nothing the trial
before it in the process did), and compute the bits the programs of the settings as
constants computed. The artifacts of b9cafd9 (constants) and of this change were compared
run by run with benchmarks/jax_artifact_hashes.py; these tests keep what can be kept in a test.
"""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax._src import dispatch

from envs.jax_env import SortingPlantJax
from workloads.learners.compiled import arrays as jax_arrays
from workloads.learners.compiled import dqn as jax_dqn
from workloads.learners.compiled import ppo as jax_ppo

TRAIN_SEEDS = list(range(100, 110))
EVAL_SEEDS = list(range(20000, 20004))
PPO_SMALL = {"n_steps": 64, "batch_size": 32, "n_epochs": 1}
PPO_OTHER = {**PPO_SMALL, "learning_rate": 2e-3, "gamma": 0.95, "gae_lambda": 0.9, "clip_range": 0.1}
PPO_OTHER |= {"ent_coef": 0.0, "vf_coef": 0.8, "max_grad_norm": 0.7}
DQN_SMALL = {"buffer_size": 500, "learning_starts": 50, "batch_size": 16, "net_arch": (16, 16)}
DQN_SMALL |= {"target_update_interval": 40, "train_freq": 4}
DQN_OTHER = {**DQN_SMALL, "learning_rate": 3e-3, "gamma": 0.9, "max_grad_norm": 1.0, "learning_starts": 20}
DQN_OTHER |= {"target_update_interval": 7, "exploration_fraction": 0.5, "exploration_final_eps": 0.2}


class CompileCounter:
    """Counts the traces and the backend compiles JAX makes while it is open."""

    def __enter__(self):
        self.traces = self.compiles = 0
        jax.monitoring.register_event_duration_secs_listener(self._heard)
        return self

    def _heard(self, event: str, duration: float, **kwargs) -> None:
        self.traces += event == dispatch.JAXPR_TRACE_EVENT
        self.compiles += event == dispatch.BACKEND_COMPILE_EVENT

    def __exit__(self, *exc) -> None:
        jax.monitoring.unregister_event_duration_listener(self._heard)


def train_briefly(model, seed: int = 3):
    """What the training job runs: init, chunks of units, an evaluation."""
    state = model.init_state(seed)
    state, _ = model.train_units(state, 2)
    state, _ = model.train_units(state, 1)
    return state, model.eval_returns(state.params)


def same_bits(a, b) -> bool:
    first, second = jax_arrays.state_arrays(a), jax_arrays.state_arrays(b)
    return first.keys() == second.keys() and all(first[k].tobytes() == second[k].tobytes() for k in first)


def test_a_ppo_training_of_other_float_settings_and_the_same_shapes_compiles_nothing():
    train_briefly(jax_ppo.make_train(PPO_SMALL, TRAIN_SEEDS, EVAL_SEEDS, budget=256))
    with CompileCounter() as counter:
        train_briefly(jax_ppo.make_train(PPO_OTHER, TRAIN_SEEDS, EVAL_SEEDS, budget=512))
    assert (counter.traces, counter.compiles) == (0, 0)


def test_a_dqn_training_of_other_settings_budget_and_the_same_shapes_compiles_nothing():
    train_briefly(jax_dqn.make_train(DQN_SMALL, TRAIN_SEEDS, EVAL_SEEDS, budget=200))
    with CompileCounter() as counter:
        train_briefly(jax_dqn.make_train(DQN_OTHER, TRAIN_SEEDS, EVAL_SEEDS, budget=300))
    assert (counter.traces, counter.compiles) == (0, 0)


def test_other_shapes_compile_programs_of_their_own():
    shared = jax_ppo.compiled_programs(jax_ppo.PPOConfig(**PPO_SMALL))
    assert jax_ppo.compiled_programs(jax_ppo.PPOConfig(**PPO_OTHER)) is shared
    assert jax_ppo.compiled_programs(jax_ppo.PPOConfig(**{**PPO_SMALL, "n_epochs": 2})) is not shared
    assert jax_ppo.compiled_programs(jax_ppo.PPOConfig(**PPO_SMALL, target_kl=0.02)) is not shared
    dqn = jax_dqn.compiled_programs(jax_dqn.DQNConfig(**DQN_SMALL))
    assert jax_dqn.compiled_programs(jax_dqn.DQNConfig(**DQN_OTHER)) is dqn
    assert jax_dqn.compiled_programs(jax_dqn.DQNConfig(**{**DQN_SMALL, "gradient_steps": 2})) is not dqn


@pytest.mark.parametrize("switches", [{}, {"target_kl": 0.003, "clip_range_vf": 0.05}], ids=["paper", "kl-and-vf-clip"])
def test_ppo_float_settings_as_arguments_train_the_bits_of_the_same_settings_as_constants(switches):
    model = jax_ppo.make_train({**PPO_OTHER, **switches}, TRAIN_SEEDS, EVAL_SEEDS, budget=256)
    config, env = model.config, SortingPlantJax(TRAIN_SEEDS)
    # The program of b9cafd9's kind: the settings' values closed over, constants XLA may fold.
    constants = jax.jit(functools.partial(jax_ppo.train_updates, config, env, jax_ppo.PPOHyper.of(config)))
    state = model.init_state(5)
    as_arguments, _ = model.train_chunk(state, 3)
    as_constants, _ = constants(state, jnp.int32(3), model.train_params)
    assert same_bits(as_arguments, as_constants)


def test_dqn_settings_as_arguments_train_the_bits_of_the_same_settings_as_constants():
    model = jax_dqn.make_train(DQN_OTHER, TRAIN_SEEDS, EVAL_SEEDS, budget=300)
    config, env = model.config, SortingPlantJax(TRAIN_SEEDS)
    constants = jax.jit(functools.partial(jax_dqn.train_rounds, config, env, jax_dqn.DQNHyper.of(config, 300)))
    state = model.init_state(5)
    as_arguments, _ = model.train_chunk(state, 30)
    as_constants, _ = constants(state, jnp.int32(30), model.train_params)
    assert same_bits(as_arguments, as_constants)


def schedule_with_constants(start: float, end: float, fraction: float, budget: int):
    """b9cafd9's exploration_rate compiled for one setting: the settings are constants of the
    program, which XLA folds (steps / budget * (end - start) / fraction becomes steps * slope)."""
    last = jax_dqn.last_linear_step(budget, fraction)

    def rate_of(t):
        linear = start + t.astype(jnp.float32) / jnp.float32(budget) * (end - start) / max(fraction, TINY)
        rate = jnp.where(t > last, jnp.float32(end), linear)
        return jnp.where(t == 0, 0.0, rate).astype(jnp.float32)

    return jax.jit(rate_of)


TINY = np.finfo(np.float32).tiny


@pytest.mark.parametrize("budget", [1_000, 60_000, 1_000_000])
def test_the_exploration_schedule_as_arguments_has_the_bits_xla_folded_from_constants(budget):
    """`DQNHyper` computes on the host the slope XLA folded the constants into."""
    rng = np.random.default_rng(budget)
    steps = jnp.asarray(np.sort(rng.integers(0, budget, 4_000)).astype(np.int32))
    epsilon = jax.jit(jax_dqn.epsilon)
    for _ in range(8):
        start, end = float(rng.uniform(0.3, 1.0)), float(rng.uniform(0.0, 0.3))
        fraction = float(rng.choice([0.0, rng.uniform(0.01, 1.0)]))
        config = jax_dqn.DQNConfig(
            exploration_initial_eps=start, exploration_final_eps=end, exploration_fraction=fraction
        )
        expected = np.asarray(schedule_with_constants(start, end, fraction, budget)(steps))
        ours = np.asarray(epsilon(steps, jax_dqn.DQNHyper.of(config, budget)))
        assert ours.tobytes() == expected.tobytes(), (start, end, fraction)
