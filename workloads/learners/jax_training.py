"""The paper's learners on the compiled backend (declared in `jax_backend`): one training job, as the SB3 backend
runs it, around a learner compiled in JAX (`jax_ppo` for ppo and ppobc, `jax_dqn` for dqn and
dqnrb; bc stays in torch, imitation's, and ppobc starts from its weights).

What the job does is the SB3 backend's, step for step of its schedule: an evaluation on the
eval seeds at every multiple of eval_freq (with the policy SB3's callback would see there,
`evaluation_points`), the best kept (`KeepBest`), a checkpoint at the first unit boundary (a
PPO update, a DQN collection round) past each multiple of checkpoint_every (`Checkpoints`: a
killed run resumes from it and ends with exactly its budget), and the paper's last step, the
final and the best policy compared on the final evaluation episodes. Between those points
the training runs as one compiled program (`train_units`), so nothing happens per step in
Python.

The artifact is `jax_params.npz`, the kept policy's parameters as named arrays (read without
pickle), with agent.json naming the backend and the networks; `loading.load_agent` plays it.
Before training, a chunk of no units and one evaluation compile the programs (or load them
from JAX's persistent cache, envs.jax_runtime); their seconds are metrics.json's `compile_s`.
Both learners are driven through one interface, `jax_arrays.CompiledLearner` (units of
training, steps per unit, evaluation points, saving and loading, the agent and its networks).
"""

from __future__ import annotations

import time
import zipfile
from pathlib import Path
from typing import TYPE_CHECKING

from envs import numerics
from workloads.artifacts import write_agent_metadata
from workloads.learners.checkpoints import Checkpoints
from workloads.learners.jax_backend import COMPILED
from workloads.learners.keep_best import KeepBest
from workloads.learners.sb3_settings import is_value_key
from workloads.learners.training_job import TrainingJob, finish, make_training_env
from workloads.run_layout import BEST_PARAMS_FILE, JAX_STATE_FILE

if TYPE_CHECKING:
    from workloads.learners.jax_arrays import CompiledLearner


def train_ppo(job: TrainingJob) -> dict:
    """PPO on the compiled backend (SB3 2.2's semantics, workloads.learners.jax_ppo)."""
    return _train_ppo(job, "ppo", warm_start=None)


def train_ppobc(job: TrainingJob) -> dict:
    """PPO on the compiled backend whose policy starts from BC run k's weights (job.bc_policy):
    BC's network is PPO's policy network, so PPO's first policy acts as BC does."""
    from workloads.learners.loading import load_bc_state

    bc_run = job.require_bc_policy("ppobc")
    return _train_ppo(job, "ppobc", warm_start=(bc_run, load_bc_state(bc_run)))


def _train_ppo(job: TrainingJob, learner: str, warm_start) -> dict:
    numerics.enter(job.settings.numerics)  # NumericsError if JAX loaded here under others
    from workloads.learners import jax_ppo

    job.run_dir.mkdir(parents=True, exist_ok=True)
    settings = job.settings.ppo
    model = jax_ppo.make_train(settings, job.train_seeds, job.eval_seeds, job.budget, job.plant)
    params, extra = None, {}
    if warm_start is not None:
        bc_run, bc_state = warm_start
        initial = model.init_state(job.settings.seed).params
        params = jax_ppo.params_from_state_dict(bc_state, settings.pi_arch, settings.vf_arch, initial=initial)
        copied = [key for key in bc_state if params["vf"] is not initial["vf"] or not is_value_key(key)]
        extra = {"warm_start_parameters": len(copied), "bc_run": str(bc_run)}
    return _train_compiled(job, learner, model, model.init_state(job.settings.seed, params), extra)


def train_dqn(job: TrainingJob) -> dict:
    """DQN on the compiled backend (SB3 2.2's semantics, workloads.learners.jax_dqn)."""
    return _train_dqn(job, "dqn", demonstrations=None)


def train_dqnrb(job: TrainingJob) -> dict:
    """DQN whose replay buffer holds the demonstrations before training starts (they count
    toward its capacity and are overwritten in turn once it is full, as in SB3)."""
    return _train_dqn(job, "dqnrb", demonstrations=job.require_demonstrations("dqnrb"))


def _train_dqn(job: TrainingJob, learner: str, demonstrations) -> dict:
    numerics.enter(job.settings.numerics)  # NumericsError if JAX loaded here under others
    from workloads.learners import jax_dqn

    job.run_dir.mkdir(parents=True, exist_ok=True)
    model = jax_dqn.make_train(job.settings.dqn, job.train_seeds, job.eval_seeds, job.budget, job.plant)
    extra = {"preloaded_transitions": len(demonstrations)} if demonstrations is not None else {}
    return _train_compiled(job, learner, model, model.init_state(job.settings.seed, demonstrations), extra)


def _train_compiled(job: TrainingJob, learner: str, model: CompiledLearner, initial, extra: dict) -> dict:
    """Train from state `initial` for the whole budget, evaluating at the learner's evaluation
    points and checkpointing when due, resuming from the run's checkpoint when it has one;
    write the run directory and return its metrics."""
    checkpoints = Checkpoints(job, learner)
    best_path = job.run_dir / BEST_PARAMS_FILE
    state = initial

    def snapshot() -> Path:
        model.save_state(best_path, state.params)
        return best_path

    keeper = KeepBest(job, learner, snapshot)
    if checkpoints.resumed is not None:
        try:
            state = model.load_state(checkpoints.resumed.directory / JAX_STATE_FILE, initial)
        except (OSError, ValueError, EOFError, KeyError, zipfile.BadZipFile) as error:
            # A truncated file, an object array (refused: no pickle), arrays of other settings.
            checkpoints.discard_resumed(f"damaged ({type(error).__name__} reading {JAX_STATE_FILE})")
    resumed = checkpoints.resumed
    extra = {**(resumed.extra if resumed is not None else {}), **extra}
    if resumed is not None:
        checkpoints.restore_keeper(keeper)
    started = time.perf_counter()
    # No units and one evaluation: the programs compile (or load from the cache) here.
    state, _ = model.train_units(state, 0)
    model.eval_returns(state.params)
    compile_s = time.perf_counter() - started
    done = model.units_done(state)
    per = model.steps_per_unit
    for step, units in [*model.evaluation_points(job.settings.eval_freq), (None, model.units)]:
        if step is not None and step <= checkpoints.last_step:
            continue  # evaluated before the checkpoint this run resumed from
        while done < units:
            target = _next_stop(done, units, per, checkpoints)
            state, _ = model.train_units(state, target - done)
            done = target
            job.report(learner, timesteps=done * per)
            if checkpoints.due(done * per) and done < model.units:
                _save_checkpoint(checkpoints, keeper, model, state, done * per, extra)
        if step is not None:
            keeper.record(step, model.eval_returns(state.params))
    final = model.agent(state.params)
    kept, record = keeper.keep_better(final, lambda path: model.agent(model.load_params(path, state.params)))
    model.save_state(job.run_dir / COMPILED.artifact, kept.params)
    best_path.unlink(missing_ok=True)
    network = {"backend": COMPILED.name, **model.network_metadata()}
    write_agent_metadata(job.run_dir, learner, make_training_env(job), COMPILED.artifact, job.plant, network)
    metrics = {"env_steps": done * per, "compile_s": compile_s, **record, **extra}
    return finish(job, learner, keeper.curve, checkpoints.started, metrics, checkpoints)


def _next_stop(done: int, until: int, steps_per_unit: int, checkpoints: Checkpoints) -> int:
    """The unit count the next chunk trains to: `until`, or earlier where a checkpoint falls
    due (the first unit boundary past a multiple of checkpoint_every)."""
    if checkpoints.every <= 0:
        return until
    step = done * steps_per_unit
    next_multiple = (step // checkpoints.every + 1) * checkpoints.every
    return min(until, -(-next_multiple // steps_per_unit))


def _save_checkpoint(checkpoints: Checkpoints, keeper: KeepBest, model: CompiledLearner, state, step: int, extra):
    def write_files(directory: Path) -> None:
        model.save_state(directory / JAX_STATE_FILE, state)

    checkpoints.save(step, keeper, {"units": model.units_done(state)}, write_files, extra)
