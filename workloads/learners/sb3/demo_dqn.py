"""DQN that keeps its demonstrations: `dqn_sym` (symmetric sampling, the RLPD recipe) and
`dqfd` (Deep Q-learning from Demonstrations, Hester et al. 2018, with a fixed demonstration
share of each batch instead of prioritised replay).

Both keep the demonstrations in a buffer of their own that online experience never
overwrites. Each gradient step draws `demo_share` of the batch from it and the rest from
the online replay buffer. dqfd adds, on the demonstration part, an n-step TD loss and the
large-margin loss max_a [Q(s, a) + margin * (a != a_E)] - Q(s, a_E); its L2 term is weight
decay on the Q-network; and it pre-trains on the demonstrations alone before acting.

A checkpoint keeps the online replay buffer and the demonstration buffer's sampling
generator; the demonstration tensors are rebuilt from the job's demonstrations on resume,
which must be the same ones (count and digest, checked by `Checkpoints`). A resumed dqfd
does not pre-train again.

Their settings and registry entries are in `demo_dqn_settings`.
"""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F
from stable_baselines3 import DQN

from workloads.demos import Transitions
from workloads.learners.sb3.demo_dqn_settings import DemoDQNSettings as DemoDQNSettings
from workloads.learners.sb3.dqn_ppo import SB3Adapter, sb3_model
from workloads.learners.shared.lifecycle import TrainingRun, train_with
from workloads.learners.shared.training_job import TrainingJob


class DemonstrationBuffer:
    """Demonstration transitions as tensors, with their n-step returns; never overwritten."""

    def __init__(self, demonstrations: Transitions, gamma: float, n_step: int, seed: int) -> None:
        self.obs = torch.as_tensor(demonstrations.obs, dtype=torch.float32)
        self.next_obs = torch.as_tensor(demonstrations.next_obs, dtype=torch.float32)
        self.actions = torch.as_tensor(demonstrations.action.astype(np.int64))
        self.rewards = torch.as_tensor(demonstrations.reward, dtype=torch.float32)
        # A truncated step still bootstraps; only a terminal one does not.
        self.terminal = torch.as_tensor(demonstrations.terminated.astype(np.float32))
        returns, bootstrap_obs, discounts = n_step_targets(demonstrations, gamma, n_step)
        self.n_returns = torch.as_tensor(returns, dtype=torch.float32)
        self.n_obs = torch.as_tensor(bootstrap_obs, dtype=torch.float32)
        self.n_discounts = torch.as_tensor(discounts, dtype=torch.float32)
        self._rng = np.random.default_rng(seed)

    def __len__(self) -> int:
        return len(self.actions)

    def sample(self, size: int) -> torch.Tensor:
        return torch.as_tensor(self._rng.integers(0, len(self), size=size))


def n_step_targets(demonstrations: Transitions, gamma: float, n: int):
    """For each step: the discounted reward of the next n steps of its episode, the observation
    to bootstrap from and its discount (0 when the episode terminated before it)."""
    size = len(demonstrations)
    episode_end = demonstrations.terminated | demonstrations.truncated
    returns = np.zeros(size)
    bootstrap_obs = np.array(demonstrations.next_obs, copy=True)
    discounts = np.zeros(size)
    for t in range(size):
        total, discount, k = 0.0, 1.0, t
        while True:
            total += discount * demonstrations.reward[k]
            discount *= gamma
            if demonstrations.terminated[k]:
                discount = 0.0
                break
            if k - t + 1 == n or episode_end[k]:
                break
            k += 1
        returns[t], bootstrap_obs[t], discounts[t] = total, demonstrations.next_obs[k], discount
    return returns, bootstrap_obs, discounts


class DemoDQN(DQN):
    """SB3 DQN whose gradient steps mix a permanent demonstration buffer into every batch."""

    def __init__(self, *args, demonstrations: Transitions, demo: DemoDQNSettings, dqfd: bool, **kwargs) -> None:
        self.demo_settings = demo
        self.dqfd = dqfd
        self._demonstrations = demonstrations
        super().__init__(*args, **kwargs)

    def _setup_model(self) -> None:
        super()._setup_model()
        self.demo_buffer = DemonstrationBuffer(
            self._demonstrations, self.gamma, self.demo_settings.n_step, self.seed or 0
        )
        if self.dqfd and self.demo_settings.l2 > 0:
            for group in self.policy.optimizer.param_groups:
                group["weight_decay"] = self.demo_settings.l2

    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), "demo_buffer", "_demonstrations"]

    def checkpoint_state(self) -> dict:
        """What a checkpoint keeps besides SB3's own state: the demonstration sampler's generator."""
        return {"demo_rng": self.demo_buffer._rng.bit_generator.state, "demo_transitions": len(self.demo_buffer)}

    def restore_checkpoint_state(self, state: dict) -> None:
        if state["demo_transitions"] != len(self.demo_buffer):
            raise ValueError(
                f"the checkpoint was made with {state['demo_transitions']} demonstration transitions, "
                f"this run has {len(self.demo_buffer)}"
            )
        self.demo_buffer._rng.bit_generator.state = state["demo_rng"]

    def demo_losses(self, index: torch.Tensor) -> dict[str, torch.Tensor]:
        """dqfd's losses on demonstration samples: n-step TD and the large-margin loss."""
        buffer = self.demo_buffer
        q = self.q_net(buffer.obs[index])
        chosen = q.gather(1, buffer.actions[index][:, None]).squeeze(1)
        with torch.no_grad():
            bootstrap = self.q_net_target(buffer.n_obs[index]).max(dim=1).values
            n_target = buffer.n_returns[index] + buffer.n_discounts[index] * bootstrap
        margins = torch.full_like(q, self.demo_settings.margin)
        margins.scatter_(1, buffer.actions[index][:, None], 0.0)
        margin_loss = ((q + margins).max(dim=1).values - chosen).mean()
        return {"n_step": F.smooth_l1_loss(chosen, n_target), "margin": margin_loss}

    def _gradient_step(self, batch_size: int, online: bool) -> dict[str, float]:
        settings = self.demo_settings
        demo_size = batch_size if not online else max(1, int(round(batch_size * settings.demo_share)))
        online_size = batch_size - demo_size
        index = self.demo_buffer.sample(demo_size)
        buffer = self.demo_buffer
        obs, actions = buffer.obs[index], buffer.actions[index]
        rewards, next_obs, done = buffer.rewards[index], buffer.next_obs[index], buffer.terminal[index]
        if online_size:
            sample = self.replay_buffer.sample(online_size, env=self._vec_normalize_env)
            obs = torch.cat([obs, sample.observations.float()])
            actions = torch.cat([actions, sample.actions.long().flatten()])
            rewards = torch.cat([rewards, sample.rewards.flatten()])
            next_obs = torch.cat([next_obs, sample.next_observations.float()])
            done = torch.cat([done, sample.dones.flatten()])
        with torch.no_grad():
            target = rewards + (1 - done) * self.gamma * self.q_net_target(next_obs).max(dim=1).values
        chosen = self.q_net(obs).gather(1, actions[:, None]).squeeze(1)
        losses = {"td": F.smooth_l1_loss(chosen, target)}
        if self.dqfd:
            extra = self.demo_losses(index)
            losses["n_step"] = settings.n_step_weight * extra["n_step"]
            losses["margin"] = settings.margin_weight * extra["margin"]
        loss = sum(losses.values())
        self.policy.optimizer.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(self.policy.parameters(), self.max_grad_norm)
        self.policy.optimizer.step()
        return {name: float(value.detach()) for name, value in losses.items()}

    def pretrain(self, steps: int, batch_size: int | None = None) -> list[dict[str, float]]:
        """Gradient steps on the demonstrations alone, the target network copied every
        target_update_interval steps; returns each step's losses."""
        self.policy.set_training_mode(True)
        history = []
        for step in range(steps):
            history.append(self._gradient_step(batch_size or self.batch_size, online=False))
            if (step + 1) % self.target_update_interval == 0:
                self.q_net_target.load_state_dict(self.q_net.state_dict())
        self.q_net_target.load_state_dict(self.q_net.state_dict())
        return history

    def train(self, gradient_steps: int, batch_size: int = 100) -> None:
        self.policy.set_training_mode(True)
        self._update_learning_rate(self.policy.optimizer)
        for _ in range(gradient_steps):
            losses = self._gradient_step(batch_size, online=True)
        self._n_updates += gradient_steps
        self.logger.record("train/n_updates", self._n_updates)
        for name, value in losses.items():
            self.logger.record(f"train/loss_{name}", value)


def _train_demo_dqn(job: TrainingJob, learner: str) -> dict:
    def build(run: TrainingRun) -> SB3Adapter:
        demonstrations = job.require_demonstrations(learner)
        settings = job.settings.demo_dqn
        model = sb3_model(
            job, "DQN", model_class=DemoDQN, demonstrations=demonstrations, demo=settings, dqfd=learner == "dqfd"
        )
        extra = {"demonstration_transitions": len(demonstrations), "demo_share": settings.demo_share}
        # A resumed run's networks are past their pre-training; its record comes from the checkpoint.
        if learner == "dqfd" and settings.pretrain_steps and run.resumed is None:
            history = model.pretrain(settings.pretrain_steps)
            extra |= {"pretrain_steps": settings.pretrain_steps, "pretrain_final_losses": history[-1]}
        return SB3Adapter(run, model, extra)

    job.require_demonstrations(learner)  # before a finished run's metrics.json is removed
    return train_with(job, learner, build)


def train_dqn_sym(job: TrainingJob) -> dict:
    """DQN with symmetric sampling: demo_share of each batch from the demonstrations (beyond the paper)."""
    return _train_demo_dqn(job, "dqn_sym")


def train_dqfd(job: TrainingJob) -> dict:
    """Deep Q-learning from Demonstrations: pre-training, n-step and large-margin losses (beyond the paper)."""
    return _train_demo_dqn(job, "dqfd")
