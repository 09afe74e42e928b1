"""The compiled backend as a training job: the setting that chooses it, the run directory it
writes, reproducibility, resumption after an interruption, and PPOBC's start from BC."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from envs.settings import SettingError
from orchestrator.config import load_config
from orchestrator.train_runs import _job_config
from workloads.artifacts import CHECKPOINT_DIR, published_directory
from workloads.learners import registry
from workloads.learners.shared.keep_best import evaluate
from workloads.learners.shared.loading import load_agent
from workloads.learners.shared.training_job import TrainingJob

TINY = load_config(["configs/quick.yaml", "tests/tiny.yaml"])
BUDGET = 800
EVAL_FREQ = 200


def jax_settings(**fields):
    """Tiny PPO budgets on the jax backend: rollouts of 200 steps, a checkpoint at 400."""
    return replace(
        TINY.train, backend="jax", timesteps=BUDGET, eval_freq=EVAL_FREQ, checkpoint_every=BUDGET // 2, **fields
    )


def job(run_dir: Path, progress=None, settings=None, bc_policy=None, demonstrations=None) -> TrainingJob:
    return TrainingJob(
        run_dir=Path(run_dir),
        settings=settings or jax_settings(),
        train_seeds=TINY.train_seeds,
        eval_seeds=list(TINY.eval_seeds)[:3],
        plant=TINY.plant,
        bc_policy=bc_policy,
        demonstrations=demonstrations,
        progress=progress,
    )


def train(name: str, run_dir: Path, **fields) -> dict:
    return registry.get(name).trainer("jax")(job(run_dir, **fields))


def curve(run_dir: Path) -> list[dict]:
    import pyarrow.parquet as pq

    return [
        {k: v for k, v in row.items() if k != "wall_s"}
        for row in pq.read_table(run_dir / "learning_curve.parquet").to_pylist()
    ]


NETWORKS = {"ppo": "actor_critic", "dqn": "q_network"}


def test_the_paper_rl_learners_have_a_jax_backend_and_the_others_train_on_their_only_one():
    for name in ("dqn", "dqnrb", "ppo", "ppobc"):
        assert "jax" in registry.get(name).backends
        assert registry.get(name).backend_for("jax") == "jax"
    assert registry.get("bc").backend_for("jax") == registry.REFERENCE_BACKEND


def test_an_unknown_backend_is_refused_naming_the_choices():
    with pytest.raises(SettingError, match="backend.*sb3, jax"):
        replace(TINY.train, backend="tpu")


def test_the_backend_decides_a_run_only_of_a_learner_that_has_it():
    on_jax = replace(TINY, train=replace(TINY.train, backend="jax"))
    on_sb3 = replace(TINY, train=replace(TINY.train, backend="sb3"))
    assert _job_config(on_jax, None, "ppo") != _job_config(on_sb3, None, "ppo")
    assert _job_config(on_jax, None, "bc") == _job_config(on_sb3, None, "bc")
    # A run trained before backends existed recorded none: the reference backend still matches it.
    assert "backend" not in _job_config(on_sb3, None, "ppo")["train"]


@pytest.mark.parametrize("name", ["ppo", "dqn"])
def test_a_jax_run_trains_its_budget_and_its_artifact_plays_its_kept_return(name, tmp_path):
    progress = []
    metrics = train(name, tmp_path, progress=progress.append)

    assert metrics["backend"] == "jax" and metrics["env_steps"] == metrics["timesteps"] == BUDGET
    assert [row["timesteps"] for row in curve(tmp_path)] == list(range(EVAL_FREQ, BUDGET + 1, EVAL_FREQ))
    assert metrics["compile_s"] > 0
    meta = json.loads((tmp_path / "agent.json").read_text())
    assert (meta["backend"], meta["artifact"], meta["network"]) == ("jax", "jax_params.npz", NETWORKS[name])
    agent = load_agent(tmp_path, name)
    replayed = evaluate(agent, metrics["final_eval_seeds"], TINY.plant)
    assert float(np.mean(replayed)) == pytest.approx(metrics["kept_eval_return"], abs=1e-9)
    assert progress[-1]["done"] is True
    assert published_directory(tmp_path / CHECKPOINT_DIR) is None
    assert not (tmp_path / "best_params.npz").exists()


@pytest.mark.parametrize("name", ["ppo", "dqn"])
def test_the_same_seed_and_settings_give_the_same_artifact_bit_for_bit(name, tmp_path):
    train(name, tmp_path / "a")
    train(name, tmp_path / "b")
    other_seed = train(name, tmp_path / "c", settings=jax_settings(seed=7))

    assert (tmp_path / "a/jax_params.npz").read_bytes() == (tmp_path / "b/jax_params.npz").read_bytes()
    assert (tmp_path / "a/jax_params.npz").read_bytes() != (tmp_path / "c/jax_params.npz").read_bytes()
    assert curve(tmp_path / "a") == curve(tmp_path / "b")
    assert other_seed["run"] == 0


class Interrupted(Exception):
    pass


@pytest.mark.parametrize("name", ["ppo", "dqn"])
def test_an_interrupted_jax_run_resumes_from_its_checkpoint_to_the_uninterrupted_result(name, tmp_path):
    def stop_after_the_checkpoint(update: dict) -> None:
        if update.get("timesteps", 0) > BUDGET // 2 and published_directory(tmp_path / "cut" / CHECKPOINT_DIR):
            raise Interrupted

    with pytest.raises(Interrupted):
        train(name, tmp_path / "cut", progress=stop_after_the_checkpoint)
    assert not (tmp_path / "cut/metrics.json").exists()
    progress = []
    resumed = train(name, tmp_path / "cut", progress=progress.append)
    reference = train(name, tmp_path / "whole")

    assert (resumed["resumed_from_step"], resumed["resumes"]) == (BUDGET // 2, 1)
    assert progress[0]["timesteps"] == BUDGET // 2
    assert resumed["env_steps"] == BUDGET
    assert (tmp_path / "cut/jax_params.npz").read_bytes() == (tmp_path / "whole/jax_params.npz").read_bytes()
    assert curve(tmp_path / "cut") == curve(tmp_path / "whole")
    timing = {"wall_s", "env_steps_per_s", "compile_s", "resumed_from_step", "resumes"}
    assert {k: v for k, v in resumed.items() if k not in timing} == {
        k: v for k, v in reference.items() if k not in timing
    }


def test_jax_ppobc_starts_from_bc_so_its_first_policy_acts_as_bc(tmp_path, tiny_bc_run):
    from workloads.learners.compiled import ppo as jax_ppo
    from workloads.learners.shared.loading import load_bc_state

    bc_run = tiny_bc_run / "models" / "bc"
    settings = jax_settings().ppo
    start = jax_ppo.params_from_state_dict(load_bc_state(bc_run), settings.pi_arch, settings.vf_arch)
    seeds = list(TINY.eval_seeds)[:3]
    assert list(evaluate(jax_ppo.JaxPolicyAgent(start), seeds, TINY.plant)) == list(
        evaluate(load_agent(bc_run, "bc"), seeds, TINY.plant)
    )

    metrics = train("ppobc", tmp_path, bc_policy=bc_run)
    assert metrics["bc_run"] == str(bc_run) and metrics["warm_start_parameters"] > 0
    load_agent(tmp_path, "ppobc").predict(np.zeros(33, dtype=np.float32))


def test_jax_ppobc_with_a_value_network_wider_than_bcs_trains_from_bcs_policy(tmp_path, tiny_bc_run):
    """A tuning trial's vf_arch need not be BC's: the policy comes from BC, the value network
    is PPO's own (question 7's PPOBC trials with vf_arch [256, 256] refused to start before)."""
    bc_run = tiny_bc_run / "models" / "bc"
    settings = jax_settings()
    wide = replace(settings, ppo=replace(settings.ppo, vf_arch=(64, 64)))
    metrics = train("ppobc", tmp_path, settings=wide, bc_policy=bc_run)
    same = train("ppobc", tmp_path / "same", bc_policy=bc_run)
    assert 0 < metrics["warm_start_parameters"] < same["warm_start_parameters"]
    load_agent(tmp_path, "ppobc").predict(np.zeros(33, dtype=np.float32))


def test_jax_dqnrb_preloads_the_demonstrations_into_its_buffer(tmp_path, tiny_bc_run):
    from orchestrator.train_runs import load_demonstrations

    transitions = load_demonstrations(TINY, str(tiny_bc_run / "demos"))[0]
    metrics = train("dqnrb", tmp_path, demonstrations=transitions)
    assert metrics["preloaded_transitions"] == len(transitions) > 0
    load_agent(tmp_path, "dqnrb").predict(np.zeros(33, dtype=np.float32))
    with pytest.raises(Exception, match="learns from demonstrations"):
        train("dqnrb", tmp_path / "without")


def test_a_jax_artifact_naming_a_backend_its_learner_lacks_is_refused(tmp_path):
    from workloads.artifacts import AgentLoadError

    train("ppo", tmp_path)
    meta = json.loads((tmp_path / "agent.json").read_text())
    (tmp_path / "agent.json").write_text(json.dumps({**meta, "learner": "bc"}))
    with pytest.raises(AgentLoadError, match="backend 'jax'"):
        load_agent(tmp_path)


def test_runs_vmapped_in_one_program_end_as_each_run_alone_to_float_rounding():
    import jax

    from workloads.learners.compiled import ppo as jax_ppo
    from workloads.learners.compiled.arrays import state_arrays

    model = jax_ppo.make_train(TINY.train.ppo, TINY.train_seeds, TINY.eval_seeds, 400, TINY.plant)
    together, _ = model.train_chunks(model.init_states([0, 3]), model.units)
    for k, seed in enumerate([0, 3]):
        alone, _ = model.train_chunk(model.init_state(seed), model.units)
        batched = jax.tree_util.tree_map(lambda leaf, k=k: leaf[k], together)
        for name, value in state_arrays(alone).items():
            np.testing.assert_allclose(state_arrays(batched)[name], value, rtol=0, atol=1e-5, err_msg=name)


def test_train_with_backend_jax_then_benchmark_reads_the_run_like_any_other(tmp_path, tiny_bc_run):
    from orchestrator.benchmark_runs import BENCHMARK, latest_results, run_benchmark
    from orchestrator.cli import main
    from orchestrator.store import ResultsStore

    models = tmp_path / "models"
    argv = ["train", "--config", "configs/quick.yaml", "--config", "tests/tiny.yaml", "--algo", "ppo"]
    assert (
        main([*argv, "--backend", "jax", "--store", str(tiny_bc_run / "demos"), "--out", str(models), "--no-ray"]) == 0
    )
    metrics = json.loads((models / "ppo/run-0/metrics.json").read_text())
    assert metrics["backend"] == "jax"
    assert "backend: jax" in (models / "ppo/run-0/config.yaml").read_text()

    run_benchmark(TINY, models, tmp_path / "bench", [1, 2], use_ray=False, progress=False)
    table = latest_results(ResultsStore(tmp_path / "bench"), BENCHMARK)
    rows = [row for row in table.to_pylist() if row["agent"] == "ppo"]
    agent = load_agent(models / "ppo/run-0", "ppo")
    assert [row["return"] for row in rows] == list(evaluate(agent, [row["seed"] for row in rows], TINY.plant))


@pytest.mark.parametrize("name, module", [("ppo", "compiled.ppo"), ("dqn", "compiled.dqn")])
def test_a_jax_run_draws_its_episodes_from_the_train_seeds_and_evaluates_on_the_eval_seeds(
    name, module, tmp_path, monkeypatch
):
    import importlib

    compiled = importlib.import_module(f"workloads.learners.{module}")
    made = []
    real = compiled.make_train

    def recording(*args, **kwargs):
        made.append(real(*args, **kwargs))
        return made[-1]

    monkeypatch.setattr(compiled, "make_train", recording)
    train(name, tmp_path, settings=jax_settings(seed=3))
    (model,) = made
    assert sorted(np.asarray(model.train_params.seeds).tolist()) == sorted(TINY.train_seeds)
    assert np.asarray(model.eval_params.seeds).tolist() == list(TINY.eval_seeds)[:3]


def _truncate(path: Path) -> None:
    path.write_bytes(path.read_bytes()[:100])


def _object_array(path: Path) -> None:
    with open(path, "wb") as file:
        np.savez(file, params=np.array([object()], dtype=object))


@pytest.mark.parametrize("damage", [_truncate, _object_array], ids=["truncated", "object-array"])
def test_a_damaged_jax_checkpoint_is_set_aside_with_a_warning_and_the_run_trains_from_the_start(damage, tmp_path):
    from workloads.run_layout import JAX_STATE_FILE

    def stop_after_the_checkpoint(update: dict) -> None:
        if update.get("timesteps", 0) > BUDGET // 2 and published_directory(tmp_path / CHECKPOINT_DIR):
            raise Interrupted

    with pytest.raises(Interrupted):
        train("ppo", tmp_path, progress=stop_after_the_checkpoint)
    damage(published_directory(tmp_path / CHECKPOINT_DIR) / JAX_STATE_FILE)
    with pytest.warns(UserWarning, match=f"damaged .* reading {JAX_STATE_FILE}.*from the start"):
        metrics = train("ppo", tmp_path)
    assert metrics["resumed_from_step"] is None and metrics["env_steps"] == BUDGET
    assert published_directory(tmp_path / CHECKPOINT_DIR) is None


@pytest.mark.parametrize("name, module", [("ppo", "compiled.ppo"), ("dqn", "compiled.dqn")])
def test_a_compiled_learner_counts_its_budget_in_units_and_its_networks_read_back_as_agent_json_says(
    name, module, tmp_path
):
    import importlib

    from workloads.learners.compiled.arrays import CompiledLearner, state_arrays

    compiled = importlib.import_module(f"workloads.learners.{module}")
    model = compiled.make_train(getattr(TINY.train, name), TINY.train_seeds, list(TINY.eval_seeds)[:3], 500)
    state = model.init_state(0)
    assert isinstance(model, CompiledLearner) and model.units_done(state) == 0
    assert (model.units - 1) * model.steps_per_unit < 500 <= model.units * model.steps_per_unit
    model.save_state(tmp_path / "params.npz", state.params)
    agent = model.agent_class.from_file(tmp_path / "params.npz", model.network_metadata())
    assert model.network_metadata()["network"] == NETWORKS[name]
    for array_name, value in state_arrays(state.params).items():
        np.testing.assert_array_equal(state_arrays(agent.params)[array_name], value, err_msg=array_name)


def test_a_jax_run_writes_its_eval_returns_and_mean_losses_to_tensorboard(tmp_path):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    train("ppo", tmp_path)
    events = EventAccumulator(str(tmp_path / "tb" / "ppo"))
    events.Reload()

    assert [event.step for event in events.Scalars("eval/mean_return")] == list(range(EVAL_FREQ, BUDGET + 1, EVAL_FREQ))
    losses = {"train/loss", "train/policy_loss", "train/value_loss", "train/entropy_loss"}
    assert losses <= set(events.Tags()["scalars"])
