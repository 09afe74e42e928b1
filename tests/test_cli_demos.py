"""`evodemo demos ...` and `evodemo search ...` from the command line."""

import json
import shutil

import pandas as pd
import pyarrow.parquet as pq
import pytest

from orchestrator.cli import main
from workloads.evaluation import figures


@pytest.fixture(scope="module")
def store(tmp_path_factory):
    location = str(tmp_path_factory.mktemp("cli") / "demos")
    code = main(
        [
            "demos",
            "generate",
            "--config",
            "configs/quick.yaml",
            "--seeds",
            "10108-10110",
            "--store",
            location,
            "--no-ray",
        ]
    )
    assert code == 0
    return location


def test_generate_reports_what_it_did_and_a_rerun_skips(store, capsys, tmp_path):
    copy = str(tmp_path / "demos")  # this test adds a seed: the shared store stays as it is
    shutil.copytree(store, copy)
    args = ["demos", "generate", "--config", "configs/quick.yaml", "--seeds", "10108-10111", "--store", copy]
    assert main([*args, "--no-ray"]) == 0
    out = capsys.readouterr().out
    assert out.startswith("4 seeds requested: 3 already stored, 1 written now (1 accepted), 0 failed")


def test_summary_counts_seeds_and_acceptance(store, capsys):
    assert main(["demos", "summary", "--store", store, "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["seeds_tried"] == 3 and summary["acceptance_rate"] == summary["seeds_accepted"] / 3
    assert summary["mean_ga_return"] > summary["mean_rule_based_return"] > summary["mean_random_return"]


def test_query_filters_and_exports(store, capsys, tmp_path):
    assert main(["demos", "query", "--store", store, "--seeds", "10109", "--format", "csv"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert lines[0].startswith("seed,ga_return") and len(lines) == 2 and lines[1].startswith("10109,")
    target = tmp_path / "t.parquet"
    assert (
        main(
            [
                "demos",
                "query",
                "--store",
                store,
                "--table",
                "transitions",
                "--seeds",
                "10108,10110",
                "--format",
                "parquet",
                "-o",
                str(target),
            ]
        )
        == 0
    )
    table = pq.read_table(target)
    assert table.num_rows == 200 and set(table["seed"].to_pylist()) == {10108, 10110}
    assert main(["demos", "query", "--store", store, "--min-margin", "1000"]) == 0
    assert "Empty DataFrame" in capsys.readouterr().out


def test_query_writes_the_episodes_it_selects_as_csv_to_the_output_file(store, capsys, tmp_path):
    stored = pq.read_table(f"{store}/episodes").to_pandas().sort_values("seed")
    threshold = stored["margin"].median()  # some seeds above it, some below
    target = tmp_path / "episodes.csv"
    argv = ["demos", "query", "--store", store, "--min-margin", str(threshold), "--format", "csv", "-o", str(target)]
    assert main(argv) == 0
    written = pd.read_csv(target)
    selected = stored[stored["margin"] >= threshold]
    assert 0 < len(selected) < len(stored)
    assert list(written.columns) == ["seed", "ga_return", "rule_based_return", "random_return", "margin", "accepted"]
    pd.testing.assert_frame_equal(written, selected[written.columns].reset_index(drop=True), check_dtype=False)
    assert capsys.readouterr().out == f"wrote {len(selected)} rows to {target}\n"


@pytest.mark.parametrize(
    "argv, message",
    [
        (["demos", "generate", "--config", "configs/quick.yaml", "--seeds", "10-5"], "ends before it starts"),
        (["demos", "generate", "--config", "configs/quick.yaml", "--seeds", "a-b"], "'a-b' is not a seed"),
        (["demos", "generate", "--config", "configs/nope.yaml"], "does not exist"),
        (["demos", "summary", "--store", "/nonexistent/store"], "generate demonstrations first"),
        (["demos", "query", "--store", "STORE", "--columns", "seed,colour"], "unknown episodes column"),
        (["demos", "query", "--store", "STORE", "--format", "parquet"], "needs -o FILE"),
        (["search", "exhaustive", "--seed", "1", "--steps", "40"], "at most 30"),
    ],
)
def test_bad_demo_commands_give_one_line(argv, message, store, capsys):
    argv = [store if a == "STORE" else a for a in argv]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1


def test_search_exhaustive_prints_the_optimum(capsys):
    assert main(["search", "exhaustive", "--seed", "3", "--steps", "12"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0].startswith("exhaustive optimum, scenario 3, 12 steps: return")
    assert len(out[1].removeprefix("sequence: ")) == 12


def test_search_ga_prints_the_best_and_plots_fitness(tmp_path, capsys, monkeypatch):
    drawn = []
    real = figures.save_figure_as
    monkeypatch.setattr(figures, "save_figure_as", lambda figure, path: drawn.append(figure) or real(figure, path))
    target = tmp_path / "fitness.png"
    assert main(["search", "ga", "--seed", "3", "--config", "configs/quick.yaml", "--plot", str(target)]) == 0
    out = capsys.readouterr().out
    assert "GA best, scenario 3, 100 steps: return" in out and "2600 evaluations" in out
    best = float(out.splitlines()[0].rsplit(" ", 1)[1])
    ((ax,),) = [figure.axes for figure in drawn]
    maximum = ax.lines[0]
    assert len(maximum.get_ydata()) == 26 and max(maximum.get_ydata()) == pytest.approx(best, abs=0.005)
    assert ax.get_title() == "GA on scenario 3" and ax.get_xlabel() == "generation"
    assert target.read_bytes()[:4] == b"\x89PNG"
