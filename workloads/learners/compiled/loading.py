"""Loading a run of the compiled backend (workloads.learners.compiled.backend): its kept
parameters (`jax_params.npz`) as the agent of the networks agent.json describes; the
backend's loader."""

from __future__ import annotations

from pathlib import Path

from workloads.artifacts import AGENT_FILE, AgentLoadError
from workloads.learners.shared.loading import DAMAGED
from workloads.run_layout import JAX_PARAMS_FILE


def _check_architecture(run_dir: Path, meta: dict) -> None:
    """AgentLoadError naming agent.json when a network it describes is not a list of at most
    MAX_LAYERS whole widths from 1 to MAX_LAYER_WIDTH (the limits of the settings that train one)."""
    from workloads.learners.shared.train_settings import MAX_LAYER_WIDTH, MAX_LAYERS

    for field in ("pi_arch", "vf_arch", "net_arch"):
        if field not in meta:
            continue
        widths = meta[field]
        plain = isinstance(widths, list) and 0 < len(widths) <= MAX_LAYERS
        if not plain or not all(type(w) is int and 1 <= w <= MAX_LAYER_WIDTH for w in widths):
            raise AgentLoadError(
                f"{Path(run_dir) / AGENT_FILE}: {field} is {widths!r}, not a list of at most {MAX_LAYERS} layer widths "
                f"from 1 to {MAX_LAYER_WIDTH}; it is damaged or foreign, retrain the run"
            )


def load_compiled_agent(run_dir: Path, learner: str, meta: dict):
    """The agent of a run the compiled backend trained (workloads.learners.compiled.backend): its
    kept parameters, of the networks agent.json (`meta`) describes; AgentLoadError when they
    are missing, damaged or of other networks."""
    _check_architecture(run_dir, meta)
    path = run_dir / JAX_PARAMS_FILE
    if not path.is_file():
        raise AgentLoadError(f"{run_dir}: no {JAX_PARAMS_FILE}; the run directory is incomplete, retrain it")
    try:
        return _jax_agent(path, meta)
    except (OSError, *DAMAGED) as error:
        raise AgentLoadError(
            f"{path}: damaged, or not the parameters agent.json describes ({type(error).__name__}); retrain it"
        ) from None


def _jax_agent(path: Path, meta: dict):
    """The agent of a compiled run's parameters at `path`, its networks as agent.json (`meta`)
    says; ValueError when the file holds other networks."""
    from workloads.learners.compiled import dqn as jax_dqn
    from workloads.learners.compiled import ppo as jax_ppo

    for agent_class in (jax_ppo.JaxPolicyAgent, jax_dqn.JaxQAgent):
        if meta.get("network") == agent_class.network:
            return agent_class.from_file(path, meta)
    raise ValueError(f"unknown network {meta.get('network')!r}")
