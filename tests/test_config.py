"""Configs: loading, merging, validation with the field's path, disjoint seed sets."""

import pytest
import yaml

from orchestrator.config import load_config
from orchestrator.errors import UserError
from orchestrator.seeds import format_seeds, parse_seeds


def write(tmp_path, name, data):
    path = tmp_path / name
    path.write_text(yaml.safe_dump(data))
    return path


def test_shipped_configs_load():
    paper = load_config("configs/paper.yaml")
    assert len(paper.demo_seeds) == 240 and paper.demo_seeds[0] == 10108
    assert paper.ga.population_size == 100 and paper.ga.generations == 25 and paper.demos.min_margin == 0.15
    quick = load_config("configs/quick.yaml")
    assert len(quick.demo_seeds) < 50


def test_later_files_override_earlier_ones_key_by_key(tmp_path):
    override = write(tmp_path, "o.yaml", {"ga": {"generations": 3}, "demos": {"min_margin": 0.5}})
    config = load_config(["configs/quick.yaml", override])
    assert config.ga.generations == 3 and config.ga.population_size == 100 and config.demos.min_margin == 0.5


@pytest.mark.parametrize(
    "data, message",
    [
        ({"ga": {"populaton_size": 5}}, "ga.populaton_size: unknown setting"),
        ({"ga": {"population_size": "many"}}, "ga.population_size: expected a whole number, got 'many'"),
        ({"ga": {"population_size": 1}}, "ga.population_size: must be at least 2"),
        ({"ga": {"crossover_rate": True}}, "ga.crossover_rate: expected a number"),
        ({"demos": {"min_margin": -0.1}}, "demos.min_margin: must be at least 0"),
        ({"horizon": 0}, "horizon: must be in 1..10000"),
        ({"plant": {"thresholds": [0.9]}}, "plant.thresholds: expected 4 values"),
        ({"demo_seeds": "10-5"}, "demo_seeds: range '10-5' ends before it starts"),
        ({"demo_seeds": "a-b"}, "demo_seeds: 'a-b' is not a seed"),
        ({"eval_seeds": "1-3"}, "eval_seeds and benchmark_seeds overlap in seeds 1-3"),
        ({"colour": "blue"}, "colour: unknown setting"),
    ],
)
def test_bad_configs_are_refused_naming_file_and_field(tmp_path, data, message):
    path = write(tmp_path, "bad.yaml", data)
    with pytest.raises(UserError) as error:
        load_config(["configs/quick.yaml", path])
    assert message in str(error.value)
    assert "bad.yaml" in str(error.value)


def test_missing_and_malformed_files_are_named(tmp_path):
    with pytest.raises(UserError, match="does not exist"):
        load_config(tmp_path / "nope.yaml")
    broken = tmp_path / "broken.yaml"
    broken.write_text("ga: [unclosed\n")
    with pytest.raises(UserError, match="broken.yaml: not valid YAML at line"):
        load_config(broken)


def test_seed_specs_parse_ranges_and_lists():
    assert parse_seeds("10108-10111") == (10108, 10109, 10110, 10111)
    assert parse_seeds("1,5,9-12") == (1, 5, 9, 10, 11, 12)
    assert parse_seeds([3, "7-8", 3]) == (3, 7, 8)
    assert format_seeds([1, 2, 3, 7, 9, 10]) == "1-3,7,9-10"


def test_config_round_trips_through_plain_data(tmp_path):
    config = load_config("configs/paper.yaml")
    again = load_config(write(tmp_path, "again.yaml", config.to_dict()))
    assert again == config
    assert again.demo_settings_id() == config.demo_settings_id()


def _with_learner_settings(tmp_path, learner_settings: dict):
    path = tmp_path / "learner-settings.yaml"
    path.write_text(yaml.safe_dump({"learner_settings": learner_settings}))
    return load_config(["configs/paper.yaml", path])


def test_learner_settings_replace_a_shared_section_for_one_learner_alone(tmp_path):
    config = _with_learner_settings(tmp_path, {"ppobc": {"ppo": {"learning_rate": 0.001}}})
    assert config.train_for("ppobc").ppo.learning_rate == 0.001
    assert config.train_for("ppo").ppo == config.train.ppo
    # The fields not given stay the train section's (the paper's entropy coefficient).
    assert config.train_for("ppobc").ppo.ent_coef == config.train.ppo.ent_coef == 0.01


def test_a_learner_that_starts_from_bc_reads_the_bc_its_learner_settings_give(tmp_path):
    config = _with_learner_settings(tmp_path, {"bc": {"bc": {"epochs": 7}}})
    assert config.train_for("bc").bc.epochs == 7
    assert config.train_for("ppobc").bc.epochs == 7
    assert config.train_for("ppo").bc.epochs == config.train.bc.epochs


def test_learner_settings_of_a_run_decide_whether_it_is_trained_again(tmp_path):
    from orchestrator.train_runs import _job_config

    paper = load_config("configs/paper.yaml")
    tuned = _with_learner_settings(tmp_path, {"ppobc": {"ppo": {"n_epochs": 5}}})
    assert _job_config(tuned, None, "ppo") == _job_config(paper, None, "ppo")
    assert _job_config(tuned, None, "ppobc")["train"]["ppo"]["n_epochs"] == 5


@pytest.mark.parametrize(
    "learner_settings, message",
    [
        ({"sac": {"ppo": {}}}, "learner_settings.sac: is not a learner"),
        ({"ppobc": {"dqn": {"learning_rate": 0.1}}}, "learner_settings.ppobc.dqn: is not a settings section of ppobc"),
        ({"dqn": {"dqn": {"batch_size": 0}}}, "learner_settings.dqn.dqn: batch_size: must be"),
        ({"dqn": {"dqn": {"batch": 32}}}, "learner_settings.dqn.dqn: batch: unknown setting"),
    ],
)
def test_learner_settings_that_cannot_build_are_refused_naming_the_field(tmp_path, learner_settings, message):
    with pytest.raises(UserError, match=message):
        _with_learner_settings(tmp_path, learner_settings)
