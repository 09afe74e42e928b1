"""Loading a run of a torch-only learner (bc, bcpi): its policy state (`bc_policy.pt`), read
with weights_only into imitation's FeedForward32Policy; the reference backend's loader of the
POLICY_STATE artifact kind (`registry.ARTIFACT_LOADERS`)."""

from __future__ import annotations

from pathlib import Path

from envs import SortingPlantEnv
from workloads.artifacts import BC_POLICY_FILE, AgentLoadError
from workloads.learners.shared.loading import DAMAGED, load_bc_state


def load_policy_state_agent(run_dir: Path, learner: str, meta: dict):
    """The policy of a run whose artifact is a policy state; AgentLoadError when it is damaged
    or of another network."""
    from workloads.learners.torch_only.bc import bc_policy_for

    policy = bc_policy_for(SortingPlantEnv(), seed=0)
    state = load_bc_state(run_dir, learner)
    try:
        policy.load_state_dict(state)
    except DAMAGED as error:
        raise AgentLoadError(
            f"{Path(run_dir) / BC_POLICY_FILE}: holds no state dict of this learner's network "
            f"({type(error).__name__}); it is damaged or foreign, retrain it"
        ) from None
    policy.eval()
    return policy
