"""The contract every registered learner keeps, tested once over the registry: it trains on a
tiny budget, writes its artifact, loads with load_agent, acts, is benchmarked and appears in
the report. A learner registered here, from inside a test, goes through the same."""

import json
import shutil
from dataclasses import replace
from pathlib import Path
from unittest import mock

import numpy as np
import pyarrow.parquet as pq
import pytest
import yaml

from envs import SortingPlantEnv
from envs.settings import SettingError
from orchestrator.benchmark_runs import BENCHMARK, latest_results, run_benchmark
from orchestrator.config import load_config
from orchestrator.report import build_report
from orchestrator.store import ResultsStore
from orchestrator.train_runs import parse_algos, train
from workloads.evaluation.episodes import play, play_seeds
from workloads.learners import registry
from workloads.learners.sb3.demo_dqn import DemoDQNSettings
from workloads.learners.shared.loading import load_agent
from workloads.learners.torch_only.bcpi import BCPISettings, plant_steps_per_episode
from workloads.run_layout import run_path

TINY = load_config(["configs/quick.yaml", "tests/tiny.yaml"])
# Budgets every learner can spend in a second or two: bcpi needs two branched episodes.
CONTRACT = replace(
    TINY,
    train=replace(
        TINY.train,
        bcpi=BCPISettings(simulator_steps=2 * 5150, seeds_per_iteration=2, epochs=2),
        demo_dqn=DemoDQNSettings(pretrain_steps=20),
    ),
)
BENCHMARK_SEEDS = [1, 2]


def _study(root, config, names, bc_run):
    """Train `names` into ROOT/models (BC copied from the shared BC run), benchmark, report."""
    models = root / "models"
    models.mkdir(parents=True)
    shutil.copytree(bc_run / "models" / "bc", run_path(models, "bc", 0))
    report = train(config, names, models, str(bc_run / "demos"), use_ray=False, progress=False)
    bench = run_benchmark(config, models, root / "benchmark", BENCHMARK_SEEDS, use_ray=False, progress=False)
    build_report(root, config)
    return report, bench


# Every (learner, backend) it has: the contract holds on each backend alike.
CASES = [(name, backend) for name in registry.names() for backend in registry.get(name).backends]
IDS = [f"{name}-{backend}" for name, backend in CASES]


@pytest.fixture(scope="module")
def studies(tmp_path_factory, tiny_bc_run):
    """backend -> (root, training outcome, benchmark outcome) of a tiny study of every learner
    that has the backend, trained on it (made once per backend, when a test first asks)."""
    made = {}

    def study(backend: str):
        if backend not in made:
            root = tmp_path_factory.mktemp(f"contract-{backend}")
            config = replace(CONTRACT, train=replace(CONTRACT.train, backend=backend))
            names = [name for name in registry.names() if backend in registry.get(name).backends]
            made[backend] = (root, *_study(root, config, names, tiny_bc_run))
        return made[backend]

    return study


@pytest.mark.parametrize("name, backend", CASES, ids=IDS)
def test_a_registered_learner_trains_within_its_budget_and_writes_its_artifact(name, backend, studies):
    root, report, _ = studies(backend)
    spec = registry.get(name)
    assert not report.failed, report.failed
    run_dir = run_path(root / "models", name, 0)
    artifact = {"sb3": "model.zip" if spec.artifact == registry.SB3_ZIP else "bc_policy.pt", "jax": "jax_params.npz"}
    for file in (artifact[backend], "agent.json", "metrics.json", "config.yaml", "learning_curve.parquet"):
        assert (run_dir / file).is_file(), file
    metrics = json.loads((run_dir / "metrics.json").read_text())
    assert (metrics["learner"], metrics["backend"]) == (name, backend)
    # What the run did, in its budget unit, as it counted it (metrics["timesteps"] is the budget it was given).
    last_evaluation = pq.read_table(run_dir / "learning_curve.parquet")["timesteps"].to_pylist()[-1]
    done = {
        "env step": lambda: metrics["env_steps"],
        "plant step": lambda: metrics["simulator_steps"],
        "epoch": lambda: last_evaluation // metrics["demonstration_transitions"],
    }[spec.budget_unit]()
    budget = spec.budget_of(CONTRACT.train)
    if spec.budget_unit == "plant step":  # episodes are planned at their dearest cost: never over
        assert budget - plant_steps_per_episode(100) < done <= budget
    else:
        assert done == budget
    assert (metrics["demonstrations"] is not None) == spec.depends_on_demonstrations
    decided = yaml.safe_load((run_dir / "config.yaml").read_text()) if name != "bc" else None
    if decided is not None:
        assert set(decided["train"]) - set(CONTRACT.train.shared()) == set(spec.sections_read())
        assert decided["train"].get("backend", "sb3") == backend


@pytest.mark.parametrize("name, backend", CASES, ids=IDS)
def test_a_registered_learner_loads_and_acts_deterministically(name, backend, studies):
    agent = load_agent(run_path(studies(backend)[0] / "models", name, 0), expected_learner=name)
    episode = play(agent, 5)
    assert set(np.unique(episode.actions)) <= {0, 1}
    assert np.array_equal(episode.actions, play(agent, 5).actions)


@pytest.mark.parametrize("name, backend", CASES, ids=IDS)
def test_a_registered_learner_is_benchmarked_and_reported(name, backend, studies):
    root = studies(backend)[0]
    table = latest_results(ResultsStore(root / "benchmark"), BENCHMARK)
    pairs = zip(table["agent"].to_pylist(), table["seed"].to_pylist(), strict=True)
    assert sorted(seed for agent, seed in pairs if agent == name) == BENCHMARK_SEEDS
    summary = json.loads((root / "summary.json").read_text())
    assert name in [row["agent"] for row in summary["agents"]]
    assert f"| {name} |" in (root / "report.md").read_text()
    claims = {c["claim"]: (c["a"], c["b"]) for c in summary["comparisons"]}
    spec = registry.get(name)
    if not spec.paper:  # beyond the paper: tested against what it extends and against PPOBC
        assert spec.extends in registry.paper_learners()
        assert claims[f"{name} > {spec.extends}"] == (name, spec.extends)
        assert claims[f"{name} > ppobc"] == (name, "ppobc")


@pytest.mark.parametrize("name, backend", CASES, ids=IDS)
def test_a_registered_learner_s_benchmark_return_is_a_replay_of_its_agent_on_the_same_seed(name, backend, studies):
    root = studies(backend)[0]
    agent = load_agent(run_path(root / "models", name, 0), expected_learner=name)
    table = latest_results(ResultsStore(root / "benchmark"), BENCHMARK)
    rows = [row for row in table.to_pylist() if (row["agent"], row["run"]) == (name, 0)]
    assert sorted(row["seed"] for row in rows) == BENCHMARK_SEEDS
    for row in rows:
        # Played here step by step on the environment, not through the benchmark's code.
        env = SortingPlantEnv(params=CONTRACT.plant)
        obs, _ = env.reset(seed=row["seed"])
        actions, rewards = [], []
        for _ in range(CONTRACT.horizon):
            action, _ = agent.predict(obs, deterministic=True)
            actions.append(int(action))
            obs, reward, *_ = env.step(actions[-1])
            rewards.append(reward)
        assert row["actions"] == actions, row["seed"]
        assert row["return"] == pytest.approx(sum(rewards)), row["seed"]


LOCKSTEP_SEEDS = list(range(500, 540))


@pytest.mark.parametrize("name, backend", CASES, ids=IDS)
def test_a_registered_learner_plays_in_lockstep_the_actions_and_rewards_it_plays_one_seed_at_a_time(
    name, backend, studies
):
    agent = load_agent(run_path(studies(backend)[0] / "models", name, 0), expected_learner=name)
    lockstep = list(play_seeds(agent, LOCKSTEP_SEEDS, CONTRACT.horizon, CONTRACT.plant, chunk_size=16))
    assert [episode.scenario_seed for episode in lockstep] == LOCKSTEP_SEEDS
    for episode in lockstep:
        alone = play(agent, episode.scenario_seed, CONTRACT.horizon, CONTRACT.plant)
        assert episode.actions.tolist() == alone.actions.tolist(), episode.scenario_seed
        assert episode.rewards.tolist() == alone.rewards.tolist(), episode.scenario_seed
        assert episode.episode_return == alone.episode_return, episode.scenario_seed


GUIDE = Path(__file__).resolve().parent.parent / "docs" / "guides" / "adding-a-learner.md"


def _guide_learner() -> tuple[type, registry.LearnerSpec]:
    """The adding-a-learner guide's learner as its page writes it: the settings module (its
    registration held back, so that each test registers it for its own length) and the train
    function of its code module, which the spec names by the module the page saves it as."""
    from test_readme_snippets import blocks_of

    blocks = [b.code for b in blocks_of(GUIDE) if b.language == "python"]

    def block(says: str) -> str:
        (code,) = [code for code in blocks if says in code]
        return code

    # The page's other Python (how a backend is declared) is run by test_readme_snippets.
    settings_code, train_code = block("class FixedModeSettings"), block("def train_fixed_mode")
    import_line = block("import fixed_mode_settings")
    assert import_line.strip() == "from workloads.learners.torch_only import fixed_mode_settings  # noqa: F401"
    declared, settings_module, train_module = [], {"__name__": "guide"}, {"__name__": "guide"}
    with mock.patch.object(registry, "register", declared.append):
        exec(compile(settings_code, str(GUIDE), "exec"), settings_module)
    exec(compile(train_code, str(GUIDE), "exec"), train_module)
    (spec,) = declared
    assert spec.train.target == "workloads.learners.torch_only.fixed_mode:train_fixed_mode"
    return settings_module["FixedModeSettings"], replace(spec, train=train_module["train_fixed_mode"])


FixedModeSettings, FIXED_MODE = _guide_learner()


def test_a_learner_registered_in_a_test_trains_loads_and_is_benchmarked_and_reported(tmp_path, tiny_bc_run):
    (tmp_path / "fixed.yaml").write_text("train:\n  fixed_mode:\n    mode: 0\n")
    with registry.registered(FIXED_MODE):
        config = load_config(["configs/quick.yaml", "tests/tiny.yaml", str(tmp_path / "fixed.yaml")])
        assert config.train.fixed_mode == FixedModeSettings(mode=0)
        assert config.to_dict()["train"]["fixed_mode"] == {"mode": 0}
        assert parse_algos("fixed_mode") == ["fixed_mode"]
        report, bench = _study(tmp_path, config, ["fixed_mode"], tiny_bc_run)
        assert not report.failed and not bench.failed, (report.failed, bench.failed)
        agent = load_agent(run_path(tmp_path / "models", "fixed_mode", 0), expected_learner="fixed_mode")
        assert set(play(agent, 3).actions.tolist()) == {0}
        table = latest_results(ResultsStore(tmp_path / "benchmark"), BENCHMARK)
        assert table["agent"].to_pylist().count("fixed_mode") == len(BENCHMARK_SEEDS)
        assert "| fixed_mode |" in (tmp_path / "report.md").read_text()
    assert "fixed_mode" not in registry.names() and "fixed_mode" not in registry.settings_sections()


def test_a_registered_learner_s_settings_are_checked_with_their_field_named(tmp_path):
    (tmp_path / "bad.yaml").write_text("train:\n  fixed_mode:\n    mode: 3\n")
    with registry.registered(FIXED_MODE), pytest.raises(Exception, match=r"train\.fixed_mode\.mode: must be in 0\.\.1"):
        load_config(["configs/quick.yaml", str(tmp_path / "bad.yaml")])
    with pytest.raises(SettingError, match="registered already"):
        registry.register(registry.get("bc"))
    for extends in ("bcpi", "nope"):  # what a learner extends is one of the paper's, registered
        message = f"^extends of fixed_mode must be a registered paper learner .*{extends}"
        with pytest.raises(SettingError, match=message):
            registry.register(replace(FIXED_MODE, extends=extends))
    assert "fixed_mode" not in registry.names()
