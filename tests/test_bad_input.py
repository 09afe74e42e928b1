"""Bad input across the command line, configs, stores and the environment: one line saying
what and where, a non-zero exit, no traceback, and nothing written."""

import json
import os
import socket
import subprocess
import sys
import time
import zipfile
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml

import envs
from envs.params import PlantParams
from orchestrator import ray_session
from orchestrator.cli import main
from orchestrator.seeds import MAX_SEEDS, parse_seeds
from workloads.artifacts import BC_POLICY_FILE, SB3_MODEL_FILE, AgentLoadError, write_agent_metadata
from workloads.baselines import RuleBasedPolicy
from workloads.learners.shared.loading import load_agent
from workloads.run_layout import JAX_PARAMS_FILE

REPO = Path(__file__).resolve().parents[1]

# Configs that each break one limit (a field, or a product of fields), written into the workspace.
LIMIT_CONFIGS = {
    "huge-seed-range.yaml": {"demo_seeds": "1-99999999999"},
    "many-seeds.yaml": {
        "train_seeds": "1000000-1899999",
        "tuning_seeds": "2000000-2899999",
        "final_seeds": "3000000-3299999",
    },
    "long-horizon.yaml": {"horizon": 100_000},
    "huge-population.yaml": {"ga": {"population_size": 1_000_000}},
    "big-population.yaml": {"ga": {"population_size": 2_000}},
    "many-generations.yaml": {"ga": {"generations": 100_000_000}},
    "huge-buffer.yaml": {"train": {"dqn": {"buffer_size": 1_000_000_000}}},
    "wide-network.yaml": {"train": {"dqn": {"net_arch": [100_000_000]}}},
    "huge-rollout.yaml": {"train": {"ppo": {"n_steps": 1_000_000_000}}},
    "huge-bootstrap.yaml": {"benchmark": {"bootstrap_samples": 1_000_000_000}},
    "no-ga-runs.yaml": {"benchmark": {"ga_runs": 0}},
    "unknown-learner.yaml": {"learners": {"dqn": 2, "sac": 3}},
    "no-learner-runs.yaml": {"learners": {"bc": 0}},
    "many-ga-runs.yaml": {"benchmark": {"ga_runs": 1_000_000}},
    "huge-chunk.yaml": {"demos": {"chunk_size": 100_000}},
    "huge-bale.yaml": {"plant": {"bale_size": 10**20}},
    "negative-train-seed.yaml": {"train": {"seed": -1}},
    "negative-ga-seed.yaml": {"demos": {"ga_seed": -1}},
    "many-trials.yaml": {"tune": {"trials": 1_000_000_000}},
    "many-evaluations.yaml": {"train": {"timesteps": 100_000_000, "eval_freq": 1}},
    "huge-space.yaml": {"tune": {"space": {"buffer_size": {"distribution": "int_log", "low": 1000, "high": 10**12}}}},
}


LOGLINEAR_RATE = {"learning_rate": {"distribution": "loguniform", "low": 1e-4, "high": 1e-3}}
# Configs whose settings each pass their own checks but cannot work together (or with the
# budget, or with the demonstrations): refused before anything starts, not by a library after.
CLASH_CONFIGS = {
    "ppo-batch-above-rollout.yaml": {"train": {"ppo": {"batch_size": 4096}}},
    "ppo-batch-of-one.yaml": {"train": {"ppo": {"batch_size": 1}}},
    "late-learning-start.yaml": {"train": {"eval_freq": 1000, "dqn": {"learning_starts": 5000}}},
    "eval-every-1000.yaml": {"train": {"eval_freq": 1000}},
    "no-entropy.yaml": {"train": {"ppo": {"ent_coef": 0.0}}},
    "short-run.yaml": {"train": {"timesteps": 1000, "eval_freq": 1000}},
    "late-grace.yaml": {"tune": {"grace_period": 200_000}},
    "float-batch-space.yaml": {"tune": {"space": {"batch_size": {"distribution": "uniform", "low": 16, "high": 64}}}},
    "text-batch-space.yaml": {"tune": {"space": {"batch_size": {"distribution": "categorical", "choices": ["big"]}}}},
    "ppo-batch-space.yaml": {"tune": {"space": {"batch_size": {"distribution": "categorical", "choices": [64, 4096]}}}},
    "late-start-space.yaml": {
        "tune": {"space": {"learning_starts": {"distribution": "int_log", "low": 1000, "high": 200_000}}}
    },
    "quick-study-of-paper-dqn.yaml": {
        "train": {"dqn": {"learning_starts": 50_000}},
        "tune": {"timesteps": 6000, "eval_freq": 1000, "grace_period": 1000, "space": LOGLINEAR_RATE},
    },
    "bc-batch-above-demos.yaml": {"train": {"bc": {"batch_size": 5000}}, "tune": {"space": LOGLINEAR_RATE}},
    "small-replay-buffer.yaml": {"train": {"dqn": {"buffer_size": 100}}, "tune": {"space": LOGLINEAR_RATE}},
    "name-outside-runs.yaml": {"name": "../elsewhere"},
    "no-name.yaml": {"name": ""},
}


@pytest.fixture
def workspace(tmp_path, monkeypatch):
    """A scratch directory with a few bad files; the test checks nothing new appears in it."""
    monkeypatch.chdir(tmp_path)
    return _write_bad_files(tmp_path)


def _write_bad_files(tmp_path: Path) -> Path:
    (tmp_path / "a-file").write_text("not a directory")
    (tmp_path / "bad-key.yaml").write_text(yaml.safe_dump({"ga": {"popsize": 3}}))
    (tmp_path / "bad-type.yaml").write_text(yaml.safe_dump({"ga": {"population_size": "ten"}}))
    (tmp_path / "negative.yaml").write_text(yaml.safe_dump({"train": {"timesteps": -5}}))
    (tmp_path / "overlap.yaml").write_text(yaml.safe_dump({"train_seeds": "10108-10110"}))
    (tmp_path / "not-yaml.yaml").write_text("ga: {population_size: [\n")
    (tmp_path / "list.yaml").write_text("- 1\n- 2\n")
    (tmp_path / "bad-range.yaml").write_text(yaml.safe_dump({"demo_seeds": "9-3"}))
    old = tmp_path / "old-store"
    old.mkdir()
    (old / "_store.json").write_text(json.dumps({"format": "evodemo-demo-store", "schema_version": 0}))
    (tmp_path / "foreign").mkdir()
    (tmp_path / "foreign" / "notes.txt").write_text("someone else's directory")
    for name, data in {**LIMIT_CONFIGS, **CLASH_CONFIGS}.items():
        (tmp_path / name).write_text(yaml.safe_dump(data))
    (tmp_path / "binary.yaml").write_bytes(b"\xff\xfe\x00\x81 not text")
    (tmp_path / "huge-file.yaml").write_text("name: big\n" + "# padding\n" * 120_000)
    # Nine levels of ten aliases: a few hundred bytes that stand for a billion values.
    bomb = ["a0: &a0 [1, 1, 1, 1, 1, 1, 1, 1, 1, 1]"]
    bomb += [f"a{i}: &a{i} [{', '.join([f'*a{i - 1}'] * 10)}]" for i in range(1, 9)]
    (tmp_path / "alias-bomb.yaml").write_text("\n".join(bomb) + "\n")
    return tmp_path


QUICK = os.path.abspath("configs/quick.yaml")

CASES = [
    (["frobnicate"], "invalid choice: 'frobnicate'"),
    (["demos"], "the following arguments are required"),
    (["demos", "generate", "--config", QUICK, "--seeds", "10-5"], "range '10-5' ends before it starts"),
    (["demos", "generate", "--config", QUICK, "--seeds", "a-b"], "'a-b' is not a seed"),
    (["demos", "generate", "--config", QUICK, "--seeds", "1,,2"], "'' is not a seed"),
    (
        ["demos", "generate", "--config", QUICK, "--config", "overlap.yaml", "--store", "s"],
        "demo_seeds and train_seeds overlap in seeds 10108-10110",
    ),
    (
        ["demos", "generate", "--config", QUICK, "--config", "bad-key.yaml", "--store", "s"],
        "ga.popsize: unknown setting",
    ),
    (
        ["demos", "generate", "--config", QUICK, "--config", "bad-type.yaml", "--store", "s"],
        "ga.population_size: expected a whole number, got 'ten'",
    ),
    (["demos", "generate", "--config", QUICK, "--config", "not-yaml.yaml", "--store", "s"], "not valid YAML at line"),
    (["demos", "generate", "--config", "list.yaml", "--store", "s"], "expected a mapping of settings"),
    (
        ["demos", "generate", "--config", QUICK, "--config", "bad-range.yaml", "--store", "s"],
        "demo_seeds: range '9-3' ends before it starts",
    ),
    (["demos", "generate", "--config", "missing.yaml"], "config file 'missing.yaml' does not exist"),
    (["demos", "generate", "--config", QUICK, "--store", "a-file"], "is a file; a store is a directory"),
    (["demos", "generate", "--config", QUICK, "--store", "foreign"], "is a directory with other content"),
    (["demos", "summary", "--store", "old-store"], "schema version 0"),
    (["demos", "query", "--store", "nowhere"], "generate demonstrations first"),
    (["train", "--config", QUICK, "--config", "negative.yaml", "--algo", "dqn"], "train.timesteps: must be at least 1"),
    (["train", "--config", QUICK, "--timesteps", "-100"], "argument --timesteps"),
    (["train", "--config", QUICK, "--algo", "sac"], "unknown learner 'sac'"),
    (["train", "--config", QUICK, "--algo", "bc", "--store", "nowhere"], "generate demonstrations first"),
    (["benchmark", "--config", QUICK, "--models", "nowhere", "--no-ray"], "--models: 'nowhere' does not exist"),
    (["benchmark", "--config", QUICK, "--models", ".", "--seeds", "10108", "--no-ray"], "must be held out"),
    (["env", "rollout", "--seed", "1.5"], "expected a whole number, got '1.5'"),
    (["env", "plot", "--seed", "1", "-o", "missing-dir/episode.png"], "cannot write 'missing-dir/episode.png'"),
    (["search", "exhaustive", "--seed", "0", "--steps", "31"], "use at most 30"),
    (["report", "nowhere"], "RUN_DIR: 'nowhere' does not exist"),
    (["report", "."], "no config.yaml"),
]

GENERATE = ["demos", "generate", "--config", QUICK]

# Counts a user types or a config holds, far too large: each is refused by arithmetic, with the
# limit named, before anything is built from it (see test_huge_inputs_are_refused_by_arithmetic).
HUGE_CASES = [
    ([*GENERATE, "--seeds", "1-99999999999"], "a seed set must hold at most 1000000 seeds, got 99999999999"),
    ([*GENERATE, "--seeds", "1-600000,500001-1000001"], "at most 1000000 seeds, got 1000001"),
    ([*GENERATE, "--config", "huge-seed-range.yaml", "--store", "s"], "demo_seeds: a seed set must hold at most"),
    ([*GENERATE, "--workers", "100000"], "argument --workers: must be at most"),
    (["env", "rollout", "--seed", "1", "--steps", "100000000"], "argument --steps: must be at most 10000"),
    (["search", "ga", "--seed", "1", "--steps", "100000000"], "argument --steps: must be at most 10000"),
    (
        ["search", "ga", "--seed", "1", "--steps", "10000", "--config", QUICK, "--config", "big-population.yaml"],
        "population_size x horizon must be at most 10000000 actions held at once, got 2000 x 10000",
    ),
    (["train", "--config", QUICK, "--timesteps", "10000000000"], "argument --timesteps: must be at most 100000000"),
    (
        ["train", "--config", QUICK, "--timesteps", "100000000", "--algo", "dqn"],
        "--timesteps: eval_freq must be at least 10000 for a budget of 100000000 steps",
    ),
    (["train", "--config", QUICK, "--runs", "1000000"], "argument --runs: must be at most 1000"),
    (["run", "--config", QUICK, "--runs", "1000000"], "argument --runs: must be at most 1000"),
    (["benchmark", "--config", QUICK, "--runs", "1000000"], "argument --runs: must be at most 1000"),
    (
        ["benchmark", "--config", QUICK, "--seeds", "1000000-1100000", "--out", "b", "--no-ray"],
        "benchmark.bootstrap_samples x --seeds: must be at most 100000000 draws, got 5000 x 100001",
    ),
    (["tune", "dqn", "--config", QUICK, "--trials", "1000000000"], "argument --trials: must be at most 10000"),
    (["tune", "dqn", "--config", QUICK, "--concurrency", "100000"], "argument --concurrency: must be at most 1000"),
    (
        ["tune", "dqn", "--config", QUICK, "--config", "huge-space.yaml"],
        "tune.space.buffer_size.high: 1000000000000 is refused: buffer_size must be at most 5000000",
    ),
    (["teachers", "--config", QUICK, "--steps", "1000000"], "argument --steps: must be at most 10000"),
    (["demos", "compact", "--store", "nowhere", "--rows-per-file", "10000000000"], "must be at most 1000000"),
    ([*GENERATE, "--config", "long-horizon.yaml", "--store", "s"], "horizon: must be in 1..10000, got 100000"),
    (
        [*GENERATE, "--config", "huge-population.yaml", "--store", "s"],
        "ga.population_size x horizon: must be at most 10000000 actions held at once, got 1000000 x 100",
    ),
    ([*GENERATE, "--config", "many-generations.yaml", "--store", "s"], "ga.generations: must be at most 10000"),
    ([*GENERATE, "--config", "huge-buffer.yaml", "--store", "s"], "train.dqn.buffer_size: must be at most 5000000"),
    ([*GENERATE, "--config", "wide-network.yaml", "--store", "s"], "train.dqn.net_arch: must hold layer widths"),
    ([*GENERATE, "--config", "huge-rollout.yaml", "--store", "s"], "train.ppo.n_steps: must be at most 1000000"),
    (
        [*GENERATE, "--config", "huge-bootstrap.yaml", "--store", "s"],
        "benchmark.bootstrap_samples: must be at most 1000000",
    ),
    ([*GENERATE, "--config", "no-ga-runs.yaml", "--store", "s"], "benchmark.ga_runs: must be at least 1, got 0"),
    ([*GENERATE, "--config", "unknown-learner.yaml", "--store", "s"], "learners.sac: is not a learner; known: bc, dqn"),
    (
        [*GENERATE, "--config", "no-learner-runs.yaml", "--store", "s"],
        "learners.bc: must be a number of runs in 1..1000, got 0",
    ),
    ([*GENERATE, "--config", "many-ga-runs.yaml", "--store", "s"], "benchmark.ga_runs: must be at most 1000,"),
    (
        [*GENERATE, "--config", "huge-chunk.yaml", "--store", "s"],
        "demos.chunk_size x horizon: must be at most 1000000 transitions per task",
    ),
    ([*GENERATE, "--config", "huge-bale.yaml", "--store", "s"], "plant.bale_size: must be at most 1000000"),
    ([*GENERATE, "--config", "many-trials.yaml", "--store", "s"], "tune.trials: must be at most 10000"),
    (
        [*GENERATE, "--config", "many-evaluations.yaml", "--store", "s"],
        "train.eval_freq: must be at least 10000 for a budget of 100000000 steps (at most 10000 evaluations",
    ),
    ([*GENERATE, "--config", "huge-file.yaml", "--store", "s"], "a config file must be at most 1000000 bytes"),
    ([*GENERATE, "--config", "alias-bomb.yaml", "--store", "s"], "a config must hold at most 100000 values"),
]

CASES += [
    ([*GENERATE, "--seeds", "99999999999999999999"], "is too large (at most 9223372036854775807)"),
    (["env", "rollout", "--seed", "99999999999999999999"], "argument --seed: must be at most 9223372036854775807"),
    (["env", "rollout", "--seed", "1", "--steps", "9" * 5000], "--steps: must be at most 10000, got a number of 5000"),
    ([*GENERATE, "--config", "binary.yaml", "--store", "s"], "binary.yaml: not valid YAML"),
    (
        [*GENERATE, "--config", "many-seeds.yaml", "--store", "s"],
        "must hold at most 2000000 seeds together, got 2100049",
    ),
    ([*GENERATE, "--config", "negative-train-seed.yaml", "--store", "s"], "train.seed: must be at least 0, got -1"),
    ([*GENERATE, "--config", "negative-ga-seed.yaml", "--store", "s"], "demos.ga_seed: must be at least 0, got -1"),
    (["train", "--config", QUICK, "--address", "no-port-here"], "expected the HOST:PORT of a Ray head"),
    (["demos", "query", "--store", "nowhere", "--min-margin", "nan"], "argument --min-margin: expected a finite"),
    (["demos", "query", "--store", "nowhere", "--columns", "seed,seed"], "'seed' is given twice"),
    (
        ["demos", "query", "--store", "nowhere", "-o", "a-file/rows.csv"],
        "cannot write 'a-file/rows.csv': the directory 'a-file' is a file",
    ),
    (["compare", "nowhere", "nowhere", "--json", "missing-dir/c.json"], "cannot write 'missing-dir/c.json'"),
    (
        ["compare", "nowhere", "nowhere", "--improvement-figure", "missing-dir/p.png"],
        "cannot write 'missing-dir/p.png'",
    ),
    (["search", "ga", "--seed", "1", "--plot", "foreign"], "cannot write 'foreign': it is a directory"),
]

TRAIN = ["train", "--config", QUICK]
TUNE_DQN = ["tune", "dqn", "--config", QUICK]

# Settings that cannot train together, on their budget, or in a study: one line naming the
# fields and the numbers, before anything is written (a library would fail, or silently learn
# nothing, once the runs had started).
CASES += [
    (
        [*TRAIN, "--algo", "ppo", "--config", "ppo-batch-above-rollout.yaml"],
        "train.ppo.batch_size: must be at most n_steps (1024), got 4096",
    ),
    ([*TRAIN, "--algo", "ppo", "--config", "ppo-batch-of-one.yaml"], "train.ppo.batch_size: must be at least 2, got 1"),
    (
        [*TRAIN, "--algo", "dqn", "--timesteps", "1000"],
        "train.eval_freq: must be at most the budget of 1000 env steps, got 5000",
    ),
    (
        [*TRAIN, "--algo", "dqn", "--config", "late-learning-start.yaml", "--timesteps", "4000"],
        "train.dqn.learning_starts: must be below the budget of 4000 env steps, got 5000",
    ),
    (
        [*TRAIN, "--algo", "ppo", "--config", "eval-every-1000.yaml", "--timesteps", "1000"],
        "train.ppo.n_steps: must be at most the budget of 1000 env steps, got 1024",
    ),
    (
        [*TRAIN, "--algo", "bcpi", "--timesteps", "1000"],
        "must be at least 5150 simulator steps for bcpi (one episode with 100 branches), got 1000",
    ),
    (
        [*TRAIN, "--algo", "ppobc_kl", "--config", "no-entropy.yaml"],
        "train.ppo.ent_coef: must be above 0 for ppobc_kl",
    ),
    (
        ["run", "--config", QUICK, "--config", "short-run.yaml", "--no-ray"],
        "train.dqn.learning_starts: must be below the budget of 1000 env steps, got 1000: DQN would end",
    ),
    (
        [*TUNE_DQN, "--config", "late-grace.yaml"],
        "tune.grace_period: must be at most timesteps x runs_per_trial (100000 x 1 steps), got 200000",
    ),
    (
        [*TUNE_DQN, "--config", "float-batch-space.yaml"],
        "tune.space.batch_size.distribution: batch_size is a whole number; search it with int",
    ),
    (
        [*TUNE_DQN, "--config", "text-batch-space.yaml"],
        "tune.space.batch_size.choices[0]: 'big' is refused: batch_size takes a value of type int",
    ),
    (
        ["tune", "ppo", "--config", QUICK, "--config", "ppo-batch-space.yaml"],
        "tune.space.batch_size.choices[1]: 4096 is refused: batch_size must be at most n_steps (1024)",
    ),
    (
        [*TUNE_DQN, "--config", "late-start-space.yaml"],
        "tune.space.learning_starts.high: 200000 is refused: train.dqn.learning_starts must be below the budget",
    ),
    (
        [*TUNE_DQN, "--config", "quick-study-of-paper-dqn.yaml"],
        "learning_starts: must be below the budget of 6000 env steps, got 50000: DQN would end before its first "
        "gradient step (every trial of the dqn study, whose budget is tune.timesteps 6000",
    ),
]

# Found by reading every command as an adversary would.
CASES += [
    (["run", "--config", QUICK, "--out", "", "--no-ray"], "--out: expected a path or URI, got ''"),
    ([*GENERATE, "--store", " "], "--store: expected a path or URI, got ' '"),
    (["compare", "nowhere", ""], "RUN_B: expected a path or URI, got ''"),
    ([*GENERATE, "--config", "name-outside-runs.yaml"], "name: must be a plain directory name"),
    (["run", "--config", QUICK, "--config", "no-name.yaml", "--no-ray"], "name: must be a plain directory name"),
    (["search", "ga", "--seed", "1", "--plot", "fitness.xyz"], "--plot: cannot write a figure to 'fitness.xyz'"),
    (["env", "plot", "--seed", "1", "-o", "episode"], "-o: cannot write a figure to 'episode': end its name with"),
    (["compare", "nowhere", "nowhere", "--figure", "f.txt"], "--figure: cannot write a figure to 'f.txt'"),
]

# Settings that cannot train on the demonstrations a store holds, known once it is read (the
# tiny config's accepted demonstrations, a few hundred transitions): STORE is that store.
DEMONSTRATION_CASES = [
    (
        [*TRAIN, "--config", "tests/tiny.yaml", "--config", "bc-batch-above-demos.yaml", "--algo", "bc"],
        "demonstration transitions BC trains on, got 5000; lower it, or generate demonstrations on more seeds",
    ),
    (
        [*TRAIN, "--config", "tests/tiny.yaml", "--config", "small-replay-buffer.yaml", "--algo", "dqnrb"],
        "train.dqn.buffer_size: must hold the",
    ),
    (
        ["tune", "bc", "--config", QUICK, "--config", "tests/tiny.yaml", "--config", "bc-batch-above-demos.yaml"],
        "demonstration transitions BC trains on, got 5000; lower it, or generate demonstrations on more seeds (the bc",
    ),
    (
        ["tune", "ppobc", "--config", QUICK, "--config", "tests/tiny.yaml", "--config", "bc-batch-above-demos.yaml"],
        "(the BC policy the ppobc study starts from)",
    ),
    (
        ["tune", "dqnrb", "--config", QUICK, "--config", "tests/tiny.yaml", "--config", "small-replay-buffer.yaml"],
        "preloads, got 100: the last ones would overwrite the first before learning starts (the dqnrb study)",
    ),
]


def _case_id(argv: list[str]) -> str:
    return " ".join("QUICK" if a == QUICK else a for a in argv)[:70]


def _files(root: Path) -> list[Path]:
    return sorted(p.relative_to(root) for p in root.rglob("*"))


def _refused_in_one_line(argv: list[str], message: str, root: Path, capsys) -> None:
    before = _files(root)
    assert main(argv) == 2
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1, captured.err
    assert message in lines[0]
    assert "Traceback" not in captured.err + captured.out
    assert _files(root) == before


@pytest.mark.parametrize("argv, message", CASES, ids=[_case_id(c[0]) for c in CASES])
def test_bad_command_line_input_is_one_line_and_writes_nothing(argv, message, workspace, capsys):
    _refused_in_one_line(argv, message, workspace, capsys)


@pytest.mark.parametrize("argv, message", DEMONSTRATION_CASES, ids=[_case_id(c[0]) for c in DEMONSTRATION_CASES])
def test_settings_the_demonstrations_cannot_train_are_one_line_and_write_nothing(
    argv, message, workspace, capsys, tiny_bc_run
):
    (workspace / "tests").mkdir()
    (workspace / "tests" / "tiny.yaml").write_text((REPO / "tests" / "tiny.yaml").read_text())
    _refused_in_one_line([*argv, "--store", str(tiny_bc_run / "demos")], message, workspace, capsys)


def test_the_reliability_page_states_the_size_of_the_bad_input_table():
    text = " ".join((REPO / "docs" / "reliability.md").read_text().split())
    rows = CASES + HUGE_CASES + DEMONSTRATION_CASES
    # A command line given twice would be counted twice and check one thing.
    repeated = [argv for argv, times in Counter(tuple(row[0]) for row in rows).items() if times > 1]
    assert not repeated, f"command lines in the table more than once: {repeated}"
    (environment_cases,) = [
        mark.args[1]
        for mark in test_bad_input_to_the_environment_and_policies_is_named.pytestmark
        if mark.name == "parametrize"
    ]
    assert (
        f"A table of {len(rows)} bad command lines, configs and stores, {len(DAMAGED_ARTIFACTS)} damaged or foreign "
        f"model artifacts and {len(environment_cases)} bad environment and policy inputs"
    ) in text
    assert f"the {len(HUGE_CASES)} huge or out-of-range inputs among them" in text


SANDBOX_MEMORY = 4 << 30
"""Address space of the process that runs the huge cases: were a limit lost, the case fails
with a MemoryError instead of taking the machine down, as `--seeds 1-99999999999` once did."""

# Runs each case twice (the first imports what the command needs) and measures the second.
_SANDBOX = """
import contextlib, io, json, resource, sys, time, tracemalloc
from pathlib import Path
resource.setrlimit(resource.RLIMIT_AS, (int(sys.argv[1]), int(sys.argv[1])))
from orchestrator.cli import main
root = Path.cwd()
files = lambda: sorted(str(p.relative_to(root)) for p in root.rglob("*"))
outcomes = []
for argv in json.loads(sys.stdin.read()):
    before = files()
    with contextlib.redirect_stderr(io.StringIO()), contextlib.redirect_stdout(io.StringIO()):
        main(argv)
    err, out = io.StringIO(), io.StringIO()
    tracemalloc.start()
    started = time.perf_counter()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(out):
        code = main(argv)
    elapsed = time.perf_counter() - started
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    wrote = sorted(set(files()) - set(before))
    outcomes.append(dict(code=code, err=err.getvalue(), out=out.getvalue(), peak=peak, elapsed=elapsed, wrote=wrote))
print("OUTCOMES " + json.dumps(outcomes))
"""


@pytest.fixture(scope="module")
def huge_outcomes(tmp_path_factory) -> list[dict]:
    """What each of HUGE_CASES did in a process limited to SANDBOX_MEMORY."""
    root = _write_bad_files(tmp_path_factory.mktemp("huge"))
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")])}
    result = subprocess.run(
        [sys.executable, "-c", _SANDBOX, str(SANDBOX_MEMORY)],
        input=json.dumps([argv for argv, _ in HUGE_CASES]),
        cwd=root,
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
    )
    marked = [line for line in result.stdout.splitlines() if line.startswith("OUTCOMES ")]
    assert result.returncode == 0 and marked, result.stderr[-3000:]
    return json.loads(marked[-1].removeprefix("OUTCOMES "))


@pytest.mark.slow
@pytest.mark.parametrize("index", range(len(HUGE_CASES)), ids=[_case_id(c[0]) for c in HUGE_CASES])
def test_huge_inputs_are_refused_by_arithmetic_in_one_line(index, huge_outcomes):
    """One line, exit 2, nothing written, and, on a run after the command's imports, next to no
    memory and time: the size was computed, nothing was built from it."""
    outcome, message = huge_outcomes[index], HUGE_CASES[index][1]
    lines = outcome["err"].strip().splitlines()
    assert outcome["code"] == 2 and len(lines) == 1, outcome["err"][-2000:]
    assert message in lines[0]
    assert "Traceback" not in outcome["err"] + outcome["out"]
    assert outcome["wrote"] == []
    assert outcome["peak"] < 20 * 2**20, f"{outcome['peak'] / 2**20:.0f} MiB allocated"
    assert outcome["elapsed"] < 10, f"{outcome['elapsed']:.1f} s"


def test_a_seed_set_of_exactly_the_limit_is_accepted_and_one_more_is_not():
    assert len(parse_seeds(f"0-{MAX_SEEDS - 1}")) == MAX_SEEDS
    assert len(parse_seeds(f"0-{MAX_SEEDS // 2},{MAX_SEEDS // 4}-{MAX_SEEDS - 1}")) == MAX_SEEDS
    with pytest.raises(ValueError, match=f"at most {MAX_SEEDS} seeds, got {MAX_SEEDS + 1}"):
        parse_seeds(f"0-{MAX_SEEDS}")


def test_a_sweep_asked_for_by_code_is_bounded_before_the_store_is_read():
    from orchestrator.config import load_config
    from orchestrator.demo_sweep import generate

    with pytest.raises(ValueError, match=f"at most {MAX_SEEDS} seeds"):
        generate(load_config(QUICK), None, seeds=range(10**11), use_ray=False, progress=False)


def _free_loopback_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def test_an_address_where_nothing_listens_is_one_line_within_seconds_and_leaves_no_store(workspace, capsys):
    address = f"127.0.0.1:{_free_loopback_port()}"
    started = time.monotonic()
    _refused_in_one_line(
        [*GENERATE, "--address", address, "--store", "s"],
        f"--address {address}: no Ray cluster answers there",
        workspace,
        capsys,
    )
    assert time.monotonic() - started < 30
    assert not (workspace / "s").exists()


def test_an_address_where_something_else_listens_is_one_line_within_the_timeout(workspace, capsys, monkeypatch):
    monkeypatch.setattr(ray_session, "CONNECT_TIMEOUT_S", 1.0)
    with socket.socket() as listener:
        listener.bind(("127.0.0.1", 0))
        listener.listen()
        address = f"127.0.0.1:{listener.getsockname()[1]}"
        started = time.monotonic()
        _refused_in_one_line(
            [*GENERATE, "--address", address, "--store", "s"],
            "something listens there but does not answer as a Ray cluster",
            workspace,
            capsys,
        )
        assert time.monotonic() - started < 10


@pytest.mark.parametrize(
    "call, error, message",
    [
        (lambda: envs.SortingPlantEnv().step(0), RuntimeError, "call reset() before step()"),
        (lambda: _stepped_env().step(2), ValueError, "sensor mode 0 or 1, got 2"),
        (lambda: RuleBasedPolicy().predict(np.full(33, np.nan)), ValueError, "contains NaN"),
        (lambda: RuleBasedPolicy().predict(np.zeros(32)), ValueError, "must have shape (33,)"),
        (lambda: envs.simulate(0, [[0, 1, 7]]), ValueError, "got 7 for plant 0 at step 2"),
        (lambda: envs.SortingPlantEnv(seed_pool=[]), ValueError, "seed_pool must be a non-empty list"),
        (lambda: envs.SortingPlantEnv(thresholds=(0.9, 0.9)), ValueError, "thresholds must be four purities"),
    ],
)
def test_bad_input_to_the_environment_and_policies_is_named(call, error, message):
    with pytest.raises(error) as raised:
        call()
    assert message in str(raised.value) and "\n" not in str(raised.value)


def _stepped_env():
    env = envs.SortingPlantEnv()
    env.reset(seed=0)
    return env


def test_a_model_artifact_of_the_wrong_learner_is_refused(tmp_path):
    meta = {"learner": "bc", "env_id": "SortingPlant-v0"}
    (tmp_path / "agent.json").write_text(json.dumps(meta))
    with pytest.raises(AgentLoadError, match="of learner 'bc', expected 'dqn'"):
        load_agent(tmp_path, expected_learner="dqn")
    meta["env_id"] = "CartPole-v1"
    (tmp_path / "agent.json").write_text(json.dumps(meta))
    with pytest.raises(AgentLoadError, match="trained on 'CartPole-v1'"):
        load_agent(tmp_path)


def _npz(path: Path, arrays: dict) -> None:
    with open(path, "wb") as file:
        np.savez(file, **arrays)


# What agent.json says of a run on the compiled backend.
JAX_METADATA = {
    "ppo": {"backend": "jax", "network": "actor_critic", "pi_arch": [32, 32], "vf_arch": [32, 32]},
    "dqn": {"backend": "jax", "network": "q_network", "net_arch": [64, 64]},
}


def _run_dir(root: Path, learner: str, artifact: str, **extra) -> Path:
    """A run directory whose agent.json is right for this plant, with no artifact yet."""
    run_dir = root / learner
    run_dir.mkdir()
    write_agent_metadata(run_dir, learner, envs.SortingPlantEnv(), artifact, PlantParams(), extra or None)
    return run_dir


class _Payload:
    def __reduce__(self):
        return (print, ("this must never run",))


def _bc_state(path: Path, state) -> None:
    torch.save(state, path)


def _sb3_zip(path: Path, entries: dict) -> None:
    with zipfile.ZipFile(path, "w") as archive:
        for name, data in entries.items():
            archive.writestr(name, data)


# A pickled object, for SB3's data entry: torch refuses it, and its own message would advise
# loading with weights_only=False.
_PICKLED = {
    "data": json.dumps({"policy_class": {":type:": "<class 'x'>", ":serialized:": "gARLAS4="}}),
    "policy.pth": b"x",
}

DAMAGED_ARTIFACTS = [
    ("bc", BC_POLICY_FILE, lambda p: p.write_bytes(b"\x00garbage" * 20), "damaged, or not a policy state dict"),
    ("bc", BC_POLICY_FILE, lambda p: p.write_bytes(b""), "damaged, or not a policy state dict"),
    ("bc", BC_POLICY_FILE, lambda p: _bc_state(p, {"x": _Payload()}), "damaged, or not a policy state dict"),
    ("bc", BC_POLICY_FILE, lambda p: _bc_state(p, {"weight": torch.zeros(3)}), "holds no state dict of this"),
    ("bc", BC_POLICY_FILE, lambda p: _bc_state(p, [1, 2, 3]), "holds no state dict of this learner's network"),
    ("dqn", SB3_MODEL_FILE, lambda p: p.write_bytes(b"not a zip"), "not a stable-baselines3 model archive"),
    ("dqn", SB3_MODEL_FILE, lambda p: _sb3_zip(p, {"notes.txt": "hi"}), "damaged, or not a model written by evodemo"),
    ("dqn", SB3_MODEL_FILE, lambda p: _sb3_zip(p, {"data": "{not json"}), "damaged, or not a model written by"),
    ("dqn", SB3_MODEL_FILE, lambda p: _sb3_zip(p, _PICKLED), "damaged, or not a model written by evodemo"),
    ("ppo", JAX_PARAMS_FILE, lambda p: p.write_bytes(b"not an npz"), "damaged, or not the parameters agent.json"),
    ("ppo", JAX_PARAMS_FILE, lambda p: _npz(p, {"pi/0/kernel": np.zeros((3, 3), np.float32)}), "not the parameters"),
    ("ppo", JAX_PARAMS_FILE, lambda p: _npz(p, {"pi/0/kernel": np.array([_Payload()])}), "not the parameters"),
    ("dqn", JAX_PARAMS_FILE, lambda p: _npz(p, {"0/kernel": np.zeros((33, 64), np.float64)}), "not the parameters"),
]


@pytest.mark.parametrize(
    "learner, artifact, damage, message",
    DAMAGED_ARTIFACTS,
    ids=[f"{a[0]}-{i}" for i, a in enumerate(DAMAGED_ARTIFACTS)],
)
def test_a_damaged_or_foreign_artifact_is_named_and_no_weaker_loading_is_advised(
    learner, artifact, damage, message, tmp_path, capsys
):
    if artifact == JAX_PARAMS_FILE:
        meta = JAX_METADATA[learner]
    else:
        meta = {"algorithm": "DQN"} if learner == "dqn" else {}
    run_dir = _run_dir(tmp_path, learner, artifact, **meta)
    damage(run_dir / artifact)
    with pytest.raises(AgentLoadError) as raised:
        load_agent(run_dir)
    text = str(raised.value)
    assert message in text and str(run_dir / artifact) in text and "\n" not in text
    assert "retrain it" in text
    said = text + "".join(capsys.readouterr())
    assert "weights_only" not in said and "arbitrary code" not in said and "this must never run" not in said
