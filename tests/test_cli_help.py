"""The command line's help: it answers at once (it imports no heavy library), and each
subcommand's help says what the command does, with an example."""

import argparse
import contextlib
import json
import subprocess
import sys
from pathlib import Path

from orchestrator.cli import _tune_targets, build_parser, command_paths, main

ROOT = Path(__file__).resolve().parent.parent

# Libraries that take a second or more to import between them; `evodemo --help` needs none.
HEAVY = ("torch", "jax", "stable_baselines3", "ray", "numba", "pyarrow", "pandas", "scipy", "matplotlib")


def subparsers(parser, prefix=()):
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                yield (*prefix, name), sub
                yield from subparsers(sub, (*prefix, name))


def test_the_help_of_every_command_imports_no_heavy_library():
    probe = f"""
import contextlib, io, json, sys
from orchestrator.cli import main
for path in {[list(p) for p in command_paths(build_parser())]!r}:
    with contextlib.redirect_stdout(io.StringIO()), contextlib.suppress(SystemExit):
        main([*path, "--help"])
print(json.dumps(sorted(name for name in {HEAVY!r} if name in sys.modules)))
"""
    # A fresh interpreter: this test process has imported them already.
    done = subprocess.run([sys.executable, "-c", probe], cwd=ROOT, capture_output=True, text=True, check=True)
    assert json.loads(done.stdout.splitlines()[-1]) == []


def test_the_tune_targets_of_the_help_are_the_ones_tuning_studies():
    from orchestrator.tuning import targets

    assert _tune_targets() == targets()


def test_every_subcommand_help_has_a_description_and_an_example_of_itself():
    for path, parser in subparsers(build_parser()):
        assert parser.description and len(parser.description) > 40, path
        example = parser.epilog.removeprefix("example:\n").strip()
        assert parser.epilog.startswith("example:\n") and example.split()[: len(path) + 1] == ["evodemo", *path], path


def test_every_example_of_the_help_parses_as_a_command():
    for path, parser in subparsers(build_parser()):
        argv = parser.epilog.removeprefix("example:\n").split()[1:]
        assert build_parser().parse_args(argv).command == path[0], path


def test_an_example_keeps_its_line_in_a_narrow_terminal(monkeypatch, capsys):
    monkeypatch.setenv("COLUMNS", "60")
    with contextlib.suppress(SystemExit):
        main(["compare", "--help"])
    example = build_parser()._subparsers._group_actions[0].choices["compare"].epilog.splitlines()[1].strip()
    assert f"  {example}\n" in capsys.readouterr().out


def test_compare_s_folders_say_that_a_results_folder_is_accepted():
    compare = build_parser()._subparsers._group_actions[0].choices["compare"]
    helps = {action.dest: action.help for action in compare._actions}
    assert "results folder" in helps["run_a"] and "results folder" in helps["run_b"]
