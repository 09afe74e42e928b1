"""What the command line says of a folder or file it is to read that is not there, and how
compare and the report print what they found."""

import dataclasses
from pathlib import Path

from orchestrator.cli import _agents_table, _aligned, main
from orchestrator.config import load_config
from orchestrator.report import runs_per_learner

ROOT = Path(__file__).resolve().parent.parent


def test_a_mistyped_folder_is_named_as_missing_with_the_nearest_existing_name(tmp_path, capsys):
    (tmp_path / "results" / "quick").mkdir(parents=True)
    typed, meant = tmp_path / "results" / "quik", tmp_path / "results" / "quick"
    assert main(["compare", str(typed), str(meant), "--final"]) == 2
    assert f"RUN_A: '{typed}' does not exist (did you mean '{meant}'?)" in capsys.readouterr().err


def test_a_mistyped_folder_higher_up_is_found_part_by_part(tmp_path, capsys):
    (tmp_path / "results" / "quick").mkdir(parents=True)
    assert main(["report", str(tmp_path / "reslts" / "quick")]) == 2
    assert f"(did you mean '{tmp_path / 'results' / 'quick'}'?)" in capsys.readouterr().err


def test_a_missing_folder_like_no_other_is_named_as_missing_without_a_guess(tmp_path, capsys):
    (tmp_path / "results" / "quick").mkdir(parents=True)
    missing = tmp_path / "results" / "paper-3m-jax-sweep"
    assert main(["compare", str(tmp_path / "results" / "quick"), str(missing)]) == 2
    err = capsys.readouterr().err
    assert f"RUN_B: '{missing}' does not exist; give a run directory" in err and "did you mean" not in err


def test_a_mistyped_config_file_is_named_with_the_nearest_config(monkeypatch, capsys):
    monkeypatch.chdir(ROOT)
    assert main(["benchmark", "--config", "configs/quik.yaml"]) == 2
    assert "config file 'configs/quik.yaml' does not exist (did you mean 'configs/quick.yaml'?)" in (
        capsys.readouterr().err
    )


ROW = {
    "mean_a": 19.3,
    "mean_b": -19.9,
    "mean_difference": -39.19,
    "ci_low": -52.68,
    "ci_high": -30.85,
    "adjusted_p": 0.0004,
    "verdict": "reversed",
    "runs_a": 3,
    "runs_b": 5,
    "n": 500,
    "probability_b_above_a": 0.0,
    "probability_ci_low": 0.0,
    "probability_ci_high": 0.0,
}


def test_compare_prints_its_agents_as_a_table_whose_columns_line_up():
    rows = [{**ROW, "agent": "ppobc:mylearner"}, {**ROW, "agent": "bc", "mean_a": 7.5, "verdict": "holds"}]
    lines = _aligned(*_agents_table(rows), words=(0, 6)).splitlines()
    assert lines[0].split("  ")[0].strip() == "agent" and len(lines) == 3
    # Every number column ends where its header ends.
    for header in ("mean a", "b - a", "Holm p", "seeds"):
        end = lines[0].index(header) + len(header)
        assert all(line[end - 1] != " " and line[end : end + 2] == "  " for line in lines[1:]), header
    assert "  3, 5  " in lines[1] and lines[1].startswith("ppobc:mylearner  ")


def test_compare_on_a_results_folder_prints_a_header_and_a_row_per_agent(monkeypatch, capsys):
    monkeypatch.chdir(ROOT)
    assert main(["compare", "results/quick", "results/quick", "--agents", "bc", "--final"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[1].split()[:3] == ["agent", "mean", "a"] and lines[2].split()[0] == "bc" and len(lines) == 3


def test_the_report_header_counts_the_runs_of_each_learner():
    quick = load_config([str(ROOT / "configs" / "quick.yaml")])
    config = dataclasses.replace(quick, learners={"bc": 5, "ppobc": 5, "dqn": 3})
    assert runs_per_learner(config) == "5 (bc, ppobc), 3 (dqn)"
