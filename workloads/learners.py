"""The paper's five learners (bc, dqn, dqnrb, ppo, ppobc) and those beyond it (dqn_sym, dqfd,
ppobc_kl, bcpi).

Each `train_<name>(job)` trains on SortingPlant-v0 (scenario seeds from the train seeds),
evaluates every `eval_freq` steps on the eval seeds keeping the best model, compares the
final and the best model at the end and keeps the better one, and writes the run
directory (see `workloads.agents` for what it holds).
"""

from __future__ import annotations

import copy
import time
from pathlib import Path

import numpy as np
import torch

from envs import ENV_ID, HORIZON
from workloads.agents import AGENT_FILE, BC_POLICY_FILE, SB3_MODEL_FILE
from workloads.demos import Transitions
from workloads.training import (
    LearningCurve,
    TrainingJob,
    bcpi_budget,
    evaluate,
    make_training_env,
    package_version,
    space_description,
    write_json,
)

PROGRESS_EVERY = 2_000


class MissingDemonstrationsError(ValueError):
    """A learner that learns from demonstrations was given none."""


def _require_demonstrations(job: TrainingJob, learner: str) -> Transitions:
    if job.demonstrations is None or len(job.demonstrations) == 0:
        raise MissingDemonstrationsError(
            f"{learner} learns from demonstrations and none were given; generate them first "
            "(evodemo demos generate --config ...)"
        )
    return job.demonstrations


def _prepare(job: TrainingJob) -> None:
    torch.set_num_threads(job.settings.torch_threads)
    job.run_dir.mkdir(parents=True, exist_ok=True)


def _report(job: TrainingJob, learner: str, **fields) -> None:
    if job.progress is not None:
        job.progress({"learner": learner, **fields})


def _write_agent_metadata(job: TrainingJob, learner: str, env, artifact: str, extra: dict | None = None) -> None:
    write_json(
        job.run_dir / AGENT_FILE,
        {
            "learner": learner,
            "env_id": ENV_ID,
            "artifact": artifact,
            "package_version": package_version(),
            "plant": job.plant.to_dict(),
            **space_description(env),
            **(extra or {}),
        },
    )


def _finish(job: TrainingJob, learner: str, curve: LearningCurve, started: float, extra: dict) -> dict:
    curve.write(job.run_dir)
    best = curve.best
    metrics = {
        "learner": learner,
        "timesteps": job.budget,
        "wall_s": time.perf_counter() - started,
        "best_eval_return_during_training": best["eval_mean"] if best else None,
        "demonstrations": job.demo_fingerprint,
        **extra,
    }
    if metrics.get("env_steps") and metrics["wall_s"] > 0:
        metrics["env_steps_per_s"] = metrics["env_steps"] / metrics["wall_s"]
    write_json(job.run_dir / "metrics.json", metrics)
    _report(
        job,
        learner,
        timesteps=metrics["timesteps"] or job.budget,
        done=True,
        eval_return=metrics.get("kept_eval_return"),
    )
    return metrics


def _sb3_eval_callback(job: TrainingJob, learner: str, curve: LearningCurve):
    from stable_baselines3.common.callbacks import BaseCallback

    eval_seeds = list(job.eval_seeds)

    class EvaluateAndKeepBest(BaseCallback):
        """Every eval_freq steps: deterministic returns on the eval seeds; the best model is saved."""

        def __init__(self) -> None:
            super().__init__()
            self.best_mean = -np.inf

        def _on_step(self) -> bool:
            steps = self.num_timesteps
            if steps % job.settings.eval_freq == 0:
                row = curve.add(steps, evaluate(self.model, eval_seeds, job.plant))
                self.logger.record("eval/mean_return", row["eval_mean"])
                if row["eval_mean"] > self.best_mean:
                    self.best_mean = row["eval_mean"]
                    self.model.save(job.run_dir / "best_model.zip")
                _report(job, learner, timesteps=steps, eval_return=row["eval_mean"])
            elif steps % PROGRESS_EVERY == 0:
                _report(job, learner, timesteps=steps)
            return True

    return EvaluateAndKeepBest()


def _kept_record(final_return: float, best_return: float | None, kept: str, kept_return: float, seeds) -> dict:
    """The final-versus-best choice as metrics.json records it."""
    return {
        "final_eval_return": final_return,
        "best_eval_return": best_return,
        "kept": kept,
        "kept_eval_return": kept_return,
        "final_eval_seeds": seeds,
    }


def _keep_better_sb3(job: TrainingJob, model, model_class) -> dict:
    """The paper's last step: final and best model on the final evaluation episodes, the better kept."""
    seeds = list(job.eval_seeds)[: job.settings.final_eval_episodes]
    final_return = float(np.mean(evaluate(model, seeds, job.plant)))
    best_path = job.run_dir / "best_model.zip"
    kept, kept_return = "final", final_return
    if best_path.exists():
        best = model_class.load(best_path, device="cpu")
        best_return = float(np.mean(evaluate(best, seeds, job.plant)))
        if best_return > final_return:
            kept, kept_return = "best", best_return
            best.save(job.run_dir / SB3_MODEL_FILE)
    else:
        best_return = None
    if kept == "final":
        model.save(job.run_dir / SB3_MODEL_FILE)
    return _kept_record(final_return, best_return, kept, kept_return, seeds)


def _train_sb3(
    job: TrainingJob, learner: str, model, model_class, extra: dict | None = None, callbacks: list | None = None
) -> dict:
    started = time.perf_counter()
    curve = LearningCurve()
    callback = [_sb3_eval_callback(job, learner, curve), *(callbacks or [])]
    model.learn(total_timesteps=job.budget, callback=callback, tb_log_name=learner)
    outcome = _keep_better_sb3(job, model, model_class)
    _write_agent_metadata(job, learner, model.get_env(), SB3_MODEL_FILE, {"algorithm": model_class.__name__})
    return _finish(job, learner, curve, started, {"env_steps": job.budget, **outcome, **(extra or {})})


def _sb3_model(job: TrainingJob, algorithm: str, policy="MlpPolicy", model_class=None, **extra):
    """A fresh stable-baselines3 DQN or PPO (or `model_class`, a subclass) on the training
    environment, with the job's settings and `extra` constructor arguments."""
    import stable_baselines3

    settings = job.settings.dqn if algorithm == "DQN" else job.settings.ppo
    return (model_class or getattr(stable_baselines3, algorithm))(
        policy,
        make_training_env(job),
        seed=job.settings.seed,
        device="cpu",
        verbose=0,
        tensorboard_log=str(job.run_dir / "tb"),
        **settings.sb3_kwargs(),
        **extra,
    )


def train_dqn(job: TrainingJob) -> dict:
    """DQN from scratch (SB3 defaults)."""
    _prepare(job)
    from stable_baselines3 import DQN

    return _train_sb3(job, "dqn", _sb3_model(job, "DQN"), DQN)


def preload_replay_buffer(model, demonstrations: Transitions) -> int:
    """Add every demonstration transition to a DQN's replay buffer before learning.

    A step cut by the horizon is stored as SB3 stores a time-limit truncation (done with
    `TimeLimit.truncated`, so the target still bootstraps), not as a terminal state.
    Returns the number of transitions added.
    """
    buffer = model.replay_buffer
    if not buffer.handle_timeout_termination:
        raise ValueError("the replay buffer must handle time-limit truncation to store demonstrations faithfully")
    for i in range(len(demonstrations)):
        truncated = bool(demonstrations.truncated[i])
        buffer.add(
            demonstrations.obs[i][None, :],
            demonstrations.next_obs[i][None, :],
            np.array([[demonstrations.action[i]]]),
            np.array([demonstrations.reward[i]]),
            np.array([bool(demonstrations.terminated[i]) or truncated]),
            [{"TimeLimit.truncated": truncated}],
        )
    return len(demonstrations)


def train_dqnrb(job: TrainingJob) -> dict:
    """DQN whose replay buffer holds every demonstration transition before the first update."""
    _prepare(job)
    from stable_baselines3 import DQN

    demonstrations = _require_demonstrations(job, "dqnrb")
    model = _sb3_model(job, "DQN")
    preloaded = preload_replay_buffer(model, demonstrations)
    return _train_sb3(job, "dqnrb", model, DQN, {"preloaded_transitions": preloaded})


def train_ppo(job: TrainingJob) -> dict:
    """PPO from scratch with pi=[32, 32], vf=[32, 32], ent_coef 0.01."""
    _prepare(job)
    from stable_baselines3 import PPO

    return _train_sb3(job, "ppo", _sb3_model(job, "PPO"), PPO)


def copy_bc_into_ppo(bc_state: dict[str, torch.Tensor], ppo_policy) -> list[str]:
    """Load BC's parameters into a PPO policy; every BC parameter must have a PPO counterpart
    of the same shape (ValueError naming the first that does not). Returns the keys copied."""
    target = ppo_policy.state_dict()
    for key, tensor in bc_state.items():
        if key not in target:
            raise ValueError(f"BC parameter {key!r} has no counterpart in the PPO policy; the architectures differ")
        if tuple(target[key].shape) != tuple(tensor.shape):
            raise ValueError(
                f"BC parameter {key!r} has shape {tuple(tensor.shape)} but PPO's has {tuple(target[key].shape)}"
            )
    ppo_policy.load_state_dict({**target, **bc_state})
    return sorted(bc_state)


def train_ppobc(job: TrainingJob) -> dict:
    """PPO whose policy starts from the BC policy's weights (the BC run in job.bc_policy)."""
    _prepare(job)
    from stable_baselines3 import PPO

    from workloads.agents import load_bc_state

    if job.bc_policy is None:
        raise ValueError("ppobc needs the run directory of a trained bc learner (bc_policy)")
    model = _sb3_model(job, "PPO")
    copied = copy_bc_into_ppo(load_bc_state(Path(job.bc_policy)), model.policy)
    return _train_sb3(job, "ppobc", model, PPO, {"warm_start_parameters": len(copied), "bc_run": str(job.bc_policy)})


def train_ppobc_kl(job: TrainingJob) -> dict:
    """PPO warm-started from BC with a KL penalty towards BC that decays to 0 (beyond the paper)."""
    _prepare(job)
    from stable_baselines3 import PPO

    from workloads.agents import load_bc_state
    from workloads.ppo_kl import DecayKLCoefficient, KLToBCPolicy

    if job.bc_policy is None:
        raise ValueError("ppobc_kl needs the run directory of a trained bc learner (bc_policy)")
    model = _sb3_model(job, "PPO", policy=KLToBCPolicy)
    bc_state = load_bc_state(Path(job.bc_policy))
    copied = copy_bc_into_ppo(bc_state, model.policy)
    reference = bc_policy_for(model.get_env(), job.settings.seed)
    reference.load_state_dict(bc_state)
    model.policy.set_reference(reference, job.settings.ppo.ent_coef)
    kl = job.settings.ppo_kl
    decay = DecayKLCoefficient(kl.kl_coef, kl.kl_decay_fraction, job.budget)
    extra = {
        "warm_start_parameters": len(copied),
        "bc_run": str(job.bc_policy),
        "kl_coef": kl.kl_coef,
        "kl_decay_fraction": kl.kl_decay_fraction,
    }
    return _train_sb3(job, "ppobc_kl", model, PPO, extra, callbacks=[decay])


def bc_policy_for(env, seed: int):
    """imitation's default BC policy (FeedForward32Policy) for the plant's spaces."""
    from imitation.policies.base import FeedForward32Policy

    torch.manual_seed(seed)
    return FeedForward32Policy(
        observation_space=env.observation_space,
        action_space=env.action_space,
        lr_schedule=lambda _: torch.finfo(torch.float32).max,
    )


def train_bc(job: TrainingJob) -> dict:
    """Behavioural cloning with imitation's BC on the demonstrations; the policy is kept as a
    torch state dict (bc_policy.pt) of imitation's FeedForward32Policy."""
    _prepare(job)
    from imitation.algorithms import bc
    from imitation.util import logger as imitation_logger

    demonstrations = _require_demonstrations(job, "bc")
    started = time.perf_counter()
    settings = job.settings.bc
    env = make_training_env(job)
    policy = bc_policy_for(env, job.settings.seed)
    trainer = bc.BC(
        observation_space=env.observation_space,
        action_space=env.action_space,
        rng=np.random.default_rng(job.settings.seed),
        policy=policy,
        demonstrations=demonstrations.to_imitation(),
        batch_size=settings.batch_size,
        optimizer_kwargs={"lr": settings.learning_rate},
        ent_weight=settings.ent_weight,
        l2_weight=settings.l2_weight,
        device="cpu",
        custom_logger=imitation_logger.configure(str(job.run_dir / "tb"), ["tensorboard"]),
    )
    curve = LearningCurve()
    eval_seeds = list(job.eval_seeds)
    every = max(1, settings.epochs // 10)
    state = {"epoch": 0, "best_mean": -np.inf, "best_state": None}

    def after_epoch() -> None:
        state["epoch"] += 1
        epoch = state["epoch"]
        if epoch % every == 0 or epoch == settings.epochs:
            row = curve.add(epoch * len(demonstrations), evaluate(trainer.policy, eval_seeds, job.plant))
            if row["eval_mean"] > state["best_mean"]:
                state["best_mean"], state["best_state"] = row["eval_mean"], copy.deepcopy(trainer.policy.state_dict())
            _report(job, "bc", timesteps=epoch, eval_return=row["eval_mean"])

    trainer.train(n_epochs=settings.epochs, on_epoch_end=after_epoch, progress_bar=False, log_interval=10**9)
    choice = _keep_better_policy_state(job, "bc", trainer.policy, state["best_state"], env)
    return _finish(
        job,
        "bc",
        curve,
        started,
        {
            "timesteps": None,
            "epochs": settings.epochs,
            "demonstration_transitions": len(demonstrations),
            "training_accuracy": training_accuracy(trainer.policy, demonstrations),
            **choice,
        },
    )


def _keep_better_policy_state(job: TrainingJob, learner: str, policy, best_state: dict | None, env) -> dict:
    """Compare the final and the best-during-training policy on the final evaluation episodes,
    load the better one into `policy` and save it as the run's artifact (a state dict)."""
    seeds = list(job.eval_seeds)[: job.settings.final_eval_episodes]
    final_state = copy.deepcopy(policy.state_dict())
    final_return = float(np.mean(evaluate(policy, seeds, job.plant)))
    kept, kept_state, kept_return, best_return = "final", final_state, final_return, None
    if best_state is not None:
        policy.load_state_dict(best_state)
        best_return = float(np.mean(evaluate(policy, seeds, job.plant)))
        if best_return > final_return:
            kept, kept_state, kept_return = "best", best_state, best_return
    policy.load_state_dict(kept_state)
    torch.save(kept_state, job.run_dir / BC_POLICY_FILE)
    _write_agent_metadata(job, learner, env, BC_POLICY_FILE, {"policy": "imitation FeedForward32Policy state dict"})
    return _kept_record(final_return, best_return, kept, kept_return, seeds)


def train_bcpi(job: TrainingJob) -> dict:
    """BC's policy improved by approximate policy iteration on branched rollouts (beyond the
    paper; see workloads.bcpi). Evaluates the BC start, then after the iteration that crosses
    each eval_freq simulator steps and after the last one, keeping the best."""
    _prepare(job)
    from workloads.agents import load_bc_state
    from workloads.bcpi import branch_rollout, fit_weighted, greedy_actor, plant_steps_per_episode

    if job.bc_policy is None:
        raise ValueError("bcpi needs the run directory of a trained bc learner (bc_policy)")
    started = time.perf_counter()
    settings = job.settings.bcpi
    budget = bcpi_budget(job.settings, job.timesteps)
    branches = min(settings.branches_per_episode or HORIZON, HORIZON)
    episode_cost = plant_steps_per_episode(HORIZON, branches)
    if budget < episode_cost:
        raise ValueError(
            f"bcpi needs at least {episode_cost} simulator steps (one branched episode); the budget is {budget}"
        )
    env = make_training_env(job)
    policy = bc_policy_for(env, job.settings.seed)
    policy.load_state_dict(load_bc_state(Path(job.bc_policy)))
    optimizer = torch.optim.Adam(policy.parameters(), lr=settings.learning_rate)
    generator = torch.Generator().manual_seed(job.settings.seed)
    seed_rng = np.random.default_rng([job.settings.seed, len(job.train_seeds)])
    train_seeds = np.asarray(list(job.train_seeds))
    act = greedy_actor(policy)
    curve = LearningCurve()
    observations, labels, weights, iterations = [], [], [], []
    used = evaluated = 0
    # The BC start is a candidate too: if no iteration beats it, it is what is kept.
    best_mean = curve.add(0, evaluate(policy, job.eval_seeds, job.plant))["eval_mean"]
    best_state = copy.deepcopy(policy.state_dict())

    def branch_steps() -> np.ndarray | None:
        return None if branches == HORIZON else seed_rng.choice(HORIZON, branches, replace=False)

    # Episodes are planned at their dearest cost, so the budget is never overrun.
    while (episodes := min(settings.seeds_per_iteration, (budget - used) // episode_cost)) > 0:
        seeds = seed_rng.choice(train_seeds, episodes, replace=episodes > len(train_seeds))
        rollouts = [branch_rollout(act, int(seed), HORIZON, job.plant, branch_steps()) for seed in seeds]
        used += sum(r.plant_steps for r in rollouts)
        observations += [r.branched_observations for r in rollouts]
        labels += [r.better_actions for r in rollouts]
        weights += [np.abs(r.advantages) for r in rollouts]
        loss = fit_weighted(
            policy,
            optimizer,
            np.concatenate(observations),
            np.concatenate(labels),
            np.concatenate(weights),
            epochs=settings.epochs,
            batch_size=settings.batch_size,
            generator=generator,
        )
        eval_mean = None
        last_iteration = (budget - used) // episode_cost == 0
        if used // job.settings.eval_freq > evaluated // job.settings.eval_freq or last_iteration:
            evaluated = used
            eval_mean = curve.add(used, evaluate(policy, job.eval_seeds, job.plant))["eval_mean"]
            if eval_mean > best_mean:
                best_mean, best_state = eval_mean, copy.deepcopy(policy.state_dict())
        iterations.append(
            {
                "simulator_steps": used,
                "episodes": episodes,
                "rollout_return": float(np.mean([r.episode_return for r in rollouts])),
                "improvable_share": float(np.mean([np.mean(r.advantages > 0) for r in rollouts])),
                "loss": loss,
                "eval_mean": eval_mean,
            }
        )
        _report(job, "bcpi", timesteps=used, **({} if eval_mean is None else {"eval_return": eval_mean}))
    choice = _keep_better_policy_state(job, "bcpi", policy, best_state, env)
    return _finish(
        job,
        "bcpi",
        curve,
        started,
        {
            "timesteps": budget,
            "simulator_steps": used,
            "bc_run": str(job.bc_policy),
            "labelled_states": int(sum(len(x) for x in labels)),
            "iterations": iterations,
            **choice,
        },
    )


def training_accuracy(policy, demonstrations: Transitions) -> float:
    """Share of demonstration steps on which the policy's deterministic action is the demonstrated one."""
    actions, _ = policy.predict(demonstrations.obs, deterministic=True)
    return float(np.mean(np.asarray(actions) == demonstrations.action))


def _demo_dqn(job: TrainingJob, learner: str) -> dict:
    from stable_baselines3 import DQN

    from workloads.demo_dqn import DemoDQN

    demonstrations = _require_demonstrations(job, learner)
    settings = job.settings.demo_dqn
    model = _sb3_model(
        job, "DQN", model_class=DemoDQN, demonstrations=demonstrations, demo=settings, dqfd=learner == "dqfd"
    )
    extra = {"demonstration_transitions": len(demonstrations), "demo_share": settings.demo_share}
    if learner == "dqfd" and settings.pretrain_steps:
        history = model.pretrain(settings.pretrain_steps)
        extra |= {"pretrain_steps": settings.pretrain_steps, "pretrain_final_losses": history[-1]}
    return _train_sb3(job, learner, model, DQN, extra)


def train_dqn_sym(job: TrainingJob) -> dict:
    """DQN with symmetric sampling: demo_share of each batch from the demonstrations (beyond the paper)."""
    _prepare(job)
    return _demo_dqn(job, "dqn_sym")


def train_dqfd(job: TrainingJob) -> dict:
    """Deep Q-learning from Demonstrations: pre-training, n-step and large-margin losses (beyond the paper)."""
    _prepare(job)
    return _demo_dqn(job, "dqfd")


LEARNERS = {
    "bc": train_bc,
    "dqn": train_dqn,
    "dqnrb": train_dqnrb,
    "ppo": train_ppo,
    "ppobc": train_ppobc,
    "dqn_sym": train_dqn_sym,
    "dqfd": train_dqfd,
    "ppobc_kl": train_ppobc_kl,
    "bcpi": train_bcpi,
}
NEEDS_DEMONSTRATIONS = {"bc", "dqnrb", "ppobc", "dqn_sym", "dqfd"}
