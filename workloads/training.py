"""What every learner shares: settings, the training environment, periodic evaluation that
keeps the best model, the final-versus-best choice of the paper, and the run directory."""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from importlib import metadata
from pathlib import Path

import gymnasium as gym
import numpy as np

from envs import ENV_ID, HORIZON
from envs.params import PlantParams
from workloads.episodes import play

Progress = Callable[[dict], None]


@dataclass(frozen=True)
class BCSettings:
    """Behavioural cloning with imitation's BC (its default 32x32 MLP policy)."""

    epochs: int = 100
    """Passes over the demonstration transitions."""
    batch_size: int = 256
    """Transitions per gradient step."""
    learning_rate: float = 1e-3
    """Adam learning rate (imitation's default)."""
    ent_weight: float = 1e-3
    """Weight of the entropy bonus in the BC loss (imitation's default)."""
    l2_weight: float = 0.0
    """Weight of the L2 penalty on the policy's parameters."""

    def __post_init__(self) -> None:
        _positive(self, "epochs", "batch_size")
        _positive_float(self, "learning_rate")


@dataclass(frozen=True)
class DQNSettings:
    """stable-baselines3 DQN; the defaults are SB3 2.2's."""

    learning_rate: float = 1e-4
    buffer_size: int = 1_000_000
    """Replay capacity (transitions); demonstrations preloaded by dqnrb count towards it."""
    learning_starts: int = 50_000
    """Environment steps before the first gradient step."""
    batch_size: int = 32
    gamma: float = 0.99
    train_freq: int = 4
    """Environment steps between gradient steps."""
    gradient_steps: int = 1
    target_update_interval: int = 10_000
    """Environment steps between target-network copies."""
    exploration_fraction: float = 0.1
    """Share of the budget over which epsilon falls from its initial to its final value."""
    exploration_initial_eps: float = 1.0
    exploration_final_eps: float = 0.05
    net_arch: tuple[int, ...] = (64, 64)
    """Hidden layers of the Q-network."""

    def __post_init__(self) -> None:
        _positive(self, "buffer_size", "batch_size", "train_freq", "gradient_steps", "target_update_interval")
        _positive_float(self, "learning_rate")
        if self.learning_starts < 0:
            raise ValueError(f"learning_starts must be at least 0, got {self.learning_starts}")
        for name in ("gamma", "exploration_fraction", "exploration_initial_eps", "exploration_final_eps"):
            _probability(self, name)

    def sb3_kwargs(self) -> dict:
        kwargs = asdict(self)
        kwargs["policy_kwargs"] = {"net_arch": list(kwargs.pop("net_arch"))}
        return kwargs


@dataclass(frozen=True)
class PPOSettings:
    """stable-baselines3 PPO as the paper ran it: pi=[32, 32], vf=[32, 32], ent_coef 0.01."""

    learning_rate: float = 3e-4
    n_steps: int = 2048
    """Environment steps per rollout."""
    batch_size: int = 64
    n_epochs: int = 10
    gamma: float = 0.99
    gae_lambda: float = 0.95
    clip_range: float = 0.2
    ent_coef: float = 0.01
    vf_coef: float = 0.5
    pi_arch: tuple[int, ...] = (32, 32)
    """Hidden layers of the policy network (BC's default policy has the same)."""
    vf_arch: tuple[int, ...] = (32, 32)
    """Hidden layers of the value network."""

    def __post_init__(self) -> None:
        _positive(self, "n_steps", "batch_size", "n_epochs")
        _positive_float(self, "learning_rate")
        for name in ("gamma", "gae_lambda", "clip_range"):
            _probability(self, name)
        if self.ent_coef < 0 or self.vf_coef < 0:
            raise ValueError("ent_coef and vf_coef must be at least 0")

    def sb3_kwargs(self) -> dict:
        kwargs = asdict(self)
        kwargs["policy_kwargs"] = {"net_arch": {"pi": list(kwargs.pop("pi_arch")), "vf": list(kwargs.pop("vf_arch"))}}
        return kwargs


@dataclass(frozen=True)
class DemoDQNSettings:
    """How the demonstrations enter DQN's updates."""

    demo_share: float = 0.5
    """Share of every batch drawn from the demonstrations (0.5: symmetric sampling)."""
    margin: float = 0.8
    """dqfd: margin of the supervised loss for actions other than the demonstrated one."""
    margin_weight: float = 1.0
    """dqfd: weight of the large-margin loss."""
    n_step: int = 10
    """dqfd: steps of the n-step return."""
    n_step_weight: float = 1.0
    """dqfd: weight of the n-step TD loss."""
    l2: float = 1e-5
    """dqfd: weight decay of the Q-network."""
    pretrain_steps: int = 10_000
    """dqfd: gradient steps on the demonstrations alone before any interaction."""

    def __post_init__(self) -> None:
        if not 0.0 < self.demo_share <= 1.0:
            raise ValueError(f"demo_share must be in (0, 1], got {self.demo_share}")
        if self.margin < 0 or self.margin_weight < 0 or self.n_step_weight < 0 or self.l2 < 0:
            raise ValueError("margin, margin_weight, n_step_weight and l2 must be at least 0")
        if self.n_step < 1 or self.pretrain_steps < 0:
            raise ValueError("n_step must be at least 1 and pretrain_steps at least 0")


@dataclass(frozen=True)
class PPOKLSettings:
    """ppobc_kl: the KL penalty towards the BC policy (its PPO knobs are those of `ppo`)."""

    kl_coef: float = 0.5
    """Initial weight of KL(pi || pi_BC) in PPO's loss."""
    kl_decay_fraction: float = 0.25
    """Share of the budget over which the weight falls linearly to 0."""

    def __post_init__(self) -> None:
        if self.kl_coef < 0:
            raise ValueError(f"kl_coef must be at least 0, got {self.kl_coef}")
        _probability(self, "kl_decay_fraction")


@dataclass(frozen=True)
class BCPISettings:
    """bcpi: BC, then approximate policy iteration on branched rollouts (beyond the paper)."""

    simulator_steps: int = 0
    """Plant steps bcpi may simulate, branches included; 0 means train.timesteps, the budget
    of the other learners (--timesteps overrides both)."""
    seeds_per_iteration: int = 100
    """Episodes (fresh train seeds) per policy-iteration step."""
    branches_per_episode: int = 0
    """Steps of each episode where a branch takes the other mode (drawn at random); 0 means
    every step."""
    epochs: int = 20
    """Passes over all labelled states after each iteration."""
    batch_size: int = 256
    """States per gradient step."""
    learning_rate: float = 1e-3
    """Adam learning rate of the classifier (BC's default)."""

    def __post_init__(self) -> None:
        if self.simulator_steps < 0:
            raise ValueError(f"simulator_steps must be at least 0, got {self.simulator_steps}")
        _positive(self, "seeds_per_iteration", "epochs", "batch_size")
        _positive_float(self, "learning_rate")
        if self.branches_per_episode < 0:
            raise ValueError(f"branches_per_episode must be at least 0, got {self.branches_per_episode}")


@dataclass(frozen=True)
class TrainSettings:
    """Budgets, evaluation and the learners' hyperparameters."""

    timesteps: int = 1_000_000
    """Environment steps per RL learner (the paper's budget)."""
    eval_freq: int = 10_000
    """Environment steps between evaluations on the eval seeds (deterministic actions)."""
    final_eval_episodes: int = 10
    """Evaluation episodes on which the final and the best model are compared at the end."""
    seed: int = 0
    """Seed of every learner (networks, exploration, the environment's seed draws)."""
    torch_threads: int = 1
    """Threads torch may use in one training task."""
    bc: BCSettings = field(default_factory=BCSettings)
    dqn: DQNSettings = field(default_factory=DQNSettings)
    ppo: PPOSettings = field(default_factory=PPOSettings)
    demo_dqn: DemoDQNSettings = field(default_factory=DemoDQNSettings)
    """dqn_sym and dqfd (beyond the paper); their DQN knobs are those of `dqn`."""
    ppo_kl: PPOKLSettings = field(default_factory=PPOKLSettings)
    """ppobc_kl (beyond the paper)."""
    bcpi: BCPISettings = field(default_factory=BCPISettings)
    """bcpi (beyond the paper)."""

    def __post_init__(self) -> None:
        _positive(self, "timesteps", "eval_freq", "final_eval_episodes", "torch_threads")


def _positive(settings, *names: str) -> None:
    for name in names:
        value = getattr(settings, name)
        if value < 1:
            raise ValueError(f"{name} must be at least 1, got {value}")


def _positive_float(settings, name: str) -> None:
    value = getattr(settings, name)
    if not value > 0:
        raise ValueError(f"{name} must be above 0, got {value}")


def _probability(settings, name: str) -> None:
    value = getattr(settings, name)
    if not 0.0 <= value <= 1.0:
        raise ValueError(f"{name} must be in [0, 1], got {value}")


@dataclass(frozen=True)
class TrainingJob:
    """Everything a learner needs besides its own settings."""

    run_dir: Path
    settings: TrainSettings
    train_seeds: Sequence[int]
    eval_seeds: Sequence[int]
    plant: PlantParams = field(default_factory=PlantParams)
    demonstrations: object | None = None
    """imitation.data.types.Transitions for the learners that use demonstrations."""
    demo_fingerprint: dict | None = None
    bc_policy: Path | None = None
    """BC artifact directory, for ppobc."""
    progress: Progress | None = None
    timesteps: int | None = None
    """Overrides settings.timesteps when given."""

    @property
    def budget(self) -> int:
        return self.timesteps if self.timesteps is not None else self.settings.timesteps


def bcpi_budget(settings: TrainSettings, timesteps: int | None = None) -> int:
    """Plant steps bcpi may simulate: the --timesteps override, else bcpi.simulator_steps,
    else train.timesteps."""
    if timesteps is not None:
        return timesteps
    return settings.bcpi.simulator_steps or settings.timesteps


def make_training_env(job: TrainingJob) -> gym.Env:
    """SortingPlant-v0 whose reset() draws scenario seeds from the train seeds."""
    return gym.make(ENV_ID, seed_pool=list(job.train_seeds), params=job.plant)


def evaluate(agent, seeds: Sequence[int], plant: PlantParams | None = None) -> np.ndarray:
    """Returns of `agent` (deterministic actions) on one 100-step episode per seed."""
    return np.array([play(agent, seed, HORIZON, plant).episode_return for seed in seeds])


class LearningCurve:
    """Evaluations during training: (timesteps, mean, std, wall seconds)."""

    def __init__(self) -> None:
        self.rows: list[dict] = []
        self.started = time.perf_counter()

    def add(self, timesteps: int, returns: np.ndarray) -> dict:
        row = {
            "timesteps": int(timesteps),
            "eval_mean": float(np.mean(returns)),
            "eval_std": float(np.std(returns)),
            "wall_s": time.perf_counter() - self.started,
        }
        self.rows.append(row)
        return row

    def write(self, run_dir: Path) -> None:
        import pyarrow as pa
        import pyarrow.csv as pacsv
        import pyarrow.parquet as pq

        table = pa.Table.from_pylist(self.rows) if self.rows else pa.table({"timesteps": pa.array([], pa.int64())})
        pq.write_table(table, run_dir / "learning_curve.parquet")
        pacsv.write_csv(table, run_dir / "learning_curve.csv")

    @property
    def best(self) -> dict | None:
        return max(self.rows, key=lambda r: r["eval_mean"]) if self.rows else None


def package_version() -> str:
    try:
        return metadata.version("evodemo")
    except metadata.PackageNotFoundError:
        return "unknown"


def space_description(env: gym.Env) -> dict:
    """What load_agent compares before it unpickles anything."""
    obs, act = env.observation_space, env.action_space
    return {
        "observation_space": {"shape": list(obs.shape), "low": obs.low.tolist(), "high": obs.high.tolist()},
        "action_space": {"n": int(act.n)},
    }


def write_json(path: Path, payload: dict) -> None:
    """Write JSON whole under a temporary name, then rename (never half a file)."""
    temporary = path.with_name(f".{path.name}.tmp")
    temporary.write_text(json.dumps(payload, indent=2, default=_json_default) + "\n")
    temporary.replace(path)


def _json_default(value):
    if isinstance(value, (np.integer, np.floating)):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, Path):
        return str(value)
    raise TypeError(f"cannot write {type(value).__name__} as JSON")
