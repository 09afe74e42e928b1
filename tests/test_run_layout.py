"""The run directory's layout has one owner (workloads.run_layout) and one type that places it
on any filesystem (orchestrator.run_dir.RunDir): no other module spells a file name of it, the
older layout is read in one place, and a local directory and one on a bucket behave alike."""

from __future__ import annotations

import ast
import json
import re
from pathlib import Path

import pytest
from s3_server import s3_server  # noqa: F401  (the session fixture)

from orchestrator.run_dir import RunDir
from orchestrator.run_storage import CACHE_ENV
from workloads import run_layout
from workloads.run_layout import (
    AGENT_FILE,
    CONFIG_FILE,
    FILE_NAMES,
    LEARNING_CURVE_FILE,
    METRICS_FILE,
    RUN_PREFIX,
    run_folders,
)

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("envs", "workloads", "orchestrator")
OWNER = ROOT / "workloads" / "run_layout.py"
MAX_FUNCTION_LINES = 80


def sources() -> list[Path]:
    return [path for package in PACKAGES for path in sorted((ROOT / package).rglob("*.py"))]


def _docstrings(tree: ast.Module) -> set[int]:
    """ids of the string constants that are docstrings (of the module, a class, a function or
    an attribute: a string statement on its own)."""
    return {
        id(node.value)
        for node in ast.walk(tree)
        if isinstance(node, ast.Expr) and isinstance(node.value, ast.Constant) and isinstance(node.value.value, str)
    }


def _names_a_layout_file(text: str) -> str | None:
    """The layout name `text` is, or names as part of a path (`x/metrics.json`, `run-`)."""
    for name in FILE_NAMES:
        if text == name or re.search(rf"(^|/){re.escape(name)}($|/)", text):
            return name
    if text == RUN_PREFIX or text.endswith(f"/{RUN_PREFIX}"):
        return RUN_PREFIX
    return None


def layout_literals(path: Path, root: Path = ROOT) -> list[str]:
    tree = ast.parse(path.read_text(), filename=str(path))
    skipped = _docstrings(tree)
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Constant) and isinstance(node.value, str) and id(node) not in skipped:
            name = _names_a_layout_file(node.value)
            if name is not None:
                found.append(
                    f"{path.relative_to(root)}:{node.lineno}: {node.value!r} (use run_layout's name of {name})"
                )
    return found


def test_no_module_but_the_layouts_owner_spells_a_file_name_of_the_run_layout():
    found = [literal for path in sources() if path != OWNER for literal in layout_literals(path)]
    assert not found, "layout names spelled outside workloads/run_layout.py:\n" + "\n".join(found)


def test_the_literal_finder_sees_names_in_paths_but_not_in_docstrings(tmp_path):
    source = tmp_path / "probe.py"
    source.write_text(
        '"""Writes metrics.json."""\n'
        'A = "metrics.json"\n'
        'B = f"{run}/config.yaml"\n'
        'C = "models/bc/run-"\n'
        'D = "the metrics.json of a run"\n'
    )
    found = sorted(line.split(": ", 1)[0] for line in layout_literals(source, tmp_path))
    assert found == ["probe.py:2", "probe.py:3", "probe.py:4"]


def test_no_function_is_longer_than_80_lines():
    found = []
    for path in sources():
        tree = ast.parse(path.read_text(), filename=str(path))
        for node in ast.walk(tree):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                lines = node.end_lineno - node.lineno + 1
                if lines > MAX_FUNCTION_LINES:
                    found.append(f"{path.relative_to(ROOT).as_posix()}:{node.lineno}: {node.name} has {lines} lines")
    assert not found, f"functions over {MAX_FUNCTION_LINES} lines:\n" + "\n".join(found)


def _run_folder(path: Path, learner: str, curve: bool = True) -> None:
    path.mkdir(parents=True)
    (path / AGENT_FILE).write_text(json.dumps({"learner": learner}))
    if curve:
        (path / LEARNING_CURVE_FILE).write_bytes(b"")


def test_runs_of_both_layouts_are_found_once_in_order(tmp_path):
    models = tmp_path / "models"
    _run_folder(models / "ppo" / "run-1", "ppo")
    _run_folder(models / "ppo" / "run-0", "ppo")
    _run_folder(models / "bc", "bc")  # the layout before runs: the learner's folder is run 0
    (models / "ppo" / "run-notes").mkdir()  # not a run's folder
    (models / "README").write_text("not a learner")
    found = [(f.learner_dir, f.run, f.path.relative_to(models).as_posix()) for f in run_folders(models)]
    assert found == [("bc", 0, "bc"), ("ppo", 0, "ppo/run-0"), ("ppo", 1, "ppo/run-1")]
    assert run_folders(tmp_path / "nowhere") == []


def test_the_benchmark_and_the_report_read_the_older_layout_through_one_shim(tmp_path):
    from orchestrator.report import _curve_runs
    from workloads.evaluation.benchmark import find_learners

    models = tmp_path / "models"
    _run_folder(models / "bc", "bc")
    _run_folder(models / "dqn" / "run-0", "dqn", curve=False)
    assert [(s.name, s.run, Path(s.run_dir).name) for s in find_learners(models)] == [
        ("bc", 0, "bc"),
        ("dqn", 0, "run-0"),
    ]
    assert {learner: [p.name for p in paths] for learner, paths in _curve_runs(models).items()} == {"bc": ["bc"]}


@pytest.fixture(params=["local", "bucket"])
def place(request, tmp_path, monkeypatch):
    """A run directory on this node's disk, or on a bucket (with a node cache of its own)."""
    if request.param == "local":
        return RunDir.at(tmp_path / "study")
    server = request.getfixturevalue("s3_server")
    monkeypatch.setenv(CACHE_ENV, str(tmp_path / "cache"))
    return RunDir.at(server.s3_uri(server.create_bucket(), "study"))


def test_a_run_directory_reads_back_what_it_wrote_wherever_it_is(place):
    place.write_text(CONFIG_FILE, "name: probe\n")
    assert place.read_text(CONFIG_FILE) == "name: probe\n"
    assert place.exists(CONFIG_FILE) and place.is_file(CONFIG_FILE)
    assert place.read_text("nothing.txt") is None
    assert place.files() == [CONFIG_FILE]
    assert place.fetch(CONFIG_FILE).read_text() == "name: probe\n"


def test_a_training_run_is_finished_exactly_when_its_metrics_are_there_wherever_it_is(place):
    run = place.models.run("bc", 2)
    assert run.key == "bc/run-2" and not run.finished() and run.decided_by() is None
    here = run.pull()
    run.record_start({"train": {"seed": 3}}, {"transitions": 5})
    assert here == run.here and (here / CONFIG_FILE).is_file()
    (here / METRICS_FILE).write_text(json.dumps({"kept_eval_return": 1.5}))
    run.push_finished()
    assert run.finished() and run.metrics() == {"kept_eval_return": 1.5}
    assert run.decided_by() == {"train": {"seed": 3}}
    assert sorted(place.child("models", "bc", "run-2").files()) == sorted(
        [CONFIG_FILE, METRICS_FILE, run_layout.DEMONSTRATIONS_FILE]
    )


def test_the_config_of_a_run_directory_is_read_in_one_place(place):
    from orchestrator.comparison import benchmark_settings_of
    from orchestrator.config import BenchmarkSettings
    from orchestrator.pipeline import config_of_run

    assert place.config() is None and benchmark_settings_of(place) == BenchmarkSettings()
    place.write_config((ROOT / "configs" / "quick.yaml").read_text())
    assert place.config().name == config_of_run(place.text).name
    assert benchmark_settings_of(place) == place.config().benchmark


def test_the_report_reads_the_rule_based_eval_return_the_benchmark_recorded(tmp_path, monkeypatch):
    from orchestrator import report
    from orchestrator.benchmark_runs import record_training_reference, training_reference
    from orchestrator.config import load_config
    from orchestrator.store import ResultsStore

    config = load_config([str(ROOT / "configs/quick.yaml"), str(ROOT / "tests/tiny.yaml")])
    store = ResultsStore(str(tmp_path / "benchmark"))
    assert training_reference(store, config) is None
    played = report.rule_based_eval_return(store, config)  # a store written before: played once, here
    record_training_reference(store, config)
    assert training_reference(store, config) == played

    def never(*_):
        raise AssertionError("the report played the rule-based agent although the benchmark recorded it")

    monkeypatch.setattr(report, "evaluate", never)
    assert report.rule_based_eval_return(store, config) == played
    record_training_reference(store, config)  # recorded once: a second benchmark adds nothing
    assert store.read("training_reference").num_rows == len(config.eval_seeds)
