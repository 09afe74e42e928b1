"""Results folders (`evodemo export`): a study's evidence without weights, from which the
report and compare give what the run directory gives, offline; compare's refusal of studies
that differ in what it rests on; and the study pages' tables generated from results/."""

from __future__ import annotations

import json
import re
import shutil
from dataclasses import replace
from pathlib import Path

import numpy as np
import pyarrow.fs as pafs
import pytest
import yaml
from s3_server import s3_server  # noqa: F401  (the session fixture)

from orchestrator.cli import main
from orchestrator.errors import UserError
from orchestrator.results_export import machine_roots, publishable_bytes
from orchestrator.results_pages import (
    PARTS,
    ROOT,
    TABLES,
    PagesOutcome,
    PageText,
    Studies,
    build_tables,
    engine,
    missing,
    page_markers,
    pages,
    refresh_pages,
    regenerate,
)
from orchestrator.run_dir import RunDir
from workloads.run_layout import ARTIFACT_FILES, EXPORTED_RUN_FILES

SMALL_STUDY = [
    "configs/quick.yaml",
    "tests/tiny.yaml",
    "tests/tiny-study.yaml",
    "tests/tiny-final.yaml",
]
"""A study with final seeds, small enough to build in a test (about 40 s on two cores)."""


def config_args(files=SMALL_STUDY) -> list[str]:
    return [arg for path in files for arg in ("--config", str(ROOT / path))]


@pytest.fixture(scope="module")
def small_study(tmp_path_factory) -> tuple[Path, Path]:
    """(run directory, its results folder) of the small study, run with --final, serially."""
    root = tmp_path_factory.mktemp("small-study")
    run_dir, results = root / "run", root / "results" / "small"
    assert main(["run", *config_args(), "--out", str(run_dir), "--final", "--no-ray"]) == 0
    assert main(["export", str(run_dir), "--out", str(results)]) == 0
    return run_dir, results


@pytest.fixture
def exported_copy(small_study, tmp_path) -> Path:
    """A copy of the small study's results folder, for a test that changes it."""
    copy = tmp_path / "copy"
    shutil.copytree(small_study[1], copy)
    return copy


def _without_paths(text: str, *places: Path) -> str:
    for place in places:
        text = text.replace(str(place), "RUN")
    return text


@pytest.mark.slow
def test_an_export_keeps_every_run_s_records_and_no_weights_nor_checkpoints(small_study):
    run_dir, results = small_study
    kept = sorted(p.relative_to(results).as_posix() for p in results.rglob("*") if p.is_file())
    assert not [p for p in kept if p.rsplit("/", 1)[-1] in ARTIFACT_FILES or "checkpoint" in p]
    # Each record as the run wrote it, but the locations of the machine named relative to the folder.
    roots = machine_roots(RunDir.named(run_dir))
    for run in (run_dir / "models").glob("*/run-*"):
        for name in EXPORTED_RUN_FILES:
            if (run / name).is_file():
                published = publishable_bytes(name, (run / name).read_bytes(), roots)
                assert (results / run.relative_to(run_dir) / name).read_bytes() == published
    for name in ("config.yaml", "export.json", "demos.json", "demo_episodes.parquet"):
        assert name in kept
    record = json.loads((results / "export.json").read_text())
    assert record["rows"]["final"] > 0 and record["rows"]["benchmark"] > 0
    assert json.loads((results / "demos.json").read_text())["fingerprint"]["sha256"]


@pytest.mark.slow
def test_an_export_leaves_out_per_step_rewards_and_a_replay_of_each_row_s_actions_gives_them_back(small_study):
    import numpy as np

    import envs
    from orchestrator.benchmark_runs import read_results
    from orchestrator.config import load_config
    from orchestrator.store import ResultsStore

    run_dir, results = small_study
    plant = load_config(results / "config.yaml").plant
    exported = read_results(ResultsStore(str(results / "benchmark")))
    assert exported.num_rows > 0 and exported["rewards"].null_count == exported.num_rows
    source = read_results(ResultsStore(str(run_dir / "benchmark"))).to_pylist()
    rewards_of = {(r["study"], r["agent"], r["run"], r["seed"], r["agent_fingerprint"]): r["rewards"] for r in source}
    for row in exported.to_pylist():
        replayed = envs.simulate(row["seed"], np.asarray([row["actions"]], np.int64), params=plant).rewards[0]
        key = (row["study"], row["agent"], row["run"], row["seed"], row["agent_fingerprint"])
        assert replayed.tolist() == rewards_of[key], key
        assert float(sum(replayed.tolist())) == row["return"], key


@pytest.mark.slow
def test_a_results_folder_reports_the_same_tables_as_its_run_directory_without_models_or_ray(
    small_study, tmp_path, monkeypatch
):
    import ray

    from workloads.learners.shared import loading

    run_dir, results = small_study
    copy = tmp_path / "results"
    shutil.copytree(results, copy)

    def refuse(*args, **kwargs):
        raise AssertionError("the report of a results folder loaded a model or started Ray")

    monkeypatch.setattr(loading, "load_agent", refuse)
    monkeypatch.setattr(ray, "init", refuse)
    assert main(["report", str(copy)]) == 0
    assert _without_paths((copy / "report.md").read_text(), copy) == _without_paths(
        (run_dir / "report.md").read_text(), run_dir
    )
    summary, original = (json.loads((folder / "summary.json").read_text()) for folder in (copy, run_dir))
    # The results folder names its demonstration store by its place in the folder, not the machine's path.
    assert summary["demonstrations"].pop("store") == "demos"
    original["demonstrations"].pop("store")
    assert summary == original
    assert sorted(p.name for p in (copy / "figures").iterdir()) == sorted(
        p.name for p in (run_dir / "figures").iterdir()
    )


@pytest.mark.slow
def test_compare_prints_the_same_on_a_run_directory_and_on_its_results_folder(small_study, tmp_path, capsys):
    run_dir, results = small_study
    outputs = []
    for place in (run_dir, results):
        json_file = tmp_path / f"{place.name}.json"
        argv = ["compare", str(place), str(place), "--agents", "ppo:ppobc,bc", "--final", "--json", str(json_file)]
        assert main(argv) == 0
        outputs.append((_without_paths(capsys.readouterr().out, place), json.loads(json_file.read_text())))
    assert outputs[0] == outputs[1]


@pytest.mark.slow
def test_an_export_of_a_run_directory_on_a_bucket_equals_the_local_one(small_study, s3_server, tmp_path):  # noqa: F811
    run_dir, results = small_study
    bucket = s3_server.create_bucket()
    uri = s3_server.s3_uri(bucket, "study")
    remote, path = pafs.FileSystem.from_uri(uri)
    pafs.copy_files(str(run_dir), path, source_filesystem=pafs.LocalFileSystem(), destination_filesystem=remote)
    out = tmp_path / "from-bucket"
    assert main(["export", uri, "--out", str(out)]) == 0

    def files(root: Path) -> dict[str, object]:
        """Relative path -> bytes (a store's part: its table -> its size, part ids being new)."""
        skipped = ("export.json", "demos.json")  # they name where they came from
        found = {}
        for path in (p for p in root.rglob("*") if p.is_file()):
            relative = path.relative_to(root).as_posix()
            if relative.startswith("benchmark/"):
                found[path.parent.name] = path.stat().st_size
            elif relative not in skipped:
                found[relative] = path.read_bytes()
        return found

    assert files(out) == files(results)


def _extra_config(tmp_path: Path, **fields) -> list[str]:
    """The small study's config arguments and one more file holding `fields`."""
    extra = tmp_path / "extra.yaml"
    extra.write_text(yaml.safe_dump(fields))
    return [*config_args(), "--config", str(extra)]


def _fingerprints(results: Path) -> dict[tuple, str]:
    record = json.loads((results / "export.json").read_text())
    return {(row["agent"], row["run"]): row["fingerprint"] for row in record["fingerprints"]}


def _final_returns(results: Path) -> dict[tuple, float]:
    import pyarrow.parquet as pq

    table = pq.read_table(results / "benchmark" / "results").to_pylist()
    return {(r["agent"], r["run"], r["seed"]): r["return"] for r in table if r["study"] == "final"}


@pytest.mark.slow
def test_a_study_goes_on_from_its_results_folder_training_only_the_runs_it_lacks(small_study, tmp_path, capsys):
    _, results = small_study
    run_dir, merged = tmp_path / "run", tmp_path / "merged"
    argv = _extra_config(tmp_path, learners={"ppobc_kl": 1})
    assert main(["run", *argv, "--out", str(run_dir), "--final", "--no-ray", "--from", str(results)]) == 0
    assert "restored 10 runs" in capsys.readouterr().err
    trained = {
        f"{p.parent.parent.name}/{p.parent.name}"
        for p in (run_dir / "models").glob("*/run-*/*")
        if p.name in ARTIFACT_FILES
    }
    # The new run, and BC run 0 again: ppobc_kl run 0 starts from its weights.
    assert trained == {"ppobc_kl/run-0", "bc/run-0"}
    for old in ("dqn/run-0", "ppo/run-1", "bc/run-1"):
        assert (run_dir / "models" / old / "metrics.json").read_bytes() == (
            results / "models" / old / "metrics.json"
        ).read_bytes()
    assert main(["export", str(run_dir), "--out", str(merged)]) == 0
    before, after = _fingerprints(results), _fingerprints(merged)
    # Every published run keeps its fingerprint (BC run 0 trained again gives the same weights),
    # and its rows; the new runs are benchmarked beside them.
    assert {key: after[key] for key in before} == before
    assert ("ppobc_kl", 0) in after
    old_rows, new_rows = _final_returns(results), _final_returns(merged)
    assert {key: new_rows[key] for key in old_rows} == old_rows
    assert {seed for agent, run, seed in new_rows if agent == "ppobc_kl"} == {900000, 900001, 900002, 900003}


def test_a_study_refuses_to_go_on_from_a_results_folder_of_other_settings_naming_them(small_study, tmp_path, capsys):
    argv = _extra_config(tmp_path, train={"timesteps": 900})
    assert main(["run", *argv, "--out", str(tmp_path / "run"), "--no-ray", "--from", str(small_study[1])]) == 2
    error = capsys.readouterr().err
    assert "train.timesteps (600 there, 900 here)" in error
    assert not (tmp_path / "run" / "demos").exists()  # refused before anything was made


def test_a_study_refuses_to_go_on_from_a_results_folder_of_other_demonstrations(exported_copy, tmp_path, capsys):
    record = json.loads((exported_copy / "demos.json").read_text())
    record["fingerprint"]["sha256"] = "0" * 64
    (exported_copy / "demos.json").write_text(json.dumps(record))
    run_dir = tmp_path / "run"
    assert main(["run", *config_args(), "--out", str(run_dir), "--no-ray", "--from", str(exported_copy)]) == 2
    assert "are not those of the results folder (sha256 000000000000)" in capsys.readouterr().err
    assert not (run_dir / "models").exists()


def test_a_restored_run_without_rows_for_the_seeds_asked_is_reported_not_played(small_study, tmp_path, capsys):
    from orchestrator.pipeline import config_of_run
    from orchestrator.results_export import restore_runs
    from orchestrator.run_dir import RunDir
    from workloads.artifacts import AgentLoadError
    from workloads.learners.shared.loading import load_agent

    run_dir, results = small_study
    target = RunDir.at(tmp_path / "run")
    shutil.copytree(run_dir / "demos", tmp_path / "run" / "demos")
    restored = restore_runs(results, target, config_of_run(results))
    import pyarrow.parquet as pq

    assert "ppo/run-1" in restored.runs
    assert restored.rows == pq.read_table(results / "benchmark" / "results").num_rows
    with pytest.raises(AgentLoadError, match="without its weights"):
        load_agent(tmp_path / "run" / "models" / "ppo" / "run-1")
    argv = ["benchmark", *config_args(), "--models", str(tmp_path / "run" / "models"), "--seeds", "7-8", "--no-ray"]
    assert main(argv) == 1
    assert "benchmark/ppo/run-1 failed: restored from" in capsys.readouterr().err


def test_export_refuses_a_directory_without_a_benchmark_and_an_out_that_is_no_results_folder(tmp_path, capsys):
    (tmp_path / "run").mkdir()
    (tmp_path / "run" / "config.yaml").write_text(yaml.safe_dump({"name": "x"}))
    assert main(["export", str(tmp_path / "run"), "--out", str(tmp_path / "out")]) == 2
    assert "no benchmark/ results" in capsys.readouterr().err
    (tmp_path / "run" / "benchmark").mkdir()
    (tmp_path / "busy").mkdir()
    (tmp_path / "busy" / "notes.txt").write_text("mine")
    assert main(["export", str(tmp_path / "run"), "--out", str(tmp_path / "busy")]) == 2
    assert "holds files and no export.json" in capsys.readouterr().err


def _set_config(folder: Path, **fields) -> None:
    config = yaml.safe_load((folder / "config.yaml").read_text())
    config.update(fields)
    (folder / "config.yaml").write_text(yaml.safe_dump(config, sort_keys=False))


@pytest.mark.slow
def test_compare_refuses_studies_of_other_final_seeds_naming_them(small_study, exported_copy, capsys):
    _set_config(exported_copy, final_seeds="900000-900002,900004")
    assert main(["compare", str(small_study[1]), str(exported_copy), "--final"]) == 2
    error = capsys.readouterr().err
    assert "not comparable" in error and "final_seeds: 900000-900003 (4 seeds) in a" in error
    assert "--differ-in" in error


@pytest.mark.slow
def test_compare_refuses_studies_of_another_plant_naming_the_parameter(small_study, exported_copy, capsys):
    config = yaml.safe_load((exported_copy / "config.yaml").read_text())
    name = next(iter(config["plant"]))
    value = config["plant"][name]
    config["plant"][name] = [v * 1.01 for v in value] if isinstance(value, list) else value * 1.01
    (exported_copy / "config.yaml").write_text(yaml.safe_dump(config, sort_keys=False))
    assert main(["compare", str(small_study[1]), str(exported_copy), "--final"]) == 2
    assert f"plant.{name}:" in capsys.readouterr().err


@pytest.mark.slow
def test_compare_refuses_other_demonstrations_unless_they_are_what_it_compares(small_study, exported_copy, capsys):
    for record in exported_copy.glob("models/*/run-*/demonstrations.json"):
        fingerprint = json.loads(record.read_text())
        record.write_text(json.dumps(fingerprint | {"sha256": "0" * 64}))
    assert main(["compare", str(small_study[1]), str(exported_copy), "--final", "--agents", "bc"]) == 2
    error = capsys.readouterr().err
    assert "the demonstrations the learners read" in error and "sha256 000000000000" in error
    argv = ["compare", str(small_study[1]), str(exported_copy), "--final", "--agents", "bc"]
    assert main([*argv, "--differ-in", "demonstrations"]) == 0
    assert main([*argv, "--differ-in", "teacher"]) == 2
    assert "--differ-in: teacher is none of plant, seeds, demonstrations" in capsys.readouterr().err


def test_every_marker_on_the_pages_has_a_generator_of_its_kind():
    markers = page_markers()
    assert {"quick-findings", "quick-agents", "question-1"} <= {name for _, kind, name in markers if kind == "table"}
    assert {"question-7-answer", "question-7-changed-findings"} <= {name for _, kind, name in markers if kind == "text"}
    assert [f"{page}: {name}" for page, kind, name in markers if name not in PARTS or PARTS[name].kind != kind] == []


def test_a_page_is_found_by_its_table_or_text_markers_anywhere_in_docs(tmp_path):
    (tmp_path / "docs" / "deep" / "er").mkdir(parents=True)
    (tmp_path / "docs" / "deep" / "er" / "question-7.md").write_text("# Q7\n\n<!-- table: q7 -->\n<!-- /table -->\n")
    (tmp_path / "docs" / "prose.md").write_text("a page that names `<!-- table: NAME -->` in passing\n")
    (tmp_path / "docs" / "said.md").write_text("Tuning gained <!-- text: q7-gain -->+10.32<!-- /text --> points.\n")
    (tmp_path / "README.md").write_text("<!-- table: quick-agents -->\n<!-- /table -->\n")
    assert pages(tmp_path) == ["README.md", "docs/deep/er/question-7.md", "docs/said.md"]
    assert page_markers(tmp_path) == [
        ("README.md", "table", "quick-agents"),
        ("docs/deep/er/question-7.md", "table", "q7"),
        ("docs/said.md", "text", "q7-gain"),
    ]


def test_a_marker_no_module_declares_is_refused_naming_its_page(tmp_path):
    (tmp_path / "docs").mkdir()
    (tmp_path / "docs" / "question-7.md").write_text("<!-- table: question-7 -->\n<!-- /table -->\n")
    with pytest.raises(UserError, match="docs/question-7.md: <!-- table: question-7 -->; declare them in a module of"):
        refresh_pages({}, PagesOutcome(), write=False, root=tmp_path)


def _said(words: str, needs: tuple[str, ...] = ()) -> PageText:
    return PageText("said", needs, "a test", lambda studies: words)


def _page_with_texts(root: Path) -> Path:
    """A page with the text `said` twice: on lines of its own, and inside a line."""
    page = root / "docs" / "said.md"
    page.parent.mkdir(parents=True, exist_ok=True)
    page.write_text(
        "**Said.**\n<!-- text: said -->\nIt gained 8.\n<!-- /text -->\n\n"
        "Inline, <!-- text: said -->It gained 8.<!-- /text --> Then typed prose.\n"
    )
    return page


def _built(root: Path, parts: dict, outcome: PagesOutcome) -> dict[str, str]:
    studies = Studies(root / "results", figures=False)
    try:
        return engine.build_tables(studies, outcome, parts)
    finally:
        studies.close()


def test_a_text_marker_no_module_declares_is_refused_and_so_is_one_that_names_a_table(tmp_path):
    _page_with_texts(tmp_path)
    both = "docs/said.md: <!-- text: said -->, docs/said.md: <!-- text: said -->; declare them"
    with pytest.raises(UserError, match=both):
        engine.refresh_pages({}, PagesOutcome(), {}, write=False, root=tmp_path)
    with pytest.raises(UserError, match="docs/said.md: <!-- text: said -->"):
        engine.refresh_pages({}, PagesOutcome(), {"said": TABLES["results-folders"]}, write=False, root=tmp_path)


def test_a_text_that_differs_is_reported_and_rewritten_on_its_own_lines_or_inside_a_line(tmp_path):
    page = _page_with_texts(tmp_path)
    parts = {"said": _said("It gained 9.\n")}
    built = _built(tmp_path, parts, PagesOutcome())
    assert built == {"said": "It gained 9.\n"}
    checked = PagesOutcome()
    engine.refresh_pages(built, checked, parts, write=False, root=tmp_path)
    assert checked.differing == ["docs/said.md: said", "docs/said.md: said"] and "gained 8" in page.read_text()
    engine.refresh_pages(built, PagesOutcome(), parts, write=True, root=tmp_path)
    assert page.read_text() == (
        "**Said.**\n<!-- text: said -->\nIt gained 9.\n<!-- /text -->\n\n"
        "Inline, <!-- text: said -->It gained 9.<!-- /text --> Then typed prose.\n"
    )
    again = PagesOutcome()
    engine.refresh_pages(built, again, parts, write=False, root=tmp_path)
    assert again.differing == []


def test_a_text_whose_results_folders_are_missing_is_skipped_and_its_page_kept(tmp_path):
    page = _page_with_texts(tmp_path)
    before = page.read_text()
    parts = {"said": _said("It gained 9.", needs=("paper-runs-tuned",))}
    outcome = PagesOutcome()
    built = _built(tmp_path, parts, outcome)
    assert built == {} and outcome.skipped == [("text said", "results/paper-runs-tuned/")]
    engine.refresh_pages(built, outcome, parts, write=True, root=tmp_path)
    assert outcome.differing == [] and page.read_text() == before


def test_a_generated_paragraph_is_wrapped_and_opens_no_line_with_markdown_block_syntax():
    from orchestrator.results_pages.cells import paragraph

    # "-", "2." and "<!--" first on a line would open a list item, a numbered item and HTML.
    wrapped = paragraph("PPO gained +8.14 - more than BC", "it did. Tuned, 2. a <!-- b", width=16)
    assert wrapped == "PPO gained +8.14 -\nmore than BC it\ndid. Tuned, 2. a <!--\nb"


def test_question_7_s_prose_refuses_words_its_results_no_longer_bear_out():
    from orchestrator.results_pages import question_7

    assert question_7._borne_out("shrinks", True) == "shrinks"
    with pytest.raises(UserError, match="question-7.md says 'shrinks', which results/ no longer bears out: rewrite"):
        question_7._borne_out("shrinks", False)


def test_question_7_packs_its_studies_on_two_cores_with_bc_ending_before_ppobc_starts():
    from orchestrator.results_pages.question_7 import _two_cores

    # 217 s of studies: the best split of two cores is 115 | 102 ({60, 55} | {20, 40, 42}).
    walls = {"bc": 20.0, "ppo": 40.0, "ppobc": 42.0, "dqn": 55.0, "dqnrb": 60.0}
    seconds, cores = _two_cores(walls, {"ppobc": "bc"})
    assert seconds == 115.0 and sorted(map(sorted, cores)) == [["bc", "ppo", "ppobc"], ["dqn", "dqnrb"]]
    # Alone, two 60 s studies run side by side; when one starts from the other, one after the other.
    assert _two_cores({"bc": 60.0, "ppobc": 60.0, "ppo": 10.0}, {})[0] == 70.0
    assert _two_cores({"bc": 60.0, "ppobc": 60.0, "ppo": 10.0}, {"ppobc": "bc"})[0] == 120.0


def test_a_study_run_again_is_compared_trial_for_trial_and_by_its_choice(tmp_path):
    from orchestrator.tuning_record import TuningRecord

    def trial(trial_id, rate, score, status="finished"):
        return {"trial_id": trial_id, "param_lr": rate, "timesteps": 10, "status": status, "score": score}

    exported = [trial("a", 0.1, 1.0), trial("b", 0.2, 2.0, "stopped early"), trial("c", 0.3, 3.0)]
    again = [trial("x", 0.1, 1.0), trial("y", 0.2, 2.0), trial("z", 0.3, 3.0)]  # y went on where b stopped
    choice = {"selection": {"trial_id": "c", "mean": 2.9, "runs": 3}}
    first = TuningRecord(tmp_path, choice, exported, [])
    second = TuningRecord(tmp_path, {"selection": {"trial_id": "z", "mean": 2.9, "runs": 3}}, again, [])
    assert first.same_trials(second) == 1 and first.same_trials(first) == 3
    assert first.same_choice(second)  # other trial ids (Ray's), the same settings
    other = TuningRecord(tmp_path, {"selection": {"trial_id": "y", "mean": 2.1, "runs": 3}}, again, [])
    assert not first.same_choice(other)


def test_every_declaration_module_is_collected_and_a_name_declared_twice_is_refused():
    from types import SimpleNamespace

    from orchestrator.errors import EvodemoError
    from orchestrator.results_pages import catalogue

    modules = {module.__name__.rpartition(".")[2] for module in catalogue.declaration_modules()}
    assert {"question_1", "question_6", "backends", "teachers", "performance"} <= modules
    assert modules.isdisjoint(catalogue.NOT_DECLARATIONS)
    twice = SimpleNamespace(__file__="question_7.py", TABLES=(TABLES["question-6"],), FIGURES=())
    with pytest.raises(EvodemoError, match="question_7.py: question-6 is declared twice"):
        catalogue._collect([*catalogue.declaration_modules(), twice])
    a_text_named_as_a_table = SimpleNamespace(__file__="q.py", TABLES=(), TEXTS=(_said("x"),), FIGURES=())
    a_table = SimpleNamespace(__file__="p.py", TABLES=(replace(TABLES["question-6"], name="said"),), FIGURES=())
    with pytest.raises(EvodemoError, match="q.py: said is declared twice"):
        catalogue._collect([a_table, a_text_named_as_a_table])
    with pytest.raises(EvodemoError, match="question_7.py: a declaration module needs TABLES and FIGURES"):
        catalogue._collect([SimpleNamespace(__file__="question_7.py", TABLES=())])


def test_the_performance_table_is_read_from_the_benchmarks_json_and_names_what_is_not_measured(tmp_path):
    from orchestrator.results_pages.performance import MEASURES, performance_rows

    shutil.copyfile(ROOT / "benchmarks" / "results" / "bench_env.json", tmp_path / "bench_env.json")
    figures = json.loads((tmp_path / "bench_env.json").read_text())
    header, rows = performance_rows(tmp_path)
    assert header == ["what", "figure", "goal", "script"] and len(rows) == len(MEASURES)
    assert rows[0][1] == f"{figures['env_step_steps_per_s_with_resets']:,} steps/s " + (
        f"({figures['env_step_steps_per_s_without_resets']:,} without resets)"
    )
    assert rows[2][1] == "not measured: no benchmarks/results/bench_ga.json" and rows[2][3] == "`bench_ga.py`"


def test_summary_training_rows_are_read_by_the_names_the_report_writes_them_with():
    from orchestrator.report import TRAINING_ROWS, training_rows

    row = ["bcpi - ppobc", 812.0, 17.1, 16.2, 0.9, "[0.10, 1.70]"]
    rows = training_rows({"training": {"equal_wall_clock": [row]}}, "equal_wall_clock")
    assert rows == [dict(zip(TRAINING_ROWS["equal_wall_clock"], row, strict=True))]
    assert (rows[0]["pair"], rows[0]["difference"], rows[0]["interval"]) == ("bcpi - ppobc", 0.9, "[0.10, 1.70]")
    assert training_rows({}, "ppobc_vs_ppo") == []
    with pytest.raises(ValueError):  # a row of another shape is not read by guessing
        training_rows({"training": {"ppobc_vs_ppo": [row]}}, "ppobc_vs_ppo")


def test_a_table_whose_results_folders_are_missing_is_skipped_naming_them(tmp_path):
    outcome = regenerate(tmp_path, write=False, figures=False)
    skipped = dict(outcome.skipped)
    assert skipped["table question-2"] == "results/paper-runs/, results/paper-horizon-termination/"
    assert skipped["table quick-findings"] == "results/quick/"
    # The skipped tables keep their pages; only the tables that need no folder are built (the
    # table of what results/ holds, and question 7's of each tuning study there is).
    unneeding = {name for name, part in PARTS.items() if not part.needs}
    assert "docs/results/index.md: results-folders" in outcome.differing
    assert {where.split(": ")[1] for where in outcome.differing} <= unneeding


@pytest.fixture(scope="module")
def generated_tables():
    """The page tables that results/ gives now (built once: a report of each folder, without
    figures: drawing them is most of a report's time)."""
    studies, outcome = Studies(ROOT / "results", figures=False), PagesOutcome()
    try:
        yield build_tables(studies, outcome), outcome.skipped
    finally:
        studies.close()


@pytest.mark.slow
def test_the_page_tables_are_what_results_gives_now(generated_tables):
    built, skipped = generated_tables
    outcome = PagesOutcome()
    refresh_pages(built, outcome, write=False)
    assert outcome.differing == [], f"regenerate them with `evodemo results tables`: {outcome.differing}"
    assert {"quick-findings", "quick-agents"} <= set(built)
    assert {name.partition(" ")[2] for name, _ in skipped}.isdisjoint(built)


def test_a_changed_number_in_a_page_table_is_found(tmp_path):
    # results/quick alone gives the getting-started page's tables, in seconds.
    shutil.copytree(ROOT / "results" / "quick", tmp_path / "results" / "quick")
    studies = Studies(tmp_path / "results", figures=False)
    try:
        built = build_tables(studies, PagesOutcome())
    finally:
        studies.close()
    page = "docs/getting-started.md"
    (tmp_path / page).parent.mkdir(parents=True)
    (tmp_path / page).write_text(re.sub(r"\| 500 \|", "| 501 |", (ROOT / page).read_text(), count=1))
    outcome = PagesOutcome()
    refresh_pages(built, outcome, write=False, root=tmp_path)
    assert outcome.differing == [f"{page}: quick-findings"]


GUIDE = ROOT / "docs" / "guides" / "compare-your-learner.md"


def _guide_blocks(language: str) -> list[str]:
    from test_readme_snippets import blocks_of

    return [block.code for block in blocks_of(GUIDE) if block.language == language]


@pytest.mark.slow
def test_the_compare_your_learner_guide_runs_on_a_small_study(small_study, tmp_path, monkeypatch, capsys):
    """The guide's spec, config fragment and two commands, as written, on the small study: its
    configs get the small study's budgets, results/quick is the small study's results folder."""
    from workloads.learners import registry

    (spec_code, import_line), (fragment,), (commands,) = (_guide_blocks(lang) for lang in ("python", "yaml", "bash"))
    assert (
        import_line.strip() == "from workloads.learners.torch_only import mylearner  # noqa: F401"
    )  # the module's name
    declared = []
    monkeypatch.setattr(registry, "register", declared.append)
    exec(compile(spec_code, str(GUIDE), "exec"), {"__name__": "guide"})
    monkeypatch.undo()
    monkeypatch.chdir(tmp_path)
    (tmp_path / "mine.yaml").write_text(fragment)
    (tmp_path / "results").mkdir()
    shutil.copytree(small_study[1], tmp_path / "results" / "quick")
    small = " ".join(config_args(SMALL_STUDY[1:]))
    lines = [line.strip() for line in commands.splitlines() if line.strip()]
    assert [line.split()[1] for line in lines] == ["run", "compare"]
    with registry.registered(declared[0]):
        run = lines[0].replace("--config configs/quick.yaml", f"--config {ROOT / 'configs/quick.yaml'} {small}")
        run = run.replace("--config mine.yaml", "--config mine.yaml --config runs.yaml")
        (tmp_path / "runs.yaml").write_text(yaml.safe_dump({"learners": {"mylearner": 2}}))
        assert main([*run.split()[1:], "--no-ray"]) == 0
        assert sorted(p.name for p in (tmp_path / "runs/mine/models/mylearner").iterdir()) == ["run-0", "run-1"]
        capsys.readouterr()
        assert main(lines[1].split()[1:]) == 0
    printed = capsys.readouterr().out
    assert re.search(r"^ppobc:mylearner\s.*\s2, 2\s+4\s", printed, re.MULTILINE), printed  # runs a, b; seeds


def test_question_1_s_run_0_column_is_the_same_findings_with_run_0_of_each_learner_alone(small_study, tmp_path):
    from orchestrator.benchmark_runs import FINAL, latest_results
    from orchestrator.store import ResultsStore

    folder = tmp_path / "results" / "paper-runs"
    shutil.copytree(small_study[1], folder)
    studies = Studies(tmp_path / "results", figures=False)
    try:
        header, rows = TABLES["question-1"].build(studies)
    finally:
        studies.close()
    assert header[-1] == "run 0 alone" and len(rows) == 6
    assert [row[1] for row in rows[1:]] == ["2, 1", "2, 1", "2, 2", "2, 2", "1, 2"]  # the verdicts over both runs
    table = latest_results(ResultsStore(str(folder / "benchmark")), FINAL)
    columns = zip(*(table[c].to_pylist() for c in ("agent", "run", "seed", "return")), strict=True)
    run_0 = {}
    for agent, run, _, value in columns:
        if run in (None, 0):
            run_0.setdefault(agent, []).append(value)
    checked = 0
    pairs = (("dqn", "rule_based"), ("ppo", "rule_based"), ("dqnrb", "dqn"), ("ppobc", "ppo"))
    for row, (a, b) in zip(rows[1:5], pairs, strict=True):
        verdict, _, shown = row[-1].partition(", ")
        assert verdict in ("holds", "reversed", "inconclusive", "no difference"), row
        if shown:  # the difference of run 0 alone, not of the runs' mean
            assert float(shown) == pytest.approx(np.mean(run_0[a]) - np.mean(run_0[b]), abs=0.005), row
            checked += 1
    assert checked  # four seeds: too few for every run-0 finding to hold


def test_question_5_compares_the_students_both_folders_hold(small_study, tmp_path):
    """A student one teacher's folder has no finished run of yet waits; the others are compared."""
    for name in ("paper-runs", "paper-tuned-teacher"):
        shutil.copytree(small_study[1], tmp_path / "results" / name)
    shutil.rmtree(tmp_path / "results" / "paper-runs" / "models" / "ppobc")
    studies = Studies(tmp_path / "results", figures=False)
    try:
        header, rows = TABLES["question-5"].build(studies)
    finally:
        studies.close()
    assert [row[0] for row in rows] == ["bc"]  # ppobc waits; the small study trains no dqfd
    assert row_cells(header, rows[0])["tuned - paper teacher"] == "+0.00"  # the same study twice


def row_cells(header: list[str], row: list[str]) -> dict[str, str]:
    return dict(zip(header, row, strict=True))


def test_the_backends_page_compares_each_compiled_learner_of_two_studies(small_study, tmp_path):
    """The backends page's tables and figure from two results folders: the same study twice,
    so every learner's difference is exactly 0, and both columns of the findings agree."""
    from orchestrator.results_pages import BACKEND_LEARNERS, FIGURES

    for name in ("paper-runs", "paper-runs-jax"):
        shutil.copytree(small_study[1], tmp_path / "results" / name)
    studies = Studies(tmp_path / "results")
    try:
        header, rows = TABLES["backends-equivalence"].build(studies)
        assert [row[0] for row in rows] == [learner.upper() for learner in BACKEND_LEARNERS]
        column = dict(zip(header, zip(*rows, strict=True), strict=True))
        # Two runs on four seeds: too few for every equivalence test to decide, never a difference.
        assert set(column["JAX - SB3"]) == {"+0.00"} and set(column["verdict"]) <= {"no difference", "inconclusive"}
        assert all(float(p) == 1.0 for p in column["Holm p (difference)"])
        assert set(column["runs (SB3, JAX)"]) == {"2, 2"} and set(column["seeds"]) == {"4"}
        _, findings = TABLES["question-1-backends"].build(studies)
        assert len(findings) == 6 and all(row[1] == row[2] != "—" for row in findings)
        _, costs = TABLES["backends-training"].build(studies)
        assert [row[0] for row in costs] == ["SB3", "JAX"] and costs[0][1:] == costs[1][1:]
        assert costs[0][1] == "10"  # bc, dqn, dqnrb, ppo, ppobc: two runs each
        _, kept = TABLES["backends-kept-models"].build(studies)
        for learner, early, rest, kept_early, final in kept:  # each backend's half equal, each test's p 1
            assert early.split(", ")[0] == early.split(", ")[1] and rest.split(", ")[0] == rest.split(", ")[1]
            assert re.fullmatch(r"(\d) of 2, \1 of 2 \(p = 1\)", kept_early), (learner, kept_early)
            assert re.fullmatch(r"(-?[\d.]+), \1 \(p = (1|nan)\)", final), (learner, final)
        FIGURES["backends_learning_curves.png"].draw(studies, tmp_path / "curves.png")
        assert (tmp_path / "curves.png").read_bytes().startswith(b"\x89PNG")
    finally:
        studies.close()


@pytest.mark.slow
def test_a_results_folders_config_retrains_its_runs_to_the_same_policies(small_study, tmp_path):
    """What the README promises instead of published weights: `evodemo run --config
    results/<study>/config.yaml` trains the study again, and each run comes out acting as the
    one exported: run 0 of every learner plays every episode of the benchmark action for action
    (an SB3 model.zip records when it was made, so its bytes, the benchmark's fingerprint,
    differ; a JAX run's bytes are equal too, tests/test_jax_training.py)."""
    from orchestrator.benchmark_runs import BENCHMARK, FINAL, latest_results
    from orchestrator.store import ResultsStore

    _, results = small_study
    retrained = tmp_path / "again"
    argv = ["run", "--config", str(results / "config.yaml"), "--out", str(retrained), "--runs", "1", "--final"]
    assert main([*argv, "--no-ray"]) == 0
    for study in (BENCHMARK, FINAL):
        episodes = []
        for place in (results, retrained):
            table = latest_results(ResultsStore(place / "benchmark"), study).to_pydict()
            rows = zip(table["agent"], table["run"], table["seed"], table["return"], table["actions"], strict=True)
            episodes.append({(a, r, s): (ret, act) for a, r, s, ret, act in rows if r in (0, None)})
        published, again = episodes
        assert {agent for agent, run, _ in again if run == 0} >= {"bc", "dqn", "dqnrb", "ppo", "ppobc"}
        assert again == {key: published[key] for key in again}, study


@pytest.mark.slow
def test_a_published_torch_run_retrained_in_a_new_process_has_the_exported_fingerprint(small_study, tmp_path):
    """The check of docs/reproducibility.md on a torch run, as a reader makes it: `evodemo train
    --config results/<study>/config.yaml` in a process of its own trains BC run 0 again; its
    weights hash to the fingerprint export.json published, and its learning curve is the
    published one but for the seconds (an SB3 model.zip records when it was made: its bytes
    never match, so an SB3 learner is checked by its curve and its episodes, the test above)."""
    import hashlib
    import os
    import subprocess
    import sys

    run_dir, results = small_study
    out = tmp_path / "again"
    argv = ["train", "--config", str(results / "config.yaml"), "--algo", "bc", "--runs", "1"]
    argv += ["--store", str(run_dir / "demos"), "--out", str(out), "--no-ray"]
    env = os.environ | {"PYTHONPATH": str(ROOT)}
    done = subprocess.run([sys.executable, "-m", "orchestrator.cli", *argv], env=env, capture_output=True, text=True)
    assert done.returncode == 0, done.stderr[-2000:]

    (artifact,) = [p for p in (out / "bc" / "run-0").iterdir() if p.name in ARTIFACT_FILES]
    assert hashlib.sha256(artifact.read_bytes()).hexdigest()[:16] == _fingerprints(results)[("bc", 0)]

    def curve(run: Path) -> list[str]:
        lines = (run / "learning_curve.csv").read_text().splitlines()
        return [line.rsplit(",", 1)[0] for line in lines]  # all but wall_s, the last column

    assert curve(out / "bc" / "run-0") == curve(results / "models" / "bc" / "run-0")


def test_a_table_of_an_unfinished_study_waits_unless_it_may_use_a_partial_one(small_study, tmp_path):
    """A results folder counts for a page only when every run its config plans is there (an
    export of a study whose last learners still train must not replace a finished study's
    numbers), but for the tables that say they may be built from a partial study."""
    for name in ("quick", "paper-runs", "paper-runs-jax", "paper-horizon-termination"):
        shutil.copytree(small_study[1], tmp_path / name)
    for name in ("quick", "paper-runs"):
        (tmp_path / name / "models" / "dqn" / "run-1" / "metrics.json").unlink()
    (tmp_path / "paper-horizon-termination" / "models" / "ppo" / "run-1" / "metrics.json").unlink()
    skipped = dict(regenerate(tmp_path, write=False, figures=False).skipped)
    assert skipped["table quick-findings"] == "results/quick/ finished (dqn/run-1 not yet)"
    # Question 2 compares DQN and DQNRB alone: it waits for their runs, not for PPO's.
    assert skipped["table question-2"] == "results/paper-runs/ finished (dqn/run-1 not yet)"
    assert "table backends-equivalence" not in skipped  # partial: it names its runs per side
    assert "table backends-kept-models" not in skipped
    studies = Studies(tmp_path, figures=False)
    try:
        _, rows = TABLES["results-folders"].build(studies)
        # Question 3 reads PPOBC and bcpi only, question 4 DQN among its learners.
        assert missing(studies, ("paper-runs",), learners=TABLES["question-3"].learners) is None
        waits = missing(studies, ("paper-runs",), learners=TABLES["question-4"].learners)
        assert waits == "results/paper-runs/ finished (dqn/run-1 not yet)"
    finally:
        studies.close()
    finished = {row[0]: row[2] for row in rows}
    assert finished["`quick`"] == finished["`paper-runs`"] == "9 of 10 runs"
    assert finished["`paper-runs-jax`"] == "10 of 10 runs" and finished["`paper-horizon-termination`"] == "9 of 10 runs"
    assert ["`paper-3m`", "not exported yet", "—", "—"] in rows  # a folder a page needs, not there


@pytest.fixture(scope="module")
def bcpi_study(tmp_path_factory) -> Path:
    """The results folder of a small study of bc, PPOBC and bcpi (question 3's learners)."""
    root = tmp_path_factory.mktemp("bcpi-study")
    files = [*SMALL_STUDY, "tests/tiny-bcpi.yaml"]
    assert main(["run", *config_args(files), "--out", str(root / "run"), "--final", "--no-ray"]) == 0
    assert main(["export", str(root / "run"), "--out", str(root / "results")]) == 0
    return root / "results"


def test_question_3_compares_bcpi_with_ppobc_at_each_budget_and_each_learner_across_budgets(bcpi_study, tmp_path):
    """The same study in every folder question 3 reads: each budget's bcpi - PPOBC is the same
    compare, so its rows agree with one another and with compare itself, and what a learner
    gains from one folder to the next is exactly 0."""
    from orchestrator.comparison import compare_runs
    from orchestrator.results_pages import QUESTION_3_BUDGETS, QUESTION_3_STEPS, QUESTION_3_TRAINING

    for name in ("paper-runs", "paper-runs-jax", "paper-bcpi-1m", "paper-3m"):
        shutil.copytree(bcpi_study, tmp_path / "results" / name)
    studies = Studies(tmp_path / "results", figures=False)
    try:
        header, rows = TABLES["question-3"].build(studies)
        steps_header, steps = TABLES["question-3-steps"].build(studies)
        _, costs = TABLES["question-3-training"].build(studies)
    finally:
        studies.close()
    expected = compare_runs(bcpi_study, bcpi_study, ["ppobc:bcpi"], final=True)["agents"][0]
    budgets = [row_cells(header, row) for row in rows[: len(QUESTION_3_BUDGETS)]]
    assert [row["comparison"] for row in budgets] == [label for label, _ in QUESTION_3_BUDGETS]
    for row in budgets:
        assert row["runs (PPOBC, bcpi); seeds"] == "2, 2; 4"
        assert float(row["bcpi - PPOBC"]) == pytest.approx(expected["mean_difference"], abs=0.005)
        assert row["verdict"] == expected["verdict"]
        assert row["P(bcpi > PPOBC) on a seed"].startswith(f"{expected['probability_b_above_a']:.2f} [")
    assert budgets[2]["command"] == "`evodemo compare results/paper-3m results/paper-3m --agents ppobc:bcpi --final`"
    assert [row[0] for row in steps] == [label for label, _, _ in QUESTION_3_STEPS]
    for row in (row_cells(steps_header, row) for row in steps):
        smaller, larger = row["mean (smaller → larger)"].split(" → ")
        assert smaller == larger and row["difference"] in ("+0.00", "-0.00") and row["runs"] == "2, 2"
    assert [(row[0], row[2]) for row in costs] == [(label, "2") for label, _, _ in QUESTION_3_TRAINING]


def test_question_1_s_published_study_goes_on_from_its_results_folder_with_the_configs_of_today():
    """The resuming guide's `--from results/paper-runs` with configs/paper.yaml and
    configs/paper-runs.yaml as they are now: benchmark.chunk_size's default changed (25 there,
    0 here) after the study, and how a benchmark is split into tasks does not change its rows."""
    from orchestrator.config import load_config
    from orchestrator.results_export import check_restorable

    config = load_config([str(ROOT / "configs/paper.yaml"), str(ROOT / "configs/paper-runs.yaml")])
    assert check_restorable(ROOT / "results/paper-runs", config) is not None
