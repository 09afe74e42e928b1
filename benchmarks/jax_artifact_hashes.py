"""Train short runs of the compiled learners (ppo, ppobc, dqn, dqnrb) with the paper's settings
and with non-default ones, from fixed seeds, and hash what each run wrote: jax_params.npz by
its arrays' bytes, metrics.json and the learning curves without their timings. Two trees'
hashes compared say whether a change to the compiled programs kept every artifact bit for bit
(d6fec74, the float settings made arguments of the programs, was checked against b9cafd9 so:
benchmarks/results/jax_artifact_identity.json).

Run from a tree's root with that tree on PYTHONPATH (the script imports what PYTHONPATH gives,
so one copy of it hashes any commit's runs):

    PYTHONPATH=$PWD python benchmarks/jax_artifact_hashes.py OUT --shared SHARED
    python benchmarks/jax_artifact_hashes.py --compare OUT_A/hashes.json OUT_B/hashes.json   # writes the JSON

SHARED holds the demonstrations and the BC run that dqnrb and ppobc start from (made on the
first call, reused after), so that both trees start from the same inputs.
"""

from __future__ import annotations

import argparse
import csv
import hashlib
import json
import sys
import zipfile
from dataclasses import replace
from pathlib import Path

TIMINGS = {"wall_s", "env_steps_per_s", "compile_s", "started", "finished", "cpu_s", "bc_run", "run_dir"}

PPO_TUNED = {  # results/tune-ppo-q7/best.yaml
    "learning_rate": 0.00404581116522583,
    "n_steps": 4096,
    "batch_size": 128,
    "n_epochs": 10,
    "gamma": 0.9,
    "gae_lambda": 0.95,
    "clip_range": 0.3,
    "ent_coef": 0.07397526150453043,
    "vf_coef": 0.701302551970597,
    "max_grad_norm": 0.5,
}
PPO_OTHER = {
    "learning_rate": 1e-3,
    "n_steps": 256,
    "batch_size": 64,
    "n_epochs": 4,
    "gamma": 0.97,
    "gae_lambda": 0.9,
    "clip_range": 0.1,
    "ent_coef": 0.0,
    "vf_coef": 1.0,
    "max_grad_norm": 0.8,
}
DQN_TUNED = {
    "learning_rate": 6.3e-4,
    "buffer_size": 10_000,
    "learning_starts": 1_000,
    "batch_size": 64,
    "gamma": 0.98,
    "train_freq": 4,
    "gradient_steps": 1,
    "target_update_interval": 500,
    "exploration_fraction": 0.2,
    "exploration_initial_eps": 1.0,
    "exploration_final_eps": 0.02,
}
DQN_OTHER = {
    "learning_rate": 2.3e-3,
    "buffer_size": 5_000,
    "learning_starts": 0,
    "batch_size": 32,
    "gamma": 0.95,
    "train_freq": 8,
    "gradient_steps": 2,
    "target_update_interval": 1,
    "exploration_fraction": 0.0,
    "exploration_initial_eps": 0.5,
    "exploration_final_eps": 0.1,
    "max_grad_norm": 1.0,
}
# (name, learner, settings over the paper's, budget in env steps)
VARIANTS = [
    ("ppo-paper", "ppo", {}, 4096),
    ("ppo-tuned", "ppo", PPO_TUNED, 8192),
    ("ppo-other", "ppo", PPO_OTHER, 1024),
    ("ppobc-paper", "ppobc", {}, 4096),
    ("ppobc-tuned", "ppobc", PPO_TUNED, 8192),
    ("dqn-paper", "dqn", {}, 60_000),
    ("dqn-tuned", "dqn", DQN_TUNED, 6_000),
    ("dqn-other", "dqn", DQN_OTHER, 3_000),
    ("dqnrb-paper", "dqnrb", {}, 60_000),
    ("dqnrb-tuned", "dqnrb", DQN_TUNED, 6_000),
]


def content_hash(path: Path) -> str:
    """sha256 of a run file's content: an npz's arrays (names and bytes, not the zip's
    timestamps), a json's or a csv's or a parquet's values without their timings."""
    digest = hashlib.sha256()
    if path.suffix == ".npz":
        with zipfile.ZipFile(path) as archive:
            for name in sorted(archive.namelist()):
                digest.update(name.encode() + hashlib.sha256(archive.read(name)).digest())
    elif path.suffix == ".json":
        data = json.loads(path.read_text())
        if isinstance(data, dict):
            data = {k: v for k, v in data.items() if k not in TIMINGS and "wall" not in k}
        digest.update(json.dumps(data, sort_keys=True).encode())
    elif path.suffix == ".csv":
        rows = [{k: v for k, v in row.items() if k != "wall_s"} for row in csv.DictReader(path.open())]
        digest.update(json.dumps(rows, sort_keys=True).encode())
    elif path.suffix == ".parquet":
        import pyarrow.parquet as pq

        rows = [{k: v for k, v in row.items() if k != "wall_s"} for row in pq.read_table(path).to_pylist()]
        digest.update(json.dumps(rows, sort_keys=True, default=str).encode())
    else:
        digest.update(path.read_bytes())
    return digest.hexdigest()[:20]


def training_job_class():
    """TrainingJob of the tree on PYTHONPATH, before or after the learners moved into subpackages."""
    try:
        from workloads.learners.shared.training_job import TrainingJob
    except ImportError:
        from workloads.learners.training_job import TrainingJob
    return TrainingJob


def _inputs(config, shared: Path):
    """The demonstrations and BC run the warm-started learners use (made once in `shared`)."""
    from orchestrator.demo_sweep import generate
    from orchestrator.store import DemoStore
    from orchestrator.train_runs import load_demonstrations
    from workloads.learners import registry

    if not (shared / "demos").exists():
        generate(config, DemoStore(shared / "demos", create=True), use_ray=False, progress=False)
    demos = load_demonstrations(config, str(shared / "demos"))[0]
    if not (shared / "bc" / "metrics.json").exists():
        registry.get("bc").trainer("sb3")(_job(config, shared / "bc", "bc", {}, 1000, demos, None))
    return demos


def _job(config, run_dir: Path, learner: str, overrides: dict, budget: int, demos, bc_policy):
    TrainingJob = training_job_class()

    settings = replace(
        config.train, backend="jax", timesteps=budget, eval_freq=budget // 4, checkpoint_every=budget // 2
    )
    if learner.startswith("ppo"):
        settings = replace(settings, ppo=replace(settings.ppo, **overrides, pi_arch=(32, 32), vf_arch=(32, 32)))
    elif learner.startswith("dqn"):
        settings = replace(settings, dqn=replace(settings.dqn, **overrides))
    return TrainingJob(
        run_dir=run_dir,
        settings=settings,
        train_seeds=config.train_seeds,
        eval_seeds=list(config.eval_seeds)[:3],
        plant=config.plant,
        bc_policy=bc_policy,
        demonstrations=demos,
    )


def train_and_hash(out: Path, shared: Path) -> dict:
    from orchestrator.config import load_config
    from workloads.learners import registry

    try:
        from workloads.learners.sb3.dqn_ppo_settings import DQNSettings, PPOSettings
    except ImportError:  # a tree from before the learners moved into subpackages
        from workloads.learners.sb3_settings import DQNSettings, PPOSettings

    config = load_config(["configs/quick.yaml", "tests/tiny.yaml"])
    # The paper's learner settings (SB3's defaults with the paper's changes), not the quick study's.
    config = replace(config, train=replace(config.train, ppo=PPOSettings(), dqn=DQNSettings()))
    demos = _inputs(config, shared)
    hashes = {}
    for name, learner, overrides, budget in VARIANTS:
        run_dir = out / name
        registry.get(learner).trainer("jax")(_job(config, run_dir, learner, overrides, budget, demos, shared / "bc"))
        hashes[name] = {
            str(path.relative_to(run_dir)): content_hash(path)
            for path in sorted(run_dir.rglob("*"))
            if path.is_file() and "tfevents" not in path.name
        }
        print(name, json.dumps(hashes[name]), flush=True)
    (out / "hashes.json").write_text(json.dumps(hashes, indent=1) + "\n")
    return hashes


def compare(first: Path, second: Path) -> bool:
    """Print, run by run, whether two trees' hashes agree, and write the comparison (with both
    hash sets) to benchmarks/results/jax_artifact_identity.json."""
    from _common import write_results

    a, b = json.loads(first.read_text()), json.loads(second.read_text())
    verdicts = {}
    for run in sorted(set(a) | set(b)):
        files_a, files_b = a.get(run, {}), b.get(run, {})
        differing = sorted(f for f in set(files_a) | set(files_b) if files_a.get(f) != files_b.get(f))
        verdicts[run] = f"{len(files_a)} files identical" if not differing else f"differ: {differing}"
    same = all(v.endswith("identical") for v in verdicts.values())
    figures = {"first": str(first), "second": str(second), "runs": verdicts, "all_identical": same}
    write_results("jax_artifact_identity", {**figures, "hashes": {"first": a, "second": b}})
    return same


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("out", nargs="?", type=Path)
    parser.add_argument("--shared", type=Path)
    parser.add_argument("--compare", nargs=2, type=Path)
    args = parser.parse_args()
    if args.compare:
        sys.exit(0 if compare(*args.compare) else 1)
    train_and_hash(args.out, args.shared)


if __name__ == "__main__":
    main()
