"""What the compiled learners share outside their algorithms: a training state (any pytree of
arrays) written and read as named arrays, and an agent over a jitted action function.

A state is saved with np.savez, one array per leaf named by its path ('params/pi/0/kernel'),
and read back with allow_pickle=False into the shape of a template (a fresh state of the same
settings), so a file of other settings is refused naming the first array that differs.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np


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
    with open(path, "wb") as file:
        np.savez(file, **state_arrays(state))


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

    def __init__(self, params) -> None:
        self.params = params

    def predict(self, obs, state=None, episode_start=None, deterministic: bool = True):
        from workloads.baselines import check_observations

        if not deterministic:
            raise ValueError(
                f"a {self.label} acts deterministically (as SB3's evaluation does); pass deterministic=True"
            )
        batch, single = check_observations(obs, self.label)
        actions = np.asarray(type(self).act(self.params, jnp.asarray(batch, jnp.float32))).astype(np.int64)
        return (actions[0] if single else actions), state
