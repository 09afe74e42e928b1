"""The paper's learners on the compiled backend (declared in `backend`): `CompiledAdapter`
is what a learner compiled in JAX (`ppo` for ppo and ppobc, `dqn` for dqn and dqnrb;
bc stays in torch, imitation's, and ppobc starts from its weights) gives the training
lifecycle (`workloads.learners.shared.lifecycle`, which runs every backend's training jobs alike).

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
from JAX's persistent cache, envs.jax_runtime, or find them in the process); metrics.json's
`compile_s` is the seconds from building the model (its initial state's program compiled
too) to the end of those calls, the run's time not spent training, which the adapter reports
as progress once it is known (a tuning trial stopped early still says how long it compiled).
Both learners are driven through one interface, `arrays.CompiledLearner` (units of
training, steps per unit, evaluation points, saving and loading, the agent and its networks).
"""

from __future__ import annotations

import time
import zipfile
from pathlib import Path
from typing import TYPE_CHECKING

from workloads.learners.compiled.backend import COMPILED
from workloads.learners.sb3.dqn_ppo_settings import is_value_key
from workloads.learners.shared.checkpoints import Checkpoints, Resumed
from workloads.learners.shared.lifecycle import TrainingAdapter, TrainingRun, train_with
from workloads.learners.shared.training_job import TrainingJob, make_training_env
from workloads.run_layout import BEST_PARAMS_FILE, JAX_STATE_FILE

if TYPE_CHECKING:
    from workloads.learners.compiled.arrays import CompiledLearner


def train_ppo(job: TrainingJob) -> dict:
    """PPO on the compiled backend (SB3 2.2's semantics, workloads.learners.compiled.ppo)."""
    return train_with(job, "ppo", lambda run: _ppo_adapter(run, warm_start=False))


def train_ppobc(job: TrainingJob) -> dict:
    """PPO on the compiled backend whose policy starts from BC run k's weights (job.bc_policy):
    BC's network is PPO's policy network, so PPO's first policy acts as BC does."""
    job.require_bc_policy("ppobc")  # before a finished run's metrics.json is removed
    return train_with(job, "ppobc", lambda run: _ppo_adapter(run, warm_start=True))


def _ppo_adapter(run: TrainingRun, warm_start: bool) -> CompiledAdapter:
    from workloads.learners.compiled import ppo as jax_ppo

    started = time.perf_counter()
    job = run.job
    settings = job.settings.ppo
    model = jax_ppo.make_train(settings, job.train_seeds, job.eval_seeds, job.budget, job.plant)
    state, extra = model.init_state(job.settings.seed), {}
    if warm_start:
        from workloads.learners.shared.loading import load_bc_state

        bc_run = job.require_bc_policy(run.learner)
        bc_state = load_bc_state(bc_run)
        initial = state.params
        params = jax_ppo.params_from_state_dict(bc_state, settings.pi_arch, settings.vf_arch, initial=initial)
        copied = [key for key in bc_state if params["vf"] is not initial["vf"] or not is_value_key(key)]
        extra = {"warm_start_parameters": len(copied), "bc_run": str(bc_run)}
        state = model.with_params(state, params)
    return CompiledAdapter(run, model, state, extra, started)


def train_dqn(job: TrainingJob) -> dict:
    """DQN on the compiled backend (SB3 2.2's semantics, workloads.learners.compiled.dqn)."""
    return train_with(job, "dqn", lambda run: _dqn_adapter(run, demonstrations=False))


def train_dqnrb(job: TrainingJob) -> dict:
    """DQN whose replay buffer holds the demonstrations before training starts (they count
    toward its capacity and are overwritten in turn once it is full, as in SB3)."""
    job.require_demonstrations("dqnrb")  # before a finished run's metrics.json is removed
    return train_with(job, "dqnrb", lambda run: _dqn_adapter(run, demonstrations=True))


def _dqn_adapter(run: TrainingRun, demonstrations: bool) -> CompiledAdapter:
    from workloads.learners.compiled import dqn as jax_dqn

    started = time.perf_counter()
    job = run.job
    demos = job.require_demonstrations(run.learner) if demonstrations else None
    model = jax_dqn.make_train(job.settings.dqn, job.train_seeds, job.eval_seeds, job.budget, job.plant)
    extra = {"preloaded_transitions": len(demos)} if demos is not None else {}
    return CompiledAdapter(run, model, model.init_state(job.settings.seed, demos), extra, started)


class CompiledAdapter(TrainingAdapter):
    """A compiled learner trained by `lifecycle.TrainingRun` from state `initial`: chunks of
    units between its evaluation points and due checkpoints (`train`), jax_params.npz the kept
    policy's parameters. `started`: when building the model began (perf_counter), the start of
    `compile_s`."""

    artifact = COMPILED.artifact

    def __init__(self, run: TrainingRun, model: CompiledLearner, initial, extra: dict, started: float) -> None:
        self.job, self.model, self.initial, self.state, self.extra = run.job, model, initial, initial, extra
        self.best_path = self.job.run_dir / BEST_PARAMS_FILE
        self.done, self.compile_s, self.started = 0, 0.0, started

    def snapshot(self) -> Path:
        self.model.save_state(self.best_path, self.state.params)
        return self.best_path

    def restore_snapshot(self, path: Path):
        return self.model.agent(self.model.load_params(path, self.state.params))

    def restore(self, run: TrainingRun, resumed: Resumed) -> None:
        try:
            self.state = self.model.load_state(resumed.directory / JAX_STATE_FILE, self.initial)
        except (OSError, ValueError, EOFError, KeyError, zipfile.BadZipFile) as error:
            # A truncated file, an object array (refused: no pickle), arrays of other settings.
            run.checkpoints.discard_resumed(f"damaged ({type(error).__name__} reading {JAX_STATE_FILE})")

    def train(self, run: TrainingRun) -> None:
        """The whole (remaining) budget: evaluations at the learner's evaluation points (those
        before the resumed checkpoint were made before it), checkpoints at the first unit
        boundary past each multiple of checkpoint_every; TensorBoard gets each chunk's mean losses."""
        model, per = self.model, self.model.steps_per_unit
        # No units and one evaluation: the programs compile (or load from the cache) here.
        self.state, _ = model.train_units(self.state, 0)
        model.eval_returns(self.state.params)
        self.compile_s = time.perf_counter() - self.started
        self.done = model.units_done(self.state)
        run.job.report(run.learner, timesteps=self.done * per, compile_s=self.compile_s)
        for step, units in [*model.evaluation_points(self.job.settings.eval_freq), (None, model.units)]:
            if step is not None and step <= run.checkpoints.last_step:
                continue  # evaluated before the checkpoint this run resumed from
            while self.done < units:
                target = _next_stop(self.done, units, per, run.checkpoints)
                self.state, metrics = model.train_units(self.state, target - self.done)
                self.done = target
                run.scalars(self.done * per, mean_losses(metrics))
                if run.due(self.done * per) and self.done < model.units:
                    run.checkpoint(self.done * per)
            if step is not None:
                run.record(step, model.eval_returns(self.state.params))

    def checkpoint_state(self) -> dict:
        return {"units": self.model.units_done(self.state)}

    def write_checkpoint_files(self, directory: Path) -> None:
        self.model.save_state(directory / JAX_STATE_FILE, self.state)

    def final_agent(self):
        return self.model.agent(self.state.params)

    def save(self, kept, path: Path) -> None:
        self.model.save_state(path, kept.params)
        self.best_path.unlink(missing_ok=True)

    def agent_metadata(self) -> tuple[object, dict]:
        return make_training_env(self.job), {"backend": COMPILED.name, **self.model.network_metadata()}

    def metrics(self) -> dict:
        return {"env_steps": self.done * self.model.steps_per_unit, "compile_s": self.compile_s}


def mean_losses(metrics: dict) -> dict:
    """A chunk's losses per gradient step ('train/<name>'), from its sums (none without a step)."""
    steps = float(metrics["gradient_steps"])
    if steps <= 0:
        return {}
    return {f"train/{name}": float(value) / steps for name, value in metrics.items() if name.endswith("loss")}


def _next_stop(done: int, until: int, steps_per_unit: int, checkpoints: Checkpoints) -> int:
    """The unit count the next chunk trains to: `until`, or earlier where a checkpoint falls
    due (the first unit boundary past a multiple of checkpoint_every)."""
    if checkpoints.every <= 0:
        return until
    step = done * steps_per_unit
    next_multiple = (step // checkpoints.every + 1) * checkpoints.every
    return min(until, -(-next_multiple // steps_per_unit))
