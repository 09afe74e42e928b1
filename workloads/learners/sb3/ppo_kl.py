"""`ppobc_kl`: PPO warm-started from BC with a decaying KL penalty towards the BC policy, so the
warm start is not forgotten in the first updates.

The penalty enters PPO's loss through the entropy term: SB3 adds -ent_coef * mean(entropy),
and this policy reports entropy - (beta / ent_coef) * KL(pi || pi_BC) as its entropy, so the
loss gains exactly + beta * mean(KL). beta falls linearly from `kl_coef` to 0 over the first
`kl_decay_fraction` of the budget (updated after every rollout). SB3's logged entropy_loss
therefore includes the KL term; `train/kl_to_bc` and `train/kl_coef` are logged beside it.
A resumed run recomputes beta from the restored step counter and keeps the history of its
values from the checkpoint; the frozen BC reference is rebuilt from the BC run.

Its settings and registry entry are in `ppo_kl_settings`.
"""

from __future__ import annotations

import copy

import torch
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.policies import ActorCriticPolicy

from workloads.learners.sb3.dqn_ppo import SB3Adapter, copy_bc_into_ppo, sb3_model
from workloads.learners.sb3.ppo_kl_settings import PPOKLSettings as PPOKLSettings
from workloads.learners.shared.lifecycle import TrainingRun, train_with
from workloads.learners.shared.loading import load_bc_state
from workloads.learners.shared.training_job import TrainingJob
from workloads.learners.torch_only.bc import bc_policy_for


def kl_coefficient(initial: float, decay_fraction: float, progress: float) -> float:
    """beta after `progress` (0..1) of the budget: linear from `initial` to 0 at decay_fraction."""
    if decay_fraction <= 0:
        return 0.0
    return initial * max(0.0, 1.0 - progress / decay_fraction)


class KLToBCPolicy(ActorCriticPolicy):
    """ActorCriticPolicy whose reported entropy carries a KL penalty towards a frozen BC policy."""

    kl_coef: float = 0.0
    ent_coef: float = 0.01
    last_kl: float = 0.0
    # Held in a list so that torch does not register it: the saved state dict stays PPO's own.
    _reference: list = []

    def set_reference(self, reference: ActorCriticPolicy, ent_coef: float) -> None:
        if ent_coef <= 0:
            raise ValueError("ppobc_kl carries its KL penalty in the entropy term; it needs ent_coef > 0")
        frozen = copy.deepcopy(reference).eval()
        for parameter in frozen.parameters():
            parameter.requires_grad_(False)
        self._reference = [frozen]
        self.ent_coef = ent_coef

    def kl_to_reference(self, obs: torch.Tensor) -> torch.Tensor:
        """Per-observation KL(pi || pi_BC) of the action distributions."""
        own = self.get_distribution(obs).distribution
        with torch.no_grad():
            reference = self._reference[0].get_distribution(obs).distribution
        return torch.distributions.kl_divergence(own, reference)

    def evaluate_actions(self, obs, actions):
        values, log_prob, entropy = super().evaluate_actions(obs, actions)
        if not self._reference or self.kl_coef == 0.0:
            return values, log_prob, entropy
        kl = self.kl_to_reference(obs)
        self.last_kl = float(kl.mean().detach())
        return values, log_prob, entropy - (self.kl_coef / self.ent_coef) * kl


class DecayKLCoefficient(BaseCallback):
    """Sets the policy's KL coefficient from the share of the budget done, after each rollout."""

    def __init__(self, initial: float, decay_fraction: float, budget: int) -> None:
        super().__init__()
        self.initial, self.decay_fraction, self.budget = initial, decay_fraction, budget
        self.history: list[tuple[int, float]] = []

    def _set(self) -> None:
        beta = kl_coefficient(self.initial, self.decay_fraction, self.num_timesteps / self.budget)
        self.model.policy.kl_coef = beta
        # A resumed run recorded this step's value before its checkpoint already.
        if not self.history or self.history[-1][0] != self.num_timesteps:
            self.history.append((self.num_timesteps, beta))
        self.logger.record("train/kl_coef", beta)
        self.logger.record("train/kl_to_bc", self.model.policy.last_kl)

    def checkpoint_state(self) -> dict:
        return {"history": [list(entry) for entry in self.history]}

    def restore_checkpoint_state(self, state: dict) -> None:
        self.history = [(int(step), float(beta)) for step, beta in state["history"]]

    def _on_training_start(self) -> None:
        self._set()

    def _on_rollout_end(self) -> None:
        self._set()

    def _on_step(self) -> bool:
        return True


def train_ppobc_kl(job: TrainingJob) -> dict:
    """PPO warm-started from BC with a KL penalty towards BC that decays to 0 (beyond the paper)."""

    def build(run: TrainingRun) -> SB3Adapter:
        bc_run = job.require_bc_policy("ppobc_kl")
        model = sb3_model(job, "PPO", policy=KLToBCPolicy)
        bc_state = load_bc_state(bc_run)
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
        return SB3Adapter(run, model, extra, callbacks=[decay])

    job.require_bc_policy("ppobc_kl")  # before a finished run's metrics.json is removed
    return train_with(job, "ppobc_kl", build)
