"""The paper's reinforcement learners on stable-baselines3: DQN, DQN with a demonstration-
preloaded replay buffer (dqnrb), PPO, and PPO warm-started from BC (ppobc).

Each trains on SortingPlant-v0 (scenario seeds from the train seeds), evaluates every
`eval_freq` steps on the eval seeds keeping the best model, compares the final and the best
model at the end and keeps the better one, and writes the run directory
(`workloads.artifacts` says what it holds): `SB3Adapter` is what SB3 gives the training
lifecycle (`workloads.learners.shared.lifecycle`), which owns the rest.

Each checkpoints at the first rollout boundary past every `checkpoint_every` env steps
(after the gradient steps of the steps collected so far): model.zip (`model.save`: networks,
optimiser, step counter, episode and update counts, the exploration schedule's position),
replay_buffer.pkl for the DQN family (`save_replay_buffer`, preloaded demonstrations
included), best_model.zip, and in state.pt the global generators, the action space's and
the training environment's generators (the latter draws the scenario seeds) and what a
subclass or callback keeps besides (`checkpoint_state`). A rerun resumes with
`learn(remaining, reset_num_timesteps=False)`: the budget and the evaluation schedule
continue from the step counter. The episode in progress at the checkpoint is not resumed:
the resumed run starts a new one (its scenario drawn by the restored generator), so the
resumed run equals an uninterrupted one in its budget and schedule, not bit for bit.

Their settings and registry entries are in `dqn_ppo_settings`.
"""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import numpy as np
import torch

from envs.settings import SettingError
from workloads.demos import Transitions
from workloads.folder_files import save_whole
from workloads.learners.sb3.dqn_ppo_settings import DQNSettings as DQNSettings
from workloads.learners.sb3.dqn_ppo_settings import PPOSettings as PPOSettings
from workloads.learners.sb3.dqn_ppo_settings import is_value_key
from workloads.learners.shared.checkpoints import Checkpoints, Resumed
from workloads.learners.shared.keep_best import KeepBest
from workloads.learners.shared.lifecycle import TrainingAdapter, TrainingRun, train_with
from workloads.learners.shared.loading import load_bc_state
from workloads.learners.shared.training_job import TrainingJob, make_training_env
from workloads.run_layout import SB3_BEST_MODEL_FILE, SB3_MODEL_FILE, TENSORBOARD_DIR

REPLAY_BUFFER_FILE = "replay_buffer.pkl"
# What learn(reset_num_timesteps=False) continues from besides the networks and optimiser:
# counters, the exploration schedule's position and the episode statistics (saved with the model).
RESUMED_ATTRIBUTES = (
    "num_timesteps",
    "_episode_num",
    "_n_updates",
    "_n_calls",
    "exploration_rate",
    "_current_progress_remaining",
    "ep_info_buffer",
    "ep_success_buffer",
)

# What a model.zip holds pickled by reference to a class of this project: ppobc_kl's policy
# class, the demonstration settings of dqn_sym and dqfd. A checkpoint or best_model.zip written
# before that class's module moved (workloads/learners/ in folders) would not unpickle, so
# reading back an archive a model wrote takes them from the model, which holds the same ones.
PROJECT_VALUES = ("policy_class", "demo_settings")


def project_values(model) -> dict:
    """custom_objects for reading back an archive `model` (or one built as it was) wrote: its
    own values of PROJECT_VALUES; every other value is read from the archive."""
    return {name: getattr(model, name) for name in PROJECT_VALUES if hasattr(model, name)}


class SB3Adapter(TrainingAdapter):
    """An SB3 model trained by `lifecycle.TrainingRun`: `learn` for the job's budget with an
    evaluation every eval_freq steps (the best saved as best_model.zip, the mean return in
    SB3's TensorBoard log) and a checkpoint at the first rollout start past each multiple of
    checkpoint_every; the kept model is model.zip.

    `callbacks` and the model may keep state across a resume with checkpoint_state() and
    restore_checkpoint_state(state); `extra` is the setup record (a resumed run keeps the one
    its checkpoint recorded, updated by what is given)."""

    artifact = SB3_MODEL_FILE

    def __init__(self, run: TrainingRun, model, extra: dict | None = None, callbacks: list | None = None) -> None:
        import stable_baselines3

        self.job, self.learner, self.model = run.job, run.learner, model
        # A subclass (DemoDQN, a PPO with a KL policy) is saved and loaded as its SB3 class.
        self.model_class = getattr(stable_baselines3, _algorithm(model))
        self.extra = dict(extra or {})
        self.callbacks = list(callbacks or [])
        self.best_path = self.job.run_dir / SB3_BEST_MODEL_FILE

    def scalars(self, step: int, values: dict) -> None:
        for tag, value in values.items():
            self.model.logger.record(tag, value)

    def snapshot(self) -> Path:
        self.model.save(self.best_path)
        return self.best_path

    def restore_snapshot(self, path: Path):
        return self.model_class.load(path, device="cpu", custom_objects=project_values(self.model))

    def restore(self, run: TrainingRun, resumed: Resumed) -> None:
        restore_sb3(self.model, resumed, self.callbacks)

    def train(self, run: TrainingRun) -> None:
        model, resumed = self.model, run.resumed
        model.learn(
            total_timesteps=self.job.budget - model.num_timesteps if resumed is not None else self.job.budget,
            callback=[sb3_eval_callback(run), sb3_checkpoint_callback(run), *self.callbacks],
            tb_log_name=self.learner,
            reset_num_timesteps=resumed is None,
        )

    def checkpoint_state(self) -> dict:
        return sb3_checkpoint_state(self.model, self.callbacks)

    def write_checkpoint_files(self, directory: Path) -> None:
        write_sb3_checkpoint_files(self.model, directory)

    def final_agent(self):
        return self.model

    def save(self, kept, path: Path) -> None:
        save_whole(path, kept.save)

    def agent_metadata(self) -> tuple[object, dict]:
        return self.model.get_env(), {"algorithm": self.model_class.__name__}

    def metrics(self) -> dict:
        return {"env_steps": self.model.num_timesteps}


def sb3_eval_callback(run: TrainingRun):
    """An SB3 callback: an evaluation every eval_freq steps (`TrainingRun.evaluate`)."""
    from stable_baselines3.common.callbacks import BaseCallback

    every = run.job.settings.eval_freq

    class EvaluateAndKeepBest(BaseCallback):
        def _on_step(self) -> bool:
            if self.num_timesteps % every == 0:
                run.evaluate(self.model, self.num_timesteps)
            return True

    return EvaluateAndKeepBest()


def sb3_checkpoint_callback(run: TrainingRun):
    """An SB3 callback that checkpoints at the start of a rollout when one is due: there the
    steps collected so far are stored and trained on, and nothing is half done."""
    from stable_baselines3.common.callbacks import BaseCallback

    class CheckpointOnSchedule(BaseCallback):
        def _on_rollout_start(self) -> None:
            if run.due(self.model.num_timesteps):
                run.checkpoint(self.model.num_timesteps)

        def _on_step(self) -> bool:
            return True

    return CheckpointOnSchedule()


def sb3_checkpoint_state(model, callbacks: list) -> dict:
    """What state.pt keeps of an SB3 training besides model.zip (see the module's docstring)."""
    return {
        "model": model.checkpoint_state() if hasattr(model, "checkpoint_state") else {},
        "callbacks": {type(c).__name__: c.checkpoint_state() for c in callbacks if hasattr(c, "checkpoint_state")},
        "action_space_rng": model.action_space.np_random.bit_generator.state,
        "env_rngs": [env.unwrapped.np_random.bit_generator.state for env in model.get_env().envs],
    }


def write_sb3_checkpoint_files(model, directory: Path) -> None:
    """model.zip, and replay_buffer.pkl for the DQN family, of a checkpoint."""
    from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm

    model.save(directory / SB3_MODEL_FILE)
    if isinstance(model, OffPolicyAlgorithm):
        model.save_replay_buffer(directory / REPLAY_BUFFER_FILE)


def save_sb3_checkpoint(checkpoints: Checkpoints, keeper: KeepBest, model, callbacks: list, extra: dict) -> None:
    """Publish a checkpoint of `model` at its step counter outside a `TrainingRun` (what a
    run's checkpoint holds: benchmarks/bench_checkpoints.py measures it)."""
    state = sb3_checkpoint_state(model, callbacks)
    checkpoints.save(model.num_timesteps, keeper, state, lambda d: write_sb3_checkpoint_files(model, d), extra)


def restore_sb3(model, resumed: Resumed, callbacks: list) -> None:
    """Bring a freshly built `model` (and its callbacks) to the checkpoint's state; the
    episode in progress then is restarted (a new episode whose scenario the restored
    environment generator draws)."""
    from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
    from stable_baselines3.common.save_util import load_from_zip_file

    archive = resumed.directory / SB3_MODEL_FILE
    data, params, _ = load_from_zip_file(archive, device="cpu", custom_objects=project_values(model))
    model.set_parameters(params, exact_match=True, device="cpu")
    for name in RESUMED_ATTRIBUTES:
        if name in data:
            setattr(model, name, data[name])
    if isinstance(model, OffPolicyAlgorithm):
        model.load_replay_buffer(resumed.directory / REPLAY_BUFFER_FILE)
    state = resumed.state
    if hasattr(model, "restore_checkpoint_state"):
        model.restore_checkpoint_state(state["model"])
    for callback in callbacks:
        if hasattr(callback, "restore_checkpoint_state"):
            callback.restore_checkpoint_state(state["callbacks"][type(callback).__name__])
    env = model.get_env()
    # The first reset uses the seed the model was built with (as a fresh run's does); the
    # environment's generator is restored after it, so the new episode's scenario is drawn.
    env.reset()
    for wrapped, generator_state in zip(env.envs, state["env_rngs"], strict=True):
        wrapped.unwrapped.np_random.bit_generator.state = generator_state
    model.action_space.np_random.bit_generator.state = state["action_space_rng"]
    model._last_obs = env.reset()
    model._last_episode_starts = np.ones((env.num_envs,), dtype=bool)


def _algorithm(model) -> str:
    """'DQN' or 'PPO': the stable-baselines3 class a model (or a subclass of it) loads as."""
    for cls in type(model).__mro__:
        if cls.__name__ in ("DQN", "PPO") and cls.__module__.startswith("stable_baselines3"):
            return cls.__name__
    raise SettingError("algorithm", f"{type(model).__name__} is neither an SB3 DQN nor a PPO")


def sb3_model(job: TrainingJob, algorithm: str, policy="MlpPolicy", model_class=None, **extra):
    """A fresh stable-baselines3 DQN or PPO (or `model_class`, a subclass) on the training
    environment, with the job's settings and `extra` constructor arguments."""
    import stable_baselines3

    settings = job.settings.dqn if algorithm == "DQN" else job.settings.ppo
    env = make_training_env(job)
    if algorithm == "DQN" and settings.horizon_as_termination:
        env = HorizonAsTermination(env)
    return (model_class or getattr(stable_baselines3, algorithm))(
        policy,
        env,
        seed=job.settings.seed,
        device="cpu",
        verbose=0,
        tensorboard_log=str(job.run_dir / TENSORBOARD_DIR),
        **settings.sb3_kwargs(),
        **extra,
    )


def train_dqn(job: TrainingJob) -> dict:
    """DQN from scratch (SB3 defaults)."""
    return train_with(job, "dqn", lambda run: SB3Adapter(run, sb3_model(job, "DQN")))


class HorizonAsTermination(gym.Wrapper):
    """The published code's episode end: a truncation at the horizon reported as a termination."""

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        return obs, reward, terminated or truncated, False, info


def preload_replay_buffer(model, demonstrations: Transitions, horizon_as_termination: bool = False) -> int:
    """Add every demonstration transition to a DQN's replay buffer before learning.

    A step cut by the horizon is stored as SB3 stores a time-limit truncation (done with
    `TimeLimit.truncated`, so the target still bootstraps), not as a terminal state; with
    `horizon_as_termination`, as a terminal state (the published code's flags).
    Returns the number of transitions added.
    """
    buffer = model.replay_buffer
    if not buffer.handle_timeout_termination:
        raise ValueError("the replay buffer must handle time-limit truncation to store demonstrations faithfully")
    for i in range(len(demonstrations)):
        truncated = bool(demonstrations.truncated[i]) and not horizon_as_termination
        buffer.add(
            demonstrations.obs[i][None, :],
            demonstrations.next_obs[i][None, :],
            np.array([[demonstrations.action[i]]]),
            np.array([demonstrations.reward[i]]),
            np.array([bool(demonstrations.terminated[i] or demonstrations.truncated[i])]),
            [{"TimeLimit.truncated": truncated}],
        )
    return len(demonstrations)


def train_dqnrb(job: TrainingJob) -> dict:
    """DQN whose replay buffer holds every demonstration transition before the first update
    (a resumed run's buffer comes from its checkpoint)."""

    def build(run: TrainingRun) -> SB3Adapter:
        demonstrations = job.require_demonstrations("dqnrb")
        model = sb3_model(job, "DQN")
        extra = {}
        if run.resumed is None:
            extra["preloaded_transitions"] = preload_replay_buffer(
                model, demonstrations, job.settings.dqn.horizon_as_termination
            )
        return SB3Adapter(run, model, extra)

    job.require_demonstrations("dqnrb")  # before a finished run's metrics.json is removed
    return train_with(job, "dqnrb", build)


def train_ppo(job: TrainingJob) -> dict:
    """PPO from scratch with pi=[32, 32], vf=[32, 32], ent_coef 0.01."""
    return train_with(job, "ppo", lambda run: SB3Adapter(run, sb3_model(job, "PPO")))


def copy_bc_into_ppo(bc_state: dict[str, torch.Tensor], ppo_policy) -> list[str]:
    """Load BC's parameters into a PPO policy; every parameter of BC's policy network must
    have a PPO counterpart of the same shape (ValueError naming the first that does not).
    BC's value network is copied when PPO's has its shape, and otherwise PPO keeps its own
    initialisation, so that a PPOBC may have a value network of another width than BC's
    (BC never trained its own: `is_value_key`). Returns the keys copied."""
    target = ppo_policy.state_dict()
    value_fits = all(
        key in target and tuple(target[key].shape) == tuple(tensor.shape)
        for key, tensor in bc_state.items()
        if is_value_key(key)
    )
    copied = {}
    for key, tensor in bc_state.items():
        if is_value_key(key) and not value_fits:
            continue
        if key not in target:
            raise ValueError(f"BC parameter {key!r} has no counterpart in the PPO policy; the architectures differ")
        if tuple(target[key].shape) != tuple(tensor.shape):
            raise ValueError(
                f"BC parameter {key!r} has shape {tuple(tensor.shape)} but PPO's has {tuple(target[key].shape)}"
            )
        copied[key] = tensor
    ppo_policy.load_state_dict({**target, **copied})
    return sorted(copied)


def train_ppobc(job: TrainingJob) -> dict:
    """PPO whose policy starts from the BC policy's weights (the BC run in job.bc_policy)."""

    def build(run: TrainingRun) -> SB3Adapter:
        bc_run = job.require_bc_policy("ppobc")
        model = sb3_model(job, "PPO")
        copied = copy_bc_into_ppo(load_bc_state(bc_run), model.policy)
        return SB3Adapter(run, model, {"warm_start_parameters": len(copied), "bc_run": str(job.bc_policy)})

    job.require_bc_policy("ppobc")  # before a finished run's metrics.json is removed
    return train_with(job, "ppobc", build)
