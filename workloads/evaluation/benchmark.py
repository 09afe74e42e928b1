"""One agent on benchmark seeds: returns, per-step rewards and actions, wall time.

Agents: `random`, `rule_based`, `ga` (the GA re-run on each seed with oracle knowledge of
it, the upper bound), `optimum` (exhaustive search, short horizons only), and trained
learners by run directory.
"""

from __future__ import annotations

import hashlib
import json
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from envs.params import PlantParams
from envs.settings import InputError
from workloads.artifacts import learner_of, restored_fingerprint
from workloads.baselines import RuleBasedPolicy, SeededRandomPolicy
from workloads.evaluation.episodes import play_seeds
from workloads.folder_files import read_plain
from workloads.learners.shared.loading import load_agent
from workloads.run_layout import AGENT_FILE, ARTIFACT_FILES, run_folders
from workloads.search.exhaustive import best_sequence
from workloads.search.ga import GAConfig, run_ga

BASELINES = ("random", "rule_based", "ga", "optimum")
PLANNED = ("ga", "optimum")
"""The agents that plan each seed on its own (the others play their seeds in lockstep)."""


@dataclass(frozen=True)
class AgentSpec:
    """How to build an agent: its name, and its run directory for learners."""

    name: str
    run_dir: str | None = None
    run: int | None = None
    """The training run of a learner (None for the baselines and the GA, which have none)."""

    def fingerprint(self, ga: GAConfig, seed: int) -> str:
        """Identity of the agent's behaviour: artifact hash for learners, settings for the rest."""
        if self.run_dir is not None:
            artifacts = sorted(p.name for p in Path(self.run_dir).iterdir() if p.name in ARTIFACT_FILES)
            restored = None if artifacts else restored_fingerprint(Path(self.run_dir))
            if restored is not None:  # no weights here: the rows it was benchmarked with carry this
                return restored
            digest = hashlib.sha256()
            for name in artifacts:
                # A link or a FIFO in an artifact's place is refused, never followed or waited on.
                digest.update(read_plain(Path(self.run_dir) / name, Path(self.run_dir)) or b"")
            return digest.hexdigest()[:16]
        key = {"agent": self.name, "seed": seed}
        if self.name == "ga":
            key["ga"] = ga.to_dict()
        return hashlib.sha256(json.dumps(key, sort_keys=True).encode()).hexdigest()[:16]


def generator_seed(spec: AgentSpec, ga_seed: int, random_seed: int) -> int:
    """The seed of the generator an agent plays with: GA run k searches with ga_seed + k (a GA
    without a run number with ga_seed); the random agent and the learners get random_seed."""
    return ga_seed + (spec.run or 0) if spec.name == "ga" else random_seed


def find_learners(models_dir: Path, runs: int | None = None, *, assumed: list[str] | None = None) -> list[AgentSpec]:
    """Trained learners in a directory of learners: MODELS/<learner>/run-<k>/ (each with
    agent.json), and MODELS/<learner>/ itself as run 0 when it holds agent.json (the layout
    before runs); only runs below `runs` when it is given. Two folders claiming one (learner,
    run) are refused (InputError naming both), unless `assumed` is a list: then the folder the
    layout names for that run is kept (else the first found), the other left out, and a line
    saying so is appended to `assumed`."""
    specs, claimed = [], {}
    for folder in run_folders(models_dir):
        learner = learner_of(folder.path)
        if learner is None:
            continue
        # Two folders claiming one (learner, run) would be benchmarked as one agent: one of them
        # played for both, its rows doubled or the other's lost.
        other = claimed.setdefault((learner, folder.run), folder.path)
        if other != folder.path:
            if assumed is None:
                raise InputError(
                    f"{folder.path / AGENT_FILE}: says learner {learner!r}, run {folder.run}, as {other / AGENT_FILE} "
                    "does; a run's agent.json names the learner of its folder: remove or fix one of them"
                )
            kept, left = (folder.path, other) if folder.learner_dir == learner else (other, folder.path)
            claimed[(learner, folder.run)] = kept
            specs = [s for s in specs if Path(s.run_dir) != left]
            assumed.append(
                f"{left / AGENT_FILE}: says learner {learner!r}, run {folder.run}, as {kept / AGENT_FILE} does; "
                f"assumed {kept} is that run and left {left} out"
            )
            if kept == other:
                continue
        if runs is None or folder.run < runs:
            specs.append(AgentSpec(learner, str(folder.path), folder.run))
    return specs


def benchmark_rows(
    spec: AgentSpec,
    seeds,
    *,
    horizon: int = 100,
    ga: GAConfig = GAConfig(),
    ga_seed: int = 0,
    random_seed: int = 0,
    params: PlantParams | None = None,
) -> list[dict]:
    """One row per seed: agent, seed, return, rewards, actions, wall_s, agent fingerprint.
    Learners and the random and rule-based agents play the seeds in lockstep
    (`play_seeds`, their wall_s each seed's share of its chunk's); the GA and the exhaustive
    search plan one seed at a time."""
    fingerprint = spec.fingerprint(ga, generator_seed(spec, ga_seed, random_seed))
    learner = load_agent(spec.run_dir, spec.name) if spec.run_dir is not None else None
    if learner is None and spec.name not in BASELINES:
        raise InputError(f"unknown agent {spec.name!r}; known: {', '.join(BASELINES)} and trained learners")
    seeds = [int(s) for s in seeds]
    agent = learner if learner is not None else _baseline(spec.name, random_seed)
    if agent is not None:
        played = play_seeds(agent, seeds, horizon, params)
        episodes = [(e.scenario_seed, e.rewards, e.actions, e.wall_s) for e in played]
    else:
        search_seed = generator_seed(spec, ga_seed, random_seed)
        episodes = [_searched(spec, seed, horizon, ga, search_seed, params) for seed in seeds]
    return [
        {
            "agent": spec.name,
            "run": spec.run,
            "seed": seed,
            "return": float(sum(rewards.tolist())),
            "rewards": rewards.tolist(),
            "actions": np.asarray(actions, dtype=np.int8).tolist(),
            "horizon": horizon,
            "wall_s": wall_s,
            "agent_fingerprint": fingerprint,
        }
        for seed, rewards, actions, wall_s in episodes
    ]


def _baseline(name: str, random_seed: int):
    """The agent of a baseline that acts on observations (None for the searches)."""
    if name == "random":
        return SeededRandomPolicy(random_seed)
    return RuleBasedPolicy() if name == "rule_based" else None


def _searched(spec: AgentSpec, seed: int, horizon: int, ga: GAConfig, search_seed: int, params: PlantParams | None):
    """(seed, rewards, actions, wall_s) of the GA or the exhaustive search on one seed."""
    started = time.perf_counter()
    if spec.name == "ga":
        actions = run_ga(seed, ga, horizon=horizon, seed=search_seed, params=params).best_actions
    else:
        actions = best_sequence(seed, horizon, params, progress=False).best_actions
    rewards = _replayed_rewards(seed, actions, params)
    return seed, rewards, actions, time.perf_counter() - started


def _replayed_rewards(seed: int, actions: np.ndarray, params: PlantParams | None) -> np.ndarray:
    from envs import simulate

    return simulate(seed, actions[None, :], params=params).rewards[0]
