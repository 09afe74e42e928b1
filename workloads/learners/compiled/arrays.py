"""What the compiled learners share outside their algorithms: their settings read from the
SB3 backend's, the budget cut into units (a PPO update, a DQN collection round) and the
evaluation points SB3's callback sees, the gradient clip of torch, the loop that sums a
chunk's metrics, the deterministic play on the eval seeds, the check of a torch state dict,
a training state (any pytree of arrays) written and read as named arrays, the common base of
the compiled programs (`CompiledLearner`, the one interface the training job drives) and an
agent over a jitted action function.

A state is saved with np.savez, one array per leaf named by its path ('params/pi/0/kernel'),
and read back with allow_pickle=False into the shape of a template (a fresh state of the same
settings), so a file of other settings is refused naming the first array that differs.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

import jax
import jax.numpy as jnp
import numpy as np
import optax
from jax import lax

from envs import jax_plant
from workloads.folder_files import save_whole

CLIP_GRAD_EPS = 1e-6
"""torch.nn.utils.clip_grad_norm_ divides max_norm by (total_norm + 1e-6)."""


def settings_values(config_class: type, settings: Any, widths: Sequence[str]) -> dict[str, Any]:
    """The fields of the dataclass `config_class` that `settings` (a settings object or a
    mapping) gives, the network widths among them (`widths`) as tuples of ints."""
    names = [f.name for f in dataclasses.fields(config_class)]
    if isinstance(settings, Mapping):
        values = {name: settings[name] for name in names if name in settings}
    else:
        values = {name: getattr(settings, name) for name in names if hasattr(settings, name)}
    for name in widths:
        if name in values:
            values[name] = tuple(int(width) for width in values[name])
    return values


def episode_returns(rewards: np.ndarray) -> np.ndarray:
    """Returns (E,) float64 of float32 plant rewards (E, T): each reward is the float32 of a
    whole number of hundredths, summed exactly in hundredths, so a return equals the core's
    float64 return of the same actions to rounding."""
    hundredths = np.rint(np.asarray(rewards, np.float64) * 100).astype(np.int64)
    return hundredths.sum(axis=1) / 100


def core_returns(eval_seeds: Sequence[int], actions: np.ndarray, plant=None) -> np.ndarray:
    """The numba core's returns (E,) float64 of actions (E, T) replayed on the eval seeds (a
    PlantParams `plant`, default the paper's): the authority every reported return comes from."""
    import envs

    actions = np.asarray(actions)
    return np.array([envs.simulate(int(s), actions[n], params=plant).returns[0] for n, s in enumerate(eval_seeds)])


def total_units(budget: int, steps_per_unit: int) -> int:
    """Units (PPO's rollouts and updates, DQN's collection rounds) SB3's
    `learn(total_timesteps=budget)` runs: it collects whole units of `steps_per_unit` env steps
    while the step counter is below the budget."""
    return -(-int(budget) // int(steps_per_unit))


def evaluation_points(budget: int, steps_per_unit: int, eval_freq: int) -> list[tuple[int, int]]:
    """(env step, units done) of each evaluation SB3's callback makes: at every multiple of
    eval_freq up to the last step collected, with the policy collecting that step, which has
    had the learning of ceil(step / steps_per_unit) - 1 units."""
    last_step = total_units(budget, steps_per_unit) * steps_per_unit
    return [(step, -(-step // steps_per_unit) - 1) for step in range(eval_freq, last_step + 1, eval_freq)]


def clip_by_global_norm_like_torch(grads, max_norm: float):
    """torch.nn.utils.clip_grad_norm_: scale by min(1, max_norm / (norm + 1e-6))."""
    norm = optax.global_norm(grads)
    scale = jnp.minimum(max_norm / (norm + CLIP_GRAD_EPS), 1.0)
    return jax.tree.map(lambda g: g * scale, grads)


def sum_over_units(one_unit: Callable, metric_names: Sequence[str], state, n_units: jax.Array):
    """`n_units` units from `state` (a traced count: one program for any), `one_unit(state) ->
    (state, stats)` each: (state, the stats named `metric_names` summed over them, float32)."""
    totals = {name: jnp.zeros((), jnp.float32) for name in metric_names}

    def body(_, carry):
        state, totals = carry
        state, stats = one_unit(state)
        return state, {name: totals[name] + stats[name] for name in metric_names}

    return lax.fori_loop(0, n_units, body, (state, totals))


def play_deterministic(act: Callable, horizon: int, params, env_params: jax_plant.EnvParams):
    """(actions, rewards) (E, T) of the deterministic policy `act(params, obs)`, one episode
    per seed of `env_params`."""
    return jax_plant.play_every_seed(lambda obs: act(params, obs), env_params, horizon)


def state_dict_tensor(state_dict: Mapping[str, Any], key: str, network: str) -> np.ndarray:
    """The float32 array of a torch state dict's `key` (a tensor or an array); ValueError
    when it has none, saying it is not a `network` of this architecture."""
    if key not in state_dict:
        raise ValueError(f"state dict has no {key!r}; it is not {network} of this architecture")
    value = state_dict[key]
    return np.asarray(value.detach().cpu().numpy() if hasattr(value, "detach") else value, np.float32)


def state_dict_array(state_dict: Mapping[str, Any], key: str, shape: tuple[int, ...], network: str) -> np.ndarray:
    """`state_dict_tensor`, and ValueError naming the key when it has another shape than `shape`."""
    value = state_dict_tensor(state_dict, key, network)
    if value.shape != shape:
        raise ValueError(f"state dict's {key!r} has shape {value.shape}, expected {shape}")
    return value


@dataclass(frozen=True)
class CompiledLearner:
    """The compiled programs of one learner for one plant, seed pools and settings: `config`
    (the learner's settings), the scenarios of the training and of the eval seeds, `budget`
    env steps, and the jitted init, chunk and evaluation programs; a learner's make_train
    builds its subclass, which says what its unit of training is (`steps_per_unit`,
    `units_done`), its agent and its networks. Every compiled learner is driven through this
    interface alone (workloads.learners.compiled.training). evaluate(params) -> (actions (E, T)
    int32, rewards (E, T) float32) of the deterministic policy, one episode per eval seed
    from a reset."""

    config: Any
    train_params: Any
    eval_params: Any
    eval_seeds: tuple[int, ...]
    budget: int
    _init: Any
    _chunk: Any
    _evaluate: Any

    algorithm = "compiled"
    """Its name in errors ('PPO', 'DQN')."""
    agent_class: ClassVar[type[JaxAgent]]
    """The agent that plays its parameters; a subclass sets it (a class attribute, not a field)."""

    @property
    def steps_per_unit(self) -> int:
        """Env steps one unit of training collects."""
        raise NotImplementedError

    def units_done(self, state) -> int:
        """Units a training state has done."""
        raise NotImplementedError

    def agent(self, params) -> JaxAgent:
        """Parameters -> the agent that plays them (predict(obs, deterministic=True))."""
        return self.agent_class(params)

    def network_metadata(self) -> dict:
        """What agent.json says of the networks, for the loader (`JaxAgent.from_file`)."""
        raise NotImplementedError

    @property
    def units(self) -> int:
        """Units of the whole budget (`total_units`)."""
        return total_units(self.budget, self.steps_per_unit)

    def evaluation_points(self, eval_freq: int) -> list[tuple[int, int]]:
        """(env step, units done) of every evaluation, as SB3's evaluation callback sees them."""
        return evaluation_points(self.budget, self.steps_per_unit, eval_freq)

    def train_chunk(self, state, n_units: int) -> tuple[Any, dict]:
        """(state, metrics) after n_units more units; metrics are sums over the chunk."""
        return self._chunk(state, jnp.int32(n_units), self.train_params)

    def train_units(self, state, n_units: int) -> tuple[Any, dict]:
        """`train_chunk` for a training that does not use `state` again (a learner may write
        into it in place)."""
        return self.train_chunk(state, n_units)

    def evaluate(self, params) -> tuple[jax.Array, jax.Array]:
        return self._evaluate(params, self.eval_params)

    def eval_returns(self, params) -> np.ndarray:
        """Returns (E,) float64 of the deterministic policy on the eval seeds (`episode_returns`):
        the numba core's returns of the same actions (the learners' tests replay them)."""
        _, rewards = self.evaluate(params)
        return episode_returns(np.asarray(rewards))

    def save_state(self, path: Path | str, state) -> None:
        """Write a training state (a checkpoint's) as named arrays (`save_state`)."""
        save_state(path, state)

    def load_state(self, path: Path | str, template):
        """A training state written by `save_state`, shaped like `template` (a fresh
        `init_state` of the same settings); ValueError naming the first array of other settings."""
        return load_state(path, template, f"{self.algorithm} state")

    def load_params(self, path: Path | str, template):
        """Parameters written by `save_state`, shaped like `template`; ValueError naming the
        first array of other networks."""
        return load_state(path, template, self.agent_class.parameters)


def _path_name(path) -> str:
    parts = []
    for entry in path:
        for attribute in ("key", "idx", "name"):
            if hasattr(entry, attribute):
                parts.append(str(getattr(entry, attribute)))
                break
        else:
            parts.append(str(entry))
    return "/".join(parts)


def state_arrays(state) -> dict[str, np.ndarray]:
    """The state as {path name: numpy array}, e.g. 'params/pi/0/kernel'."""
    leaves, _ = jax.tree_util.tree_flatten_with_path(state)
    return {_path_name(path): np.asarray(leaf) for path, leaf in leaves}


def save_state(path: Path | str, state) -> None:
    """Write a state with np.savez (one array per leaf, named by its path)."""
    save_whole(Path(path), lambda target: np.savez(target, **state_arrays(state)))


def load_state(path: Path | str, template, what: str = "state"):
    """A state saved by `save_state`, shaped like `template`; read without pickle. ValueError
    naming a leaf that is missing or differs in shape or dtype (the file holds no `what` of
    these settings)."""
    with np.load(path, allow_pickle=False) as stored:
        arrays = {name: stored[name] for name in stored.files}
    leaves, treedef = jax.tree_util.tree_flatten_with_path(template)
    restored = []
    for leaf_path, leaf in leaves:
        name = _path_name(leaf_path)
        if name not in arrays:
            raise ValueError(f"{path}: no array {name!r}; it holds no {what} of these settings")
        value, expected = arrays[name], np.asarray(leaf)
        if value.shape != expected.shape or value.dtype != expected.dtype:
            raise ValueError(
                f"{path}: {name!r} is {value.dtype}{list(value.shape)}, expected {expected.dtype}{list(expected.shape)}"
            )
        restored.append(jnp.asarray(value))
    return jax.tree_util.tree_unflatten(treedef, restored)


class JaxAgent:
    """JAX parameters driven like every other agent: predict(obs, deterministic=True) ->
    (action, state), so that workloads.evaluation plays it on the Gymnasium environment
    (KeepBest, the benchmark). Only the deterministic action is offered, as SB3's evaluation
    takes it: deterministic=False raises. A subclass names itself and its jitted `act`."""

    name = "compiled"
    label = "JAX agent"
    network = ""
    """What agent.json's `network` names for this agent's parameters ('actor_critic', ...)."""
    parameters = "parameters"
    """What its parameters are, in errors ('PPO networks', 'DQN Q-network')."""
    act: Callable = staticmethod(lambda params, obs: None)
    scores: Callable = staticmethod(lambda params, obs: None)
    """The (n, 2) values `act` takes the argmax of (Q-values, action probabilities)."""

    def __init__(self, params) -> None:
        self.params = params

    @classmethod
    def template(cls, meta: Mapping[str, Any]):
        """Fresh parameters of the networks agent.json (`meta`) describes: the shapes a file
        of them is read into."""
        raise NotImplementedError

    @classmethod
    def from_file(cls, path: Path | str, meta: Mapping[str, Any]) -> JaxAgent:
        """The agent of the parameters saved at `path` (`save_state`), its networks as
        agent.json (`meta`) describes; ValueError naming the first array of other networks."""
        return cls(load_state(path, cls.template(meta), cls.parameters))

    def predict(self, obs, state=None, episode_start=None, deterministic: bool = True):
        from workloads.baselines import check_observations, near_ties

        if not deterministic:
            raise ValueError(
                f"a {self.label} acts deterministically (as SB3's evaluation does); pass deterministic=True"
            )
        batch, single = check_observations(obs, self.label)
        rows = batch.shape[0]
        if rows == 1:
            return self._one(batch)[0] if single else self._one(batch), state
        # A jitted function compiles once per shape: batches are padded to a power of two, so
        # lockstep play's chunks of any size reuse a few programs.
        padded = np.zeros((1 << (rows - 1).bit_length(), batch.shape[1]), dtype=np.float32)
        padded[:rows] = batch
        padded = jnp.asarray(padded)
        actions = np.asarray(type(self).act(self.params, padded))[:rows].astype(np.int64)
        # Row p is the action observation p gets alone: a near tie is decided alone.
        for row in near_ties(np.asarray(type(self).scores(self.params, padded))[:rows]):
            actions[row] = self._one(batch[row : row + 1])[0]
        return actions, state

    def _one(self, batch: np.ndarray) -> np.ndarray:
        return np.asarray(type(self).act(self.params, jnp.asarray(batch, jnp.float32))).astype(np.int64)
