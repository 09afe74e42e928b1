"""The code of the README and of every page of the documentation site (docs/**/*.md) as a user
would paste it. A block is run unless an HTML comment right before it, `<!-- not run: REASON -->`,
says why not (it installs, trains for minutes, needs a cluster or a bucket, or starts a server):

- the Python blocks of a page run in order in one namespace, in a directory whose
  runs/paper/demos is a small store (where the pages say the paper's store is);
- every line of a shell block is an `evodemo` command cheap enough to run here (RUNNABLE), and
  runs;
- a YAML block is a config fragment: it passes the config's JSON Schema and loads over
  configs/quick.yaml.
"""

from __future__ import annotations

import re
import shlex
import shutil
from dataclasses import dataclass
from pathlib import Path

import pytest
import yaml

from orchestrator.cli import main

ROOT = Path(__file__).resolve().parent.parent
README = ROOT / "README.md"
DOCUMENTS = [README, *sorted((ROOT / "docs").rglob("*.md"))]
LANGUAGES = ("python", "bash", "yaml", "text")
"""Fence languages the pages may use; `text` is output or a usage line, not code."""
RUNNABLE = re.compile(
    r"^evodemo (demos (query|summary|verify|compact|export)|env (rollout|plot)|search (exhaustive|ga)|config schema)\b"
)
"""Shell commands that read the small store or play one scenario: each takes at most seconds."""
NOT_RUN = re.compile(r"<!-- not run: (?P<reason>.+?) -->\s*$")
FENCE = re.compile(r"^```(?P<language>\S*)\n(?P<code>.*?)^```[ \t]*$", flags=re.S | re.M)


@dataclass(frozen=True)
class Block:
    """One fenced code block of a page, and the reason it is not run (None: it is run)."""

    document: Path
    line: int
    language: str
    code: str
    not_run: str | None

    @property
    def where(self) -> str:
        return f"{self.document.relative_to(ROOT)}:{self.line}"


def blocks_of(document: Path) -> list[Block]:
    text = document.read_text()
    found = []
    for fence in FENCE.finditer(text):
        before = text[: fence.start()].rstrip().splitlines()
        marker = NOT_RUN.match(before[-1].strip()) if before else None
        line = text.count("\n", 0, fence.start()) + 1
        reason = marker["reason"] if marker else None
        found.append(Block(document, line, fence["language"], fence["code"], reason))
    return found


BLOCKS = [block for document in DOCUMENTS for block in blocks_of(document)]


def run_blocks(language: str) -> list[Block]:
    return [block for block in BLOCKS if block.language == language and block.not_run is None]


def commands_of(block: Block) -> list[str]:
    """The command lines of a shell block, continuation lines joined, comments left out."""
    lines = (line.strip() for line in block.code.replace("\\\n", " ").splitlines())
    return [line for line in lines if line and not line.startswith("#")]


COMMANDS = [(block, command) for block in run_blocks("bash") for command in commands_of(block)]
PYTHON_PAGES = sorted({block.document for block in run_blocks("python")})
RAY_PAGES = [page for page in PYTHON_PAGES if any("ray." in b.code for b in run_blocks("python") if b.document == page)]
PLAIN_PAGES = [page for page in PYTHON_PAGES if page not in RAY_PAGES]


def page_id(page: Path) -> str:
    return str(page.relative_to(ROOT))


@pytest.fixture
def user_directory(tmp_path, tiny_bc_run, monkeypatch):
    """A working directory whose runs/paper/demos is a small store, with Minari writing here."""
    shutil.copytree(tiny_bc_run / "demos", tmp_path / "runs" / "paper" / "demos")
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "minari"))
    return tmp_path


def test_the_pages_have_python_blocks_shell_commands_and_configs_to_run():
    assert len(run_blocks("python")) >= 5
    assert len(COMMANDS) >= 8
    assert len(run_blocks("yaml")) >= 3


def test_every_code_block_of_the_site_is_run_or_says_why_not():
    for block in BLOCKS:
        assert block.language in LANGUAGES, f"{block.where}: a ```{block.language} block; use one of {LANGUAGES}"
        if block.language == "bash" and block.not_run is None:
            for command in commands_of(block):
                assert RUNNABLE.match(command), (
                    f"{block.where}: `{command}` is not a command the tests can run; put "
                    "`<!-- not run: why -->` on the line before the block, or keep it to cheap evodemo commands"
                )


def _run_page(page: Path) -> None:
    namespace: dict = {"__name__": "__main__"}  # as in a script or a notebook
    for block in (b for b in run_blocks("python") if b.document == page):
        try:
            exec(compile(block.code, block.where, "exec"), namespace)
        except Exception as error:  # named, so that a broken block is found at once
            raise AssertionError(f"python block at {block.where} fails: {type(error).__name__}: {error}") from error


@pytest.mark.parametrize("page", PLAIN_PAGES, ids=page_id)
def test_every_python_block_of_a_page_runs(page, user_directory):
    _run_page(page)


@pytest.mark.parametrize("page", RAY_PAGES, ids=page_id)
def test_every_python_block_of_a_page_that_uses_ray_runs(page, user_directory, ray_local):
    _run_page(page)


@pytest.mark.parametrize(("block", "command"), COMMANDS, ids=[f"{b.where} {c}" for b, c in COMMANDS])
def test_every_shell_command_of_the_site_runs(block, command, user_directory, capsys):
    argv = shlex.split(command)[1:]
    if argv[:2] == ["demos", "export"] and "--minari-root" not in argv:
        argv += ["--minari-root", str(user_directory / "minari")]
    assert main(argv) == 0, f"{block.where}: {command}"
    if argv[:2] == ["demos", "query"] and "-o" in argv:  # the file holds what the command prints without -o
        at = argv.index("-o")
        capsys.readouterr()
        assert main(argv[:at] + argv[at + 2 :]) == 0
        assert (user_directory / argv[at + 1]).read_text() + "\n" == capsys.readouterr().out, command


@pytest.mark.parametrize("block", run_blocks("yaml"), ids=lambda block: block.where)
def test_every_config_block_of_the_site_is_a_config_the_loader_takes(block, tmp_path):
    import jsonschema

    from orchestrator.config import load_config
    from orchestrator.config_schema import config_schema

    fragment = yaml.safe_load(block.code) or {}
    jsonschema.Draft7Validator(config_schema()).validate(fragment)
    (tmp_path / "fragment.yaml").write_text(block.code)
    load_config([str(ROOT / "configs" / "quick.yaml"), str(tmp_path / "fragment.yaml")])


def test_ci_runs_exactly_the_readme_s_test_command():
    test_install = 'pip install torch==2.13.0 && pip install -e ".[test]"'
    (command,) = [line for line in README.read_text().splitlines() if line.startswith(test_install)]
    ci = (README.parent / ".ci" / "run").read_text().strip().splitlines()
    assert ci[-1] == command
