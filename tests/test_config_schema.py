"""The config's JSON Schema: every shipped config passes it, it refuses what the loader refuses,
and it follows the settings dataclasses (fields, docstrings, bounds) without being edited."""

import inspect
import json
import re
from dataclasses import dataclass
from pathlib import Path

import jsonschema
import pytest
import yaml

from envs.settings import at_least, at_most
from orchestrator.cli import main
from orchestrator.config import ExperimentConfig, Seeds, load_config
from orchestrator.config_schema import config_schema, dataclass_schema
from orchestrator.errors import UserError
from orchestrator.tuning import parse_space
from workloads.learners import registry
from workloads.learners.sb3.dqn_ppo import DQNSettings

ROOT = Path(__file__).resolve().parent.parent
CONFIG_FILES = sorted([*ROOT.glob("configs/*.yaml"), *ROOT.glob("tests/*.yaml")])
WIDGETS = 7
"""A bound written as a module constant, as the settings classes write theirs."""


@pytest.fixture(scope="module")
def validator():
    schema = config_schema()
    jsonschema.Draft7Validator.check_schema(schema)
    return jsonschema.Draft7Validator(schema)


def errors_of(validator, data) -> list[str]:
    return [f"{'.'.join(map(str, error.absolute_path))}: {error.message}" for error in validator.iter_errors(data)]


def write(tmp_path, data) -> Path:
    path = tmp_path / "config.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def test_there_are_config_files_to_check():
    assert len([p for p in CONFIG_FILES if p.parent.name == "configs"]) >= 10
    assert any(p.parent.name == "tests" for p in CONFIG_FILES)


@pytest.mark.parametrize("path", CONFIG_FILES, ids=lambda p: f"{p.parent.name}/{p.name}")
def test_every_config_file_validates_against_the_schema(validator, path):
    assert errors_of(validator, yaml.safe_load(path.read_text()) or {}) == []


def test_a_config_written_back_by_the_loader_validates_against_the_schema(validator):
    for config in (ExperimentConfig(), load_config(["configs/paper.yaml", "configs/paper-runs.yaml"])):
        assert errors_of(validator, config.to_dict()) == []


@pytest.mark.parametrize(
    "data",
    [
        {"colour": "blue"},
        {"ga": {"populaton_size": 50}},
        {"train": {"dqn": {"learning_start": 10}}},
        {"train": {"dqm": {}}},
        {"train": {"sections": {}}},
        {"learners": {"dqn_typo": 2}},
        {"learners": {"bc": 0}},
        {"ga": {"population_size": "many"}},
        {"ga": {"population_size": 1}},
        {"ga": {"mutation": "swap"}},
        {"ga": {"seed_with_rule_based": 1}},
        {"horizon": 0},
        {"plant": {"thresholds": [0.9]}},
        {"train": {"ppo": {"pi_arch": [32, 0]}}},
        {"train": {"bc": {"learning_rate": 0}}},
        {"demo_seeds": "a-b"},
        {"demo_seeds": []},
        {"demo_seeds": -3},
        {"demo_seeds": ["1,2"]},
    ],
    ids=str,
)
def test_a_misspelt_key_or_wrong_value_fails_the_schema_and_the_loader(validator, tmp_path, data):
    assert errors_of(validator, data) != []
    with pytest.raises(UserError):
        load_config(write(tmp_path, data))


def test_seed_sets_the_loader_reads_pass_the_schema(validator, tmp_path):
    data = {"demo_seeds": " 10108 - 10110, 10200", "train_seeds": 50000, "eval_seeds": [30000, "30001-30003"]}
    assert errors_of(validator, data) == []
    config = load_config(write(tmp_path, data))
    assert config.demo_seeds == (10108, 10109, 10110, 10200) and config.eval_seeds == (30000, 30001, 30002, 30003)


def bounded_fields(schema: dict, path: tuple = ()):
    """(path, property schema) of every field whose schema carries a bound, an enum or a length."""
    for name, field_schema in schema.get("properties", {}).items():
        if field_schema.get("type") == "object" and "properties" in field_schema:
            yield from bounded_fields(field_schema, (*path, name))
        elif {"minimum", "maximum", "exclusiveMinimum", "enum", "maxItems"} & set(field_schema):
            yield (*path, name), field_schema


def just_outside(field_schema: dict) -> list:
    """Values just outside each bound of a field's schema (of the field's own type)."""
    step = 1 if field_schema.get("type") == "integer" else 0.5
    values = []
    if "minimum" in field_schema:
        values.append(field_schema["minimum"] - step)
    if "exclusiveMinimum" in field_schema:
        values.append(field_schema["exclusiveMinimum"])
    if "maximum" in field_schema:
        values.append(field_schema["maximum"] + step)
    if "enum" in field_schema:
        values.append("".join(field_schema["enum"]) + "-not-a-choice")
    if "minItems" in field_schema:
        values.append([1] * (field_schema["minItems"] - 1))
    if "maxItems" in field_schema:
        values.append([1] * (field_schema["maxItems"] + 1))
    if "maximum" in field_schema.get("items", {}):
        values.append([field_schema["items"]["maximum"] + 1])
    return values


BOUNDED = [
    pytest.param(path, field_schema, id=".".join(path)) for path, field_schema in bounded_fields(config_schema())
]


def test_bounds_are_taken_from_the_settings_checks():
    paths = {".".join(param.values[0]) for param in BOUNDED}
    assert {"horizon", "ga.population_size", "ga.mutation", "train.dqn.learning_starts", "train.ppo.pi_arch"} <= paths


@pytest.mark.parametrize("path, field_schema", BOUNDED)
def test_every_bound_of_the_schema_is_one_the_loader_enforces(validator, tmp_path, path, field_schema):
    for value in just_outside(field_schema):
        data: dict = value
        for name in reversed(path):
            data = {name: data}
        assert errors_of(validator, data) != [], (path, value)
        with pytest.raises(UserError, match=rf"{re.escape('.'.join(path))}\b"):
            load_config(write(tmp_path, data))


def test_a_search_space_entry_tuning_refuses_fails_the_schema(validator):
    good = {"learning_rate": {"distribution": "loguniform", "low": 0.0001, "high": 0.01}}
    assert errors_of(validator, {"tune": {"space": good}}) == []
    parse_space("dqn", good)
    for entry in (
        {"distribution": "normal", "low": 0.1, "high": 0.2},
        {"distribution": "uniform", "low": 0.1, "hi": 0.2},
        {"distribution": "categorical"},
        {"low": 0.1, "high": 0.2},
    ):
        space = {"gamma": entry}
        assert errors_of(validator, {"tune": {"space": space}}) != [], entry
        with pytest.raises(UserError):
            parse_space("dqn", space)


def docstring_under(cls: type, name: str) -> str:
    """The docstring line written under field `name` in the source of `cls`, read as text."""
    lines = inspect.getsource(cls).splitlines()
    declaration = next(i for i, line in enumerate(lines) if line.strip().startswith(f"{name}:"))
    return lines[declaration + 1].strip().strip('"')


def test_a_fields_description_is_the_docstring_under_it():
    dqn = config_schema()["properties"]["train"]["properties"]["dqn"]["properties"]
    assert dqn["learning_starts"]["description"] == docstring_under(DQNSettings, "learning_starts")
    assert dqn["learning_starts"]["default"] == DQNSettings().learning_starts
    assert "description" not in dataclass_schema(UndocumentedSettings)["properties"]["count"]  # none invented


@dataclass(frozen=True)
class UndocumentedSettings:
    count: int = 1


def test_a_docstring_of_several_lines_is_one_line_in_the_schema():
    train = config_schema()["properties"]["train"]["properties"]
    assert train["checkpoint_every"]["description"].startswith("Budget units between checkpoints of a training")
    assert "\n" not in train["checkpoint_every"]["description"]


@dataclass(frozen=True)
class WidgetSettings:
    """Settings of a test's widget."""

    widgets: int = 3
    """Widgets per crate."""
    colour: str = "red"
    """Paint of every widget."""
    spare: float | None = None
    """Spare parts; null: none."""
    crates: Seeds = Seeds(range(1, 4))
    """Crates, numbered like seeds."""
    strict: bool = False
    """Check the widgets (only then are they counted)."""

    def __post_init__(self) -> None:
        at_least(self, 1, "widgets")
        at_most(self, WIDGETS, "widgets")
        if self.strict:
            at_least(self, 2, "spare")


def test_a_field_added_to_a_settings_dataclass_appears_in_the_schema():
    schema = dataclass_schema(WidgetSettings)
    assert schema["description"] == "Settings of a test's widget."
    assert schema["additionalProperties"] is False and "required" not in schema
    fields = schema["properties"]
    assert fields["widgets"] == {
        "type": "integer",
        "minimum": 1,
        "maximum": WIDGETS,
        "description": "Widgets per crate.",
        "default": 3,
    }
    assert fields["colour"] == {"type": "string", "description": "Paint of every widget.", "default": "red"}
    assert fields["spare"]["anyOf"] == [{"type": "number"}, {"type": "null"}]
    assert fields["crates"]["default"] == "1-3"
    validator = jsonschema.Draft7Validator(schema)
    assert not list(validator.iter_errors({"crates": "1-3,7", "spare": None}))


def test_a_check_made_only_under_a_condition_is_not_a_bound_of_the_schema():
    assert "minimum" not in dataclass_schema(WidgetSettings)["properties"]["spare"]


@dataclass(frozen=True)
class GadgetSettings:
    """A test learner's settings."""

    gadgets: int = 2
    """Gadgets it uses."""


def test_a_registered_learners_section_and_name_appear_in_the_schema():
    spec = registry.LearnerSpec(
        name="gadget",
        train=lambda job: {},
        summary="a test's learner",
        settings=(("gadget", GadgetSettings),),
        artifact=registry.POLICY_STATE,
    )
    with registry.registered(spec):
        schema = config_schema()
    assert schema["properties"]["train"]["properties"]["gadget"]["properties"]["gadgets"]["description"] == (
        "Gadgets it uses."
    )
    assert "gadget" in schema["properties"]["learners"]["propertyNames"]["enum"]
    assert "gadget" not in config_schema()["properties"]["train"]["properties"]


def test_config_schema_prints_the_schema_as_json(capsys):
    assert main(["config", "schema"]) == 0
    assert json.loads(capsys.readouterr().out) == config_schema()


def test_config_schema_writes_the_schema_to_the_file_given(tmp_path, capsys):
    target = tmp_path / "evodemo.schema.json"
    assert main(["config", "schema", "-o", str(target)]) == 0
    assert json.loads(target.read_text()) == config_schema()
    assert capsys.readouterr().out == f"wrote {target}\n"
