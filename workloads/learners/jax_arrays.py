"""What the compiled learners share outside their algorithms: their settings read from the
SB3 backend's, the compiled programs of one plant and seed pools with the evaluation on the
eval seeds, a training state (any pytree of arrays) written and read as named arrays, and an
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
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from workloads.folder_files import save_whole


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


@dataclass(frozen=True)
class CompiledLearner:
    """The compiled programs of one learner for one plant, seed pools and settings: `config`
    (the learner's settings), the scenarios of the training and of the eval seeds, `budget`
    env steps, and the jitted init, chunk and evaluation programs; a learner's make_train
    builds its subclass. evaluate(params) -> (actions (E, T) int32, rewards (E, T) float32)
    of the deterministic policy, one episode per eval seed from a reset."""

    config: Any
    train_params: Any
    eval_params: Any
    eval_seeds: tuple[int, ...]
    budget: int
    _init: Any
    _chunk: Any
    _evaluate: Any

    def evaluate(self, params) -> tuple[jax.Array, jax.Array]:
        return self._evaluate(params, self.eval_params)

    def eval_returns(self, params) -> np.ndarray:
        """Returns (E,) float64 of the deterministic policy on the eval seeds (`episode_returns`):
        the numba core's returns of the same actions (the learners' tests replay them)."""
        _, rewards = self.evaluate(params)
        return episode_returns(np.asarray(rewards))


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

    name = "jax"
    label = "JAX agent"
    act: Callable = staticmethod(lambda params, obs: None)
    scores: Callable = staticmethod(lambda params, obs: None)
    """The (n, 2) values `act` takes the argmax of (Q-values, action probabilities)."""

    def __init__(self, params) -> None:
        self.params = params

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
