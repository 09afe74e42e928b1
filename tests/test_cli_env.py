"""`evodemo env rollout` and `evodemo env plot`, and one-line errors for bad arguments."""

import subprocess
import sys

import numpy as np
import pytest

from orchestrator.cli import main
from workloads.baselines import make_baseline
from workloads.evaluation import figures
from workloads.evaluation.episodes import play


def test_rollout_prints_a_table_of_steps_and_the_return(capsys):
    assert main(["env", "rollout", "--seed", "7", "--policy", "rule-based", "--steps", "12"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0] == "scenario 7, policy rule-based, 12 steps"
    rows = out[2:-1]
    assert len(rows) == 12 and rows[0].split()[0] == "1" and rows[-1].split()[0] == "12"
    assert out[-1].startswith("return ")
    assert float(out[-1].split()[1]) == pytest.approx(sum(float(r.split()[6]) for r in rows), abs=0.01)


def test_plot_draws_the_episode_of_the_policy_and_writes_an_image(tmp_path, capsys, monkeypatch):
    drawn = []
    real = figures.save_figure_as
    monkeypatch.setattr(figures, "save_figure_as", lambda figure, path: drawn.append(figure) or real(figure, path))
    target = tmp_path / "episode.png"
    assert main(["env", "plot", "--seed", "7", "--policy", "random", "-o", str(target)]) == 0
    (figure,) = drawn
    episode = play(make_baseline("random", 0), 7)
    np.testing.assert_array_equal(figure.axes[1].lines[0].get_ydata(), episode.actions)  # the sensor-mode panel
    assert figure.get_suptitle().startswith(f"scenario 7, random  return {episode.episode_return:.2f}")
    assert capsys.readouterr().out == f"wrote {target} (return {episode.episode_return:.2f})\n"
    assert target.read_bytes()[:4] == b"\x89PNG"


@pytest.mark.parametrize(
    "argv, expected",
    [
        (["env", "rollout"], "required: --seed"),
        (["env", "rollout", "--seed", "x"], "expected a whole number, got 'x'"),
        (["env", "rollout", "--seed", "-3"], "expected a non-negative number, got -3"),
        (["env", "rollout", "--seed", "1", "--steps", "0"], "at least 1"),
        (["env", "rollout", "--seed", "1", "--policy", "greedy"], "invalid choice: 'greedy'"),
        (["env", "fly"], "invalid choice: 'fly'"),
        (["teleport"], "invalid choice: 'teleport'"),
        (["env", "plot", "--seed", "1", "-o", "/nonexistent-dir/x.png"], "cannot write '/nonexistent-dir/x.png'"),
    ],
)
def test_bad_arguments_give_one_line_and_a_non_zero_exit(argv, expected, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert expected in err
    assert len(err.strip().splitlines()) == 1


@pytest.mark.slow
def test_console_script_reports_errors_without_a_traceback():
    result = subprocess.run(
        [sys.executable, "-m", "orchestrator.cli", "env", "rollout", "--seed", "a-b"], capture_output=True, text=True
    )
    assert result.returncode == 2
    assert "Traceback" not in result.stderr
    assert result.stderr.startswith("error: evodemo env rollout: argument --seed")
