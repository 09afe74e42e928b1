"""Behavioural cloning (the paper's BC) with imitation's BC and its default 32x32 policy; its
settings and registry entry are in `bc_settings`."""

from __future__ import annotations

import numpy as np
import torch

from workloads.demos import Transitions
from workloads.learners.bc_settings import BCSettings as BCSettings
from workloads.learners.checkpoints import Checkpoints
from workloads.learners.keep_best import KeepBest, restore_state, save_policy_state, state_snapshot
from workloads.learners.training_job import TrainingJob, finish, make_training_env, prepare


def bc_policy_for(env, seed: int):
    """imitation's default BC policy (FeedForward32Policy) for the plant's spaces."""
    from imitation.policies.base import FeedForward32Policy

    torch.manual_seed(seed)
    return FeedForward32Policy(
        observation_space=env.observation_space,
        action_space=env.action_space,
        lr_schedule=lambda _: torch.finfo(torch.float32).max,
    )


def training_accuracy(policy, demonstrations: Transitions) -> float:
    """Share of demonstration steps on which the policy's deterministic action is the demonstrated one."""
    actions, _ = policy.predict(demonstrations.obs, deterministic=True)
    return float(np.mean(np.asarray(actions) == demonstrations.action))


def train_bc(job: TrainingJob) -> dict:
    """Behavioural cloning with imitation's BC on the demonstrations; the policy is kept as a
    torch state dict (bc_policy.pt) of imitation's FeedForward32Policy. Evaluates after every
    tenth of the epochs (and the last), keeping the best.

    Checkpoints at those evaluation points (unless train.checkpoint_every is 0): the policy,
    the optimiser, the trainer's generator and the global ones (torch's draws every epoch's
    shuffle), so a resumed run is bit for bit the uninterrupted one."""
    prepare(job)
    from imitation.algorithms import bc
    from imitation.util import logger as imitation_logger

    demonstrations = job.require_demonstrations("bc")
    checkpoints = Checkpoints(job, "bc")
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
    keeper = KeepBest(job, "bc", state_snapshot(trainer.policy))
    every = max(1, settings.epochs // 10)
    epochs_done = 0
    if (resumed := checkpoints.resumed) is not None:
        epochs_done = resumed.step
        trainer.policy.load_state_dict(resumed.state["policy"])
        trainer.optimizer.load_state_dict(resumed.state["optimizer"])
        trainer.rng.bit_generator.state = resumed.state["trainer_rng"]
        checkpoints.restore_keeper(keeper, progress_steps=epochs_done)
        checkpoints.restore_random_state()

    def after_epoch() -> None:
        nonlocal epochs_done
        epochs_done += 1
        if epochs_done % every == 0 or epochs_done == settings.epochs:
            keeper.evaluate(trainer.policy, epochs_done * len(demonstrations), progress_steps=epochs_done)
            # Between epochs: the next epoch's shuffle is drawn from torch's generator, saved here.
            if checkpoints.every > 0 and epochs_done < settings.epochs:
                checkpoints.save(
                    epochs_done,
                    keeper,
                    {
                        "policy": trainer.policy.state_dict(),
                        "optimizer": trainer.optimizer.state_dict(),
                        "trainer_rng": trainer.rng.bit_generator.state,
                    },
                )

    if epochs_done < settings.epochs:
        trainer.train(
            n_epochs=settings.epochs - epochs_done, on_epoch_end=after_epoch, progress_bar=False, log_interval=10**9
        )
    kept, record = keeper.keep_better(trainer.policy, restore_state(trainer.policy))
    save_policy_state(job, "bc", trainer.policy, env, kept)
    return finish(
        job,
        "bc",
        keeper.curve,
        checkpoints.started,
        {
            "timesteps": None,
            "epochs": settings.epochs,
            "demonstration_transitions": len(demonstrations),
            "training_accuracy": training_accuracy(trainer.policy, demonstrations),
            **record,
        },
        checkpoints,
    )
