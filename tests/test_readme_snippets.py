"""The README's code as a user would paste it: every Python block runs, in order, against a
small store laid out where the README says (runs/paper/demos), and every `evodemo demos`
command of its shell blocks that reads or exports a store runs too."""

import re
import shlex
import shutil
from pathlib import Path

import pytest

from orchestrator.cli import main

README = Path(__file__).resolve().parent.parent / "README.md"
# Shell commands that need a cluster, a long study or an install are shown, not run here.
RUNNABLE = re.compile(r"^evodemo demos (query|summary|verify|compact|export)\b")


def blocks(language: str) -> list[str]:
    return re.findall(rf"```{language}\n(.*?)```", README.read_text(), flags=re.S)


def commands() -> list[str]:
    lines = (line.strip() for block in blocks("bash") for line in block.replace("\\\n", " ").splitlines())
    return [line for line in lines if RUNNABLE.match(line)]


@pytest.fixture
def user_directory(tmp_path, tiny_bc_run, monkeypatch):
    """A working directory whose runs/paper/demos is a small store, with Minari writing here."""
    shutil.copytree(tiny_bc_run / "demos", tmp_path / "runs" / "paper" / "demos")
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "minari"))
    return tmp_path


def test_the_readme_has_python_blocks_and_store_commands_to_run():
    assert len(blocks("python")) >= 3
    assert len(commands()) >= 2


def test_every_python_block_of_the_readme_runs(user_directory, ray_local):
    namespace: dict = {}
    for number, code in enumerate(blocks("python")):
        try:
            exec(compile(code, f"README.md python block {number}", "exec"), namespace)
        except Exception as error:  # named, so that a broken block is found at once
            raise AssertionError(f"README python block {number} fails: {type(error).__name__}: {error}") from error


@pytest.mark.parametrize("command", commands())
def test_every_store_command_of_the_readme_runs(command, user_directory, capsys):
    argv = shlex.split(command)[1:]
    if argv[:2] == ["demos", "export"] and "--minari-root" not in argv:
        argv += ["--minari-root", str(user_directory / "minari")]
    assert main(argv) == 0, command
    if "-o" in argv:  # the file it names holds what the same command prints without -o
        at = argv.index("-o")
        capsys.readouterr()
        assert main(argv[:at] + argv[at + 2 :]) == 0
        assert (user_directory / argv[at + 1]).read_text() + "\n" == capsys.readouterr().out, command


def test_ci_runs_exactly_the_readme_s_test_command():
    test_install = 'pip install torch==2.13.0 && pip install -e ".[test]"'
    (command,) = [line for line in README.read_text().splitlines() if line.startswith(test_install)]
    ci = (README.parent / ".ci" / "run").read_text().strip().splitlines()
    assert ci[-1] == command
