"""Behavioural cloning (the paper's BC) with imitation's BC and its default 32x32 policy; its
settings and registry entry are in `bc_settings`."""

from __future__ import annotations

import numpy as np
import torch

from workloads.demos import Transitions
from workloads.learners.shared.checkpoints import Resumed
from workloads.learners.shared.lifecycle import PolicyStateAdapter, TrainingRun, train_with
from workloads.learners.shared.training_job import TrainingJob, make_training_env
from workloads.learners.torch_only.bc_settings import BCSettings as BCSettings
from workloads.run_layout import TENSORBOARD_DIR


def bc_policy_for(env, seed: int):
    """imitation's default BC policy (FeedForward32Policy) for the plant's spaces."""
    from imitation.policies.base import FeedForward32Policy

    torch.manual_seed(seed)
    return FeedForward32Policy(
        observation_space=env.observation_space,
        action_space=env.action_space,
        lr_schedule=lambda _: torch.finfo(torch.float32).max,
    )


class DemonstrationBatches(torch.utils.data.Dataset):
    """The demonstrations as imitation's BC reads them (obs as numpy, acts as an int64 tensor),
    gathered a batch at a time: torch's DataLoader hands `__getitems__` a batch's indices, where
    imitation's own dataset is indexed and collated transition by transition (half of a BC
    run's seconds on the paper's 24,000 transitions)."""

    def __init__(self, demonstrations: Transitions) -> None:
        self.obs = demonstrations.obs
        self.acts = demonstrations.action.astype(np.int64)

    def __len__(self) -> int:
        return len(self.acts)

    def __getitems__(self, indices: list[int]) -> dict:
        return {"obs": self.obs[indices], "acts": torch.as_tensor(self.acts[indices])}


def demonstration_loader(demonstrations: Transitions, batch_size: int) -> torch.utils.data.DataLoader:
    """The DataLoader imitation's BC builds for its demonstrations (shuffled, the last partial
    batch dropped, so the same draws from torch's generator and the same batches), over
    `DemonstrationBatches`. ValueError, as imitation's, when there are fewer demonstration
    transitions than a batch."""
    if len(demonstrations) < batch_size:
        raise ValueError(
            f"Number of transitions in `demonstrations` {len(demonstrations)} is smaller than batch size {batch_size}."
        )
    return torch.utils.data.DataLoader(
        DemonstrationBatches(demonstrations),
        batch_size=batch_size,
        shuffle=True,
        drop_last=True,
        collate_fn=lambda batch: batch,
    )


class ActorLoss:
    """imitation's BC loss (`BehaviorCloningLossCalculator`: negative log-likelihood of the
    demonstrated actions, minus the weighted entropy, plus the weighted L2 norm of the
    parameters) without the two terms that do not reach a parameter: the value network's
    forward pass (imitation calls `evaluate_actions`, whose values BC never reads; here SB3's
    `get_distribution`, the same actor computation) and, when `l2_weight` is 0, the L2 term
    (0 times the norm: the same loss and gradients; the norm is still reported). The same
    values, so the same weights bit for bit, in a third less of BC's time."""

    def __init__(self, ent_weight: float, l2_weight: float) -> None:
        from imitation.algorithms.bc import BCTrainingMetrics

        self.metrics, self.ent_weight, self.l2_weight = BCTrainingMetrics, ent_weight, l2_weight

    def __call__(self, policy, obs, acts):
        distribution = policy.get_distribution(torch.as_tensor(obs))
        log_prob = distribution.log_prob(torch.as_tensor(acts))
        entropy = distribution.entropy().mean()
        prob_true_act, log_prob = torch.exp(log_prob).mean(), log_prob.mean()
        ent_loss, neglogp = -self.ent_weight * entropy, -log_prob
        weighted = self.l2_weight != 0
        with torch.set_grad_enabled(weighted and torch.is_grad_enabled()):  # else only reported
            l2_norm = sum(torch.sum(torch.square(w)) for w in policy.parameters()) / 2
        l2_loss = self.l2_weight * l2_norm
        loss = neglogp + ent_loss + l2_loss if weighted else neglogp + ent_loss
        return self.metrics(neglogp, entropy, ent_loss, prob_true_act, l2_norm, l2_loss, loss)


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
    job.require_demonstrations("bc")  # before a finished run's metrics.json is removed
    return train_with(job, "bc", BCAdapter)


class BCAdapter(PolicyStateAdapter):
    """imitation's BC trained by `lifecycle.TrainingRun`; its budget's unit is the epoch
    (checkpoints and progress count epochs, the curve demonstration transitions seen)."""

    def __init__(self, run: TrainingRun) -> None:
        from imitation.algorithms import bc
        from imitation.util import logger as imitation_logger

        class BatchedBC(bc.BC):
            def set_demonstrations(self, demonstrations: Transitions) -> None:
                self._demo_data_loader = demonstration_loader(demonstrations, self.minibatch_size)

        job = run.job
        self.demonstrations = job.require_demonstrations("bc")
        self.settings = job.settings.bc
        self.env = make_training_env(job)
        self.policy = bc_policy_for(self.env, job.settings.seed)
        self.trainer = BatchedBC(
            observation_space=self.env.observation_space,
            action_space=self.env.action_space,
            rng=np.random.default_rng(job.settings.seed),
            policy=self.policy,
            demonstrations=self.demonstrations,
            batch_size=self.settings.batch_size,
            optimizer_kwargs={"lr": self.settings.learning_rate},
            ent_weight=self.settings.ent_weight,
            l2_weight=self.settings.l2_weight,
            device="cpu",
            custom_logger=imitation_logger.configure(str(job.run_dir / TENSORBOARD_DIR), ["tensorboard"]),
        )
        self.trainer.loss_calculator = ActorLoss(self.settings.ent_weight, self.settings.l2_weight)
        self.policy = self.trainer.policy
        self.extra = {}
        self.epochs_done = 0

    def restore(self, run: TrainingRun, resumed: Resumed) -> None:
        self.epochs_done = resumed.step
        self.trainer.policy.load_state_dict(resumed.state["policy"])
        self.trainer.optimizer.load_state_dict(resumed.state["optimizer"])
        self.trainer.rng.bit_generator.state = resumed.state["trainer_rng"]

    def train(self, run: TrainingRun) -> None:
        epochs, every = self.settings.epochs, max(1, self.settings.epochs // 10)

        def after_epoch() -> None:
            self.epochs_done += 1
            if self.epochs_done % every == 0 or self.epochs_done == epochs:
                run.evaluate(self.policy, self.epochs_done * len(self.demonstrations), progress_step=self.epochs_done)
                # Between epochs: the next epoch's shuffle is drawn from torch's generator, saved here.
                if run.checkpoints.every > 0 and self.epochs_done < epochs:
                    run.checkpoint(self.epochs_done)

        if self.epochs_done < epochs:
            self.trainer.train(
                n_epochs=epochs - self.epochs_done, on_epoch_end=after_epoch, progress_bar=False, log_interval=10**9
            )

    def checkpoint_state(self) -> dict:
        return {
            "policy": self.trainer.policy.state_dict(),
            "optimizer": self.trainer.optimizer.state_dict(),
            "trainer_rng": self.trainer.rng.bit_generator.state,
        }

    def metrics(self) -> dict:
        return {
            "timesteps": None,
            "epochs": self.settings.epochs,
            "demonstration_transitions": len(self.demonstrations),
            "training_accuracy": training_accuracy(self.policy, self.demonstrations),
        }
