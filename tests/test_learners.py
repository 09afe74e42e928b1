"""The learners: mechanisms, artifacts, and training as Ray tasks."""

import base64
import json
import pickle
import shutil
import zipfile
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml

import envs
from envs.params import PlantParams
from orchestrator.config import load_config
from orchestrator.demo_sweep import generate
from orchestrator.errors import UserError
from orchestrator.store import DemoStore
from orchestrator.train_runs import _job_config, load_demonstrations, parse_algos, train
from workloads.artifacts import AgentLoadError, write_agent_metadata
from workloads.evaluation.episodes import play
from workloads.learners import registry
from workloads.learners.sb3.dqn_ppo import PPOSettings, copy_bc_into_ppo, preload_replay_buffer
from workloads.learners.shared.loading import load_agent, load_bc_state
from workloads.learners.shared.train_settings import NOT_DECIDING_A_RUN
from workloads.learners.shared.training_job import MissingDemonstrationsError, TrainingJob
from workloads.learners.torch_only.bc import ActorLoss, BCSettings, bc_policy_for, demonstration_loader, train_bc
from workloads.learners.torch_only.bcpi import BCPISettings
from workloads.run_layout import run_path

CONFIGS = ["configs/quick.yaml", "tests/tiny.yaml"]
TINY = load_config(CONFIGS)


@pytest.fixture(scope="module")
def demo_store(tmp_path_factory):
    location = str(tmp_path_factory.mktemp("learners") / "demos")
    generate(TINY, DemoStore(location, create=True), use_ray=False, progress=False)
    return location


@pytest.fixture(scope="module")
def demonstrations(demo_store):
    return load_demonstrations(TINY, demo_store)[0]


def job(tmp_path, name, demonstrations=None, **changes):
    fields = {
        "run_dir": tmp_path / name,
        "settings": TINY.train,
        "train_seeds": TINY.train_seeds,
        "eval_seeds": TINY.eval_seeds,
        "demonstrations": demonstrations,
    }
    return TrainingJob(**(fields | changes))


@pytest.fixture(scope="module")
def trained_bc(tmp_path_factory, demonstrations):
    root = tmp_path_factory.mktemp("bc")
    metrics = train_bc(job(root, "bc", demonstrations))
    return root / "bc", metrics


def test_bc_reads_the_batches_imitations_loader_gives_with_the_same_draws_from_torch(demonstrations):
    from imitation.algorithms.base import make_data_loader

    def epochs(loader):
        torch.manual_seed(7)
        batches = [(np.asarray(b["obs"]), b["acts"]) for _ in range(3) for b in loader]
        return batches, torch.get_rng_state()

    (theirs, their_state), (ours, our_state) = (
        epochs(make_data_loader(demonstrations.to_imitation(), 16)),
        epochs(demonstration_loader(demonstrations, 16)),
    )
    assert len(ours) == len(theirs) == 3 * (len(demonstrations) // 16)
    for (their_obs, their_acts), (our_obs, our_acts) in zip(theirs, ours, strict=True):
        assert our_obs.dtype == their_obs.dtype and np.array_equal(our_obs, their_obs)
        assert our_acts.dtype == their_acts.dtype and torch.equal(our_acts, their_acts)
    assert torch.equal(our_state, their_state)


@pytest.mark.parametrize("l2_weight", [0.0, 0.01])
def test_bc_loss_without_the_value_network_gives_imitations_loss_and_gradients(demonstrations, l2_weight):
    from imitation.algorithms.bc import BehaviorCloningLossCalculator

    obs, acts = torch.as_tensor(demonstrations.obs[:64]), torch.as_tensor(demonstrations.action[:64].astype(np.int64))

    def loss_and_gradients(calculator):
        policy = bc_policy_for(envs.SortingPlantEnv(), seed=3)
        metrics = calculator(policy, obs, acts)
        metrics.loss.backward()
        grads = [torch.zeros_like(p) if p.grad is None else p.grad for p in policy.parameters()]
        return metrics, grads

    theirs, their_grads = loss_and_gradients(BehaviorCloningLossCalculator(1e-3, l2_weight))
    ours, our_grads = loss_and_gradients(ActorLoss(1e-3, l2_weight))
    for field in ("neglogp", "entropy", "ent_loss", "prob_true_act", "l2_norm", "l2_loss", "loss"):
        assert torch.equal(getattr(ours, field), getattr(theirs, field)), field
    assert all(torch.equal(a, b) for a, b in zip(our_grads, their_grads, strict=True))


@pytest.mark.slow
def test_bc_learns_the_demonstrations_well_above_chance(tmp_path, demonstrations):
    settings = replace(TINY.train, bc=BCSettings(epochs=200, learning_rate=5e-3))
    metrics = train_bc(job(tmp_path, "bc", demonstrations, settings=settings))
    majority = max(np.mean(demonstrations.action), 1 - np.mean(demonstrations.action))
    print(f"BC training accuracy {metrics['training_accuracy']:.3f}, majority action share {majority:.3f}")
    assert metrics["training_accuracy"] > majority + 0.05


def test_ppobc_starts_with_the_bc_policy(trained_bc):
    from stable_baselines3 import PPO

    import envs

    env = envs.SortingPlantEnv()
    bc_policy = bc_policy_for(env, seed=0)
    state = load_bc_state(trained_bc[0])
    bc_policy.load_state_dict(state)
    ppo = PPO("MlpPolicy", env, device="cpu", **PPOSettings().sb3_kwargs())
    copied = copy_bc_into_ppo(state, ppo.policy)
    assert copied == sorted(state)
    obs = torch.as_tensor(envs.simulate(3, np.zeros((1, 60), int), observations=True).observations[0])
    with torch.no_grad():
        bc_probs = bc_policy.get_distribution(obs).distribution.probs
        ppo_probs = ppo.policy.get_distribution(obs).distribution.probs
    torch.testing.assert_close(ppo_probs, bc_probs, rtol=0, atol=0)


def test_a_ppo_value_network_of_another_width_keeps_its_own_start(trained_bc):
    """BC's policy network is copied, its value network (which BC does not train) only where
    PPO's has its shape: a tuned PPOBC may choose vf_arch."""
    from stable_baselines3 import PPO

    import envs

    state = load_bc_state(trained_bc[0])
    ppo = PPO("MlpPolicy", envs.SortingPlantEnv(), device="cpu", **PPOSettings(vf_arch=(64, 64)).sb3_kwargs())
    own = {key: tensor.clone() for key, tensor in ppo.policy.state_dict().items()}
    copied = copy_bc_into_ppo(state, ppo.policy)
    assert copied == sorted(key for key in state if not key.startswith(("mlp_extractor.value_net.", "value_net.")))
    after = ppo.policy.state_dict()
    assert all(torch.equal(after[key], state[key]) for key in copied)
    assert torch.equal(after["value_net.weight"], own["value_net.weight"])
    assert torch.equal(after["mlp_extractor.value_net.0.weight"], own["mlp_extractor.value_net.0.weight"])


def test_a_bc_parameter_without_a_ppo_counterpart_is_an_error(trained_bc):
    from stable_baselines3 import PPO

    import envs

    ppo = PPO("MlpPolicy", envs.SortingPlantEnv(), device="cpu", **PPOSettings(pi_arch=(64, 64)).sb3_kwargs())
    with pytest.raises(ValueError, match="mlp_extractor.policy_net.0.weight' has shape"):
        copy_bc_into_ppo(load_bc_state(trained_bc[0]), ppo.policy)
    with pytest.raises(ValueError, match="has no counterpart"):
        copy_bc_into_ppo({"extra.weight": torch.zeros(1)}, ppo.policy)


def test_dqnrb_buffer_holds_the_demonstrations_with_truncation_flags(demonstrations):
    from stable_baselines3 import DQN

    import envs

    model = DQN("MlpPolicy", envs.SortingPlantEnv(), device="cpu", buffer_size=5000, learning_starts=10)
    added = preload_replay_buffer(model, demonstrations)
    buffer = model.replay_buffer
    n = len(demonstrations)
    assert added == n == buffer.pos
    np.testing.assert_array_equal(buffer.observations[:n, 0], demonstrations.obs)
    np.testing.assert_array_equal(buffer.next_observations[:n, 0], demonstrations.next_obs)
    np.testing.assert_array_equal(buffer.actions[:n, 0, 0], demonstrations.action)
    np.testing.assert_array_equal(buffer.timeouts[:n, 0], demonstrations.truncated)
    np.testing.assert_array_equal(buffer.dones[:n, 0], demonstrations.truncated)
    assert buffer.timeouts[:n, 0].sum() == len(set(demonstrations.seed.tolist()))
    # SB3 bootstraps through a time-limit truncation: done * (1 - timeout) is 0 for every demo step.
    assert (buffer.dones[:n, 0] * (1 - buffer.timeouts[:n, 0])).sum() == 0


@pytest.mark.slow
@pytest.mark.parametrize("name", ["dqn", "dqnrb", "ppo", "ppobc"])
def test_each_learner_trains_and_its_artifact_loads_and_predicts(name, tmp_path, demonstrations, trained_bc):
    extra = {"bc_policy": trained_bc[0]} if name == "ppobc" else {}
    metrics = registry.get(name).train(job(tmp_path, name, demonstrations, **extra))
    run_dir = tmp_path / name
    for artifact in ("model.zip", "agent.json", "metrics.json", "learning_curve.csv", "learning_curve.parquet"):
        assert (run_dir / artifact).is_file(), artifact
    assert (run_dir / "tb").is_dir()
    assert metrics["kept"] in ("final", "best") and metrics["timesteps"] == 600
    assert json.loads((run_dir / "metrics.json").read_text())["learner"] == name
    if name == "dqnrb":
        assert metrics["preloaded_transitions"] == len(demonstrations)
    agent = load_agent(run_dir, expected_learner=name)
    episode = play(agent, 5)
    assert set(np.unique(episode.actions)) <= {0, 1}
    assert episode.episode_return == play(agent, 5).episode_return  # deterministic


def test_bc_artifact_loads_as_an_agent(trained_bc):
    run_dir, metrics = trained_bc
    agent = load_agent(run_dir)
    assert agent.name == "bc" and (run_dir / "bc_policy.pt").is_file()
    assert metrics["demonstration_transitions"] > 0 and 0 <= metrics["training_accuracy"] <= 1
    assert play(agent, 2).episode_return == play(agent, 2).episode_return


def test_loading_checks_the_learner_and_the_spaces(trained_bc, tmp_path):
    run_dir = trained_bc[0]
    with pytest.raises(AgentLoadError, match="of learner 'bc', expected 'ppo'"):
        load_agent(run_dir, expected_learner="ppo")
    meta = json.loads((run_dir / "agent.json").read_text())
    meta["observation_space"]["shape"] = [34]
    (tmp_path / "agent.json").write_text(json.dumps(meta))
    with pytest.raises(AgentLoadError, match="observation_space differs"):
        load_agent(tmp_path)
    with pytest.raises(AgentLoadError, match="not a trained learner"):
        load_agent(tmp_path / "nothing")


class LeavesAMarker:
    """Unpickling this creates a file: what a hostile artifact could do instead."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self):
        return (Path.touch, (self.marker,))


def hostile_sb3_run(run_dir: Path, marker: Path, **metadata) -> Path:
    """A DQN run directory whose model.zip runs code when unpickled, and whose agent.json is
    valid except for `metadata`."""
    run_dir.mkdir()
    write_agent_metadata(run_dir, "dqn", envs.SortingPlantEnv(), "model.zip", PlantParams(), {"algorithm": "DQN"})
    meta = json.loads((run_dir / "agent.json").read_text())
    (run_dir / "agent.json").write_text(json.dumps(meta | metadata))
    serialized = base64.b64encode(pickle.dumps(LeavesAMarker(marker))).decode()
    data = {"policy_class": {":type:": "<class 'type'>", ":serialized:": serialized}}
    with zipfile.ZipFile(run_dir / "model.zip", "w") as archive:
        archive.writestr("data", json.dumps(data))
    return run_dir


def test_a_hostile_model_archive_runs_its_code_when_sb3_unpickles_it(tmp_path):
    # The control for the refusals below: this archive does leave its marker once SB3 is let
    # unpickle its data (no custom_objects), as load_agent never lets it.
    from stable_baselines3.common.save_util import load_from_zip_file

    marker = tmp_path / "unpickled"
    load_from_zip_file(hostile_sb3_run(tmp_path / "dqn", marker) / "model.zip", device="cpu")
    assert marker.exists()


def test_a_hostile_model_archive_is_loaded_with_its_serialised_values_supplied_so_it_runs_nothing(tmp_path):
    marker = tmp_path / "unpickled"
    with pytest.raises(AgentLoadError):  # the archive holds no weights: it is refused, its code not run
        load_agent(hostile_sb3_run(tmp_path / "dqn", marker), expected_learner="dqn")
    assert not marker.exists()


@pytest.mark.parametrize(
    "metadata, message",
    [
        ({"package_version": "9.0.0"}, "written by evodemo 9.0.0"),
        ({"action_space": {"n": 3}}, "action_space differs"),
        ({"observation_space": {"shape": [34], "low": [0.0], "high": [1.0]}}, "observation_space differs"),
        ({"env_id": "CartPole-v1"}, "trained on 'CartPole-v1'"),
        ({"learner": "ppo"}, "of learner 'ppo', expected 'dqn'"),
    ],
    ids=["package version", "action space", "observation space", "environment", "learner"],
)
def test_an_artifact_that_does_not_fit_is_refused_before_anything_is_unpickled(metadata, message, tmp_path):
    marker = tmp_path / "unpickled"
    run_dir = hostile_sb3_run(tmp_path / "dqn", marker, **metadata)
    with pytest.raises(AgentLoadError, match=message):
        load_agent(run_dir, expected_learner="dqn")
    assert not marker.exists()


def test_a_bc_policy_that_is_not_a_plain_state_dict_is_refused_without_running_it(trained_bc, tmp_path):
    run_dir = tmp_path / "bc"
    shutil.copytree(trained_bc[0], run_dir)
    marker = tmp_path / "unpickled"
    torch.save({"policy": LeavesAMarker(marker)}, run_dir / "bc_policy.pt")
    with pytest.raises(AgentLoadError, match="not a policy state dict written by evodemo"):
        load_agent(run_dir, expected_learner="bc")
    assert not marker.exists()  # loaded with weights_only: nothing is run


def test_learners_that_need_demonstrations_refuse_to_start_without(tmp_path):
    with pytest.raises(MissingDemonstrationsError, match="generate them first"):
        train_bc(job(tmp_path, "bc", None))


def test_training_with_a_missing_or_mismatched_store_explains_what_to_do(tmp_path, demo_store):
    with pytest.raises(UserError, match="generate demonstrations first"):
        train(TINY, ["bc"], tmp_path / "out", str(tmp_path / "none"), use_ray=False, progress=False)
    other = load_config([*CONFIGS, "configs/quick.yaml"])
    other = replace(other, ga=replace(other.ga, generations=3))
    with pytest.raises(UserError, match="no accepted demonstrations for this config"):
        train(other, ["bc"], tmp_path / "out", demo_store, use_ray=False, progress=False)


def test_algo_names_are_checked():
    assert parse_algos("all") == ["bc", "dqn", "dqnrb", "ppo", "ppobc"]
    assert parse_algos("ppo,bc") == ["bc", "ppo"]
    with pytest.raises(UserError, match="unknown learner 'sac'"):
        parse_algos("sac")


@pytest.mark.slow
def test_train_all_on_a_two_cpu_ray_runs_every_learner_and_skips_them_on_rerun(ray_local, tmp_path, demo_store):
    report = train(TINY, parse_algos("all"), tmp_path / "models", demo_store, progress=False)
    assert not report.failed, report.failed
    assert sorted(report.metrics) == [f"{n}/run-0" for n in ("bc", "dqn", "dqnrb", "ppo", "ppobc")]
    assert report.metrics["ppobc/run-0"]["bc_run"] == str(run_path(tmp_path / "models", "bc", 0).resolve())
    for key in report.metrics:
        load_agent(tmp_path / "models" / key, expected_learner=key.split("/")[0])
    again = train(TINY, parse_algos("all"), tmp_path / "models", demo_store, progress=False)
    assert sorted(again.skipped) == sorted(report.metrics) and not again.metrics


def test_every_settings_section_is_read_by_a_registered_learner():
    nested = {name for name, value in TINY.to_dict()["train"].items() if isinstance(value, dict)}
    assert {section for spec in registry.specs() for section in spec.sections_read()} == nested
    assert registry.get("ppobc").sections_read() == ("ppo", "bc")


PAPER_AND_BEYOND = {"bc", "dqn", "dqnrb", "ppo", "ppobc", "dqn_sym", "dqfd", "ppobc_kl", "bcpi"}
FROM_DEMONSTRATIONS = {"bc", "dqnrb", "dqn_sym", "dqfd"}
FROM_BC = {"ppobc", "ppobc_kl", "bcpi"}
RETRAINING_RULES = [
    # (what changes in the config, the learners trained again): the README's rules, written out.
    # bc's budget is its epochs, and it evaluates after every tenth of them.
    ("shared budget", {"train": {"timesteps": 700}}, PAPER_AND_BEYOND - {"bc"}),
    ("evaluation", {"train": {"eval_freq": 200}}, PAPER_AND_BEYOND - {"bc"}),
    ("final evaluation", {"train": {"final_eval_episodes": 3}}, PAPER_AND_BEYOND),
    ("training seed", {"train": {"seed": 1}}, PAPER_AND_BEYOND),
    ("train seeds", {"train_seeds": "20000-20099"}, PAPER_AND_BEYOND),
    ("eval seeds", {"eval_seeds": "30000-30002"}, PAPER_AND_BEYOND),
    ("plant", {"plant": {"bale_size": 250}}, PAPER_AND_BEYOND),
    ("demonstration seeds", {"demo_seeds": "10108-10112"}, FROM_DEMONSTRATIONS | FROM_BC),
    ("GA settings", {"ga": {"generations": 20}}, FROM_DEMONSTRATIONS | FROM_BC),
    ("demonstration margin", {"demos": {"min_margin": 0.2}}, FROM_DEMONSTRATIONS | FROM_BC),
    ("bc", {"train": {"bc": {"epochs": 5}}}, {"bc"} | FROM_BC),
    ("dqn", {"train": {"dqn": {"learning_starts": 100}}}, {"dqn", "dqnrb", "dqn_sym", "dqfd"}),
    ("ppo", {"train": {"ppo": {"n_epochs": 3}}}, {"ppo", "ppobc", "ppobc_kl"}),
    ("demo_dqn", {"train": {"demo_dqn": {"pretrain_steps": 10}}}, {"dqn_sym", "dqfd"}),
    ("ppo_kl", {"train": {"ppo_kl": {"kl_coef": 0.8}}}, {"ppobc_kl"}),
    ("bcpi", {"train": {"bcpi": {"epochs": 3}}}, {"bcpi"}),
    ("more runs", {"train": {"runs": 3}}, set()),
    ("checkpoint interval", {"train": {"checkpoint_every": 1000}}, set()),
    ("benchmark", {"benchmark": {"bootstrap_samples": 100}}, set()),
    ("store location", {"demos": {"store": "elsewhere"}}, set()),
]


@pytest.mark.parametrize("change, retrained", [r[1:] for r in RETRAINING_RULES], ids=[r[0] for r in RETRAINING_RULES])
def test_a_learner_is_trained_again_exactly_when_a_setting_that_decides_it_changes(change, retrained, tmp_path):
    assert set(registry.names()) == PAPER_AND_BEYOND, "a new learner needs its retraining rules written here"
    (tmp_path / "change.yaml").write_text(yaml.safe_dump(change))
    changed = load_config([*CONFIGS, tmp_path / "change.yaml"])
    assert changed != TINY
    differs = {name for name in registry.names() if _job_config(changed, None, name) != _job_config(TINY, None, name)}
    assert differs == retrained


def test_a_timesteps_override_retrains_every_learner_that_reads_timesteps():
    differs = {name for name in registry.names() if _job_config(TINY, 700, name) != _job_config(TINY, None, name)}
    assert differs == PAPER_AND_BEYOND - {"bc"}


def test_a_learner_ignores_only_shared_settings_that_decide_a_run_elsewhere():
    deciding = set(TINY.train.shared()) - set(NOT_DECIDING_A_RUN)
    assert {
        name: spec.ignores_shared
        for name, spec in ((n, registry.get(n)) for n in registry.names())
        if spec.ignores_shared
    } == {"bc": ("timesteps", "eval_freq")}
    assert all(set(registry.get(name).ignores_shared) <= deciding for name in registry.names())


@pytest.mark.slow
def test_a_learner_is_retrained_only_when_settings_it_reads_change(tmp_path, demo_store):
    first = train(TINY, ["bc", "ppo", "ppobc"], tmp_path / "models", demo_store, use_ray=False, progress=False)
    assert sorted(first.metrics) == ["bc/run-0", "ppo/run-0", "ppobc/run-0"]
    bc_changed = replace(TINY.train.bc, epochs=TINY.train.bc.epochs + 1)
    changed = replace(TINY, train=replace(TINY.train, bc=bc_changed, bcpi=BCPISettings(epochs=3)))
    again = train(changed, ["bc", "ppo", "ppobc"], tmp_path / "models", demo_store, use_ray=False, progress=False)
    # ppobc starts from BC: a new BC is a new start. ppo reads neither section.
    assert again.skipped == ["ppo/run-0"] and sorted(again.metrics) == ["bc/run-0", "ppobc/run-0"]
    assert again.metrics["ppobc/run-0"]["bc_run"] == str(run_path(tmp_path / "models", "bc", 0).resolve())


@pytest.mark.slow
def test_a_bc_run_recorded_with_the_env_step_budget_is_not_trained_again_for_a_new_one(tmp_path, demo_store):
    first = train(TINY, ["bc"], tmp_path / "models", demo_store, use_ray=False, progress=False)
    record = run_path(tmp_path / "models", "bc", 0) / "config.yaml"
    decided = yaml.safe_load(record.read_text())
    assert "timesteps" not in decided["train"] and "eval_freq" not in decided["train"]
    # What older code recorded: the shared budget and evaluation interval, which bc never read.
    decided["train"] |= {"timesteps": TINY.train.timesteps, "eval_freq": TINY.train.eval_freq}
    record.write_text(yaml.safe_dump(decided))
    longer = replace(TINY, train=replace(TINY.train, timesteps=2 * TINY.train.timesteps))
    again = train(longer, ["bc"], tmp_path / "models", demo_store, use_ray=False, progress=False)
    assert sorted(first.metrics) == again.skipped == ["bc/run-0"] and not again.metrics
    more_epochs = replace(longer.train, bc=replace(TINY.train.bc, epochs=TINY.train.bc.epochs + 1))
    changed = train(
        replace(longer, train=more_epochs), ["bc"], tmp_path / "models", demo_store, use_ray=False, progress=False
    )
    assert sorted(changed.metrics) == ["bc/run-0"]
