"""The documentation site: it builds with MkDocs' strict checks (a broken link, a missing anchor
or a page left out of the navigation fails), its reference pages are what the code generates
now, and its study tables sit between markers that a generator can replace."""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest

from envs.settings import at_least
from orchestrator import docs_reference
from orchestrator.cli import build_parser
from orchestrator.config_schema import config_schema
from orchestrator.store.schema import TABLE_SCHEMAS
from workloads.learners import registry

ROOT = Path(__file__).resolve().parent.parent
DOCS = ROOT / "docs"
README = ROOT / "README.md"
PAGES = sorted(DOCS.rglob("*.md"))
IMAGE = re.compile(r"!\[[^\]]*\]\(([^)\s]+)\)")
TABLE_START = re.compile(r"^<!-- table: (?P<name>[\w-]+) -->$")


def build_site(project: Path, site: Path) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "mkdocs", "build", "--strict", "--config-file", str(project / "mkdocs.yml")]
        + ["--site-dir", str(site)],
        capture_output=True,
        text=True,
        env={**os.environ, "NO_MKDOCS_2_WARNING": "1"},
        timeout=300,
    )


@pytest.fixture(scope="module")
def site(tmp_path_factory) -> Path:
    site = tmp_path_factory.mktemp("site")
    built = build_site(ROOT, site)
    assert built.returncode == 0, built.stdout + built.stderr
    return site


@pytest.mark.slow
def test_the_site_builds_with_strict_checks_and_every_page_in_the_navigation(site):
    for page in PAGES:
        relative = page.relative_to(DOCS).with_suffix("")
        directory = relative.parent if relative.name == "index" else relative
        assert (site / directory / "index.html").is_file(), f"{page.relative_to(ROOT)} was not built"


@pytest.mark.slow
def test_the_site_s_search_index_holds_every_page(site):
    index = json.loads((site / "search" / "search_index.json").read_text())
    locations = {doc["location"].split("#")[0] for doc in index["docs"]}
    assert "reference/config/" in locations and "results/question-1/" in locations
    assert len({loc for loc in locations if loc}) >= len(PAGES) - 1  # the home page's location is ''
    assert any("learning_starts" in doc["text"] for doc in index["docs"])


@pytest.mark.slow
def test_every_figure_of_the_built_site_is_in_it(site):
    shown = 0
    for html in site.rglob("*.html"):
        for source in re.findall(r'<img[^>]+src="([^"]+)"', html.read_text()):
            if source.startswith(("http:", "https:", "data:")):
                continue
            assert (html.parent / source).resolve().is_file(), f"{html.relative_to(site)} shows a missing {source}"
            shown += 1
    assert shown == sum(len(IMAGE.findall(page.read_text())) for page in PAGES) > 10


@pytest.mark.slow
def test_no_page_of_the_built_site_loads_anything_from_another_host(site):
    """Fonts, scripts, styles and figures come with the site (read offline, on a closed
    network); links to other hosts are fine, loading from them is not."""
    loads = re.compile(r'<(?:link|script|img|iframe)\b[^>]*\b(?:href|src)="((?:https?:)?//[^"]+)"')
    for html in site.rglob("*.html"):
        remote = [url for url in loads.findall(html.read_text()) if "127.0.0.1" not in url]
        assert not remote, f"{html.relative_to(site)} loads {remote[0]}"


@pytest.mark.slow
def test_a_broken_link_or_a_missing_anchor_fails_the_build(tmp_path):
    shutil.copytree(DOCS, tmp_path / "docs")
    shutil.copy(ROOT / "mkdocs.yml", tmp_path / "mkdocs.yml")
    with (tmp_path / "docs" / "index.md").open("a") as page:
        page.write("\n[gone](no-such-page.md) and [nowhere](concepts/plant.md#no-such-heading)\n")
    built = build_site(tmp_path, tmp_path / "site")
    assert built.returncode != 0
    assert "no-such-page.md" in built.stderr and "no-such-heading" in built.stderr


def test_every_figure_the_readme_and_the_pages_show_is_a_file():
    for document in [README, *PAGES]:
        for target in IMAGE.findall(document.read_text()):
            assert (document.parent / target).resolve().is_file(), f"{document.relative_to(ROOT)} shows {target}"


def test_the_committed_reference_is_what_the_generator_writes_now():
    stale = docs_reference.stale_pages()
    assert not stale, f"docs/reference/{', '.join(stale)} differ from the code: run `{docs_reference.REGENERATE}`"


def test_the_check_command_names_a_page_that_differs_from_the_code(tmp_path, capsys):
    assert docs_reference.main(["--out", str(tmp_path)]) == 0
    assert docs_reference.main(["--check", "--out", str(tmp_path)]) == 0
    (tmp_path / "config.md").write_text("edited by hand\n")
    capsys.readouterr()
    assert docs_reference.main(["--check", "--out", str(tmp_path)]) == 1
    assert "config.md differs from the code" in capsys.readouterr().err


def _leaf_commands(parser: argparse.ArgumentParser, path: tuple[str, ...] = ("evodemo",)):
    actions = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    if not actions:
        yield path, parser
        return
    for name, sub in actions[0].choices.items():
        yield from _leaf_commands(sub, (*path, name))


def test_the_command_line_reference_has_every_command_and_option():
    page = docs_reference.cli_page()
    for path, parser in _leaf_commands(build_parser()):
        section = page.split(f"## {' '.join(path)}\n", 1)[1].split("\n## ", 1)[0]
        for action in parser._actions:
            for option in action.option_strings:
                if option not in ("-h", "--help"):
                    assert f"`{option}`" in section, f"{' '.join(path)} {option}"


def _fields(schema: dict, path: str = ""):
    for name, field in schema.get("properties", {}).items():
        full = f"{path}.{name}" if path else name
        if "properties" in field:
            yield from _fields(field, full)
        else:
            yield full, field


def test_the_config_reference_has_every_field_with_its_docstring_default_and_bounds():
    page = docs_reference.config_page()
    fields = dict(_fields(config_schema()))
    assert "train.dqn.learning_starts" in fields and len(fields) > 80
    for path, field in fields.items():
        (row,) = [line for line in page.splitlines() if line.startswith(f"| `{path}` |")]
        assert docs_reference._cell(field["description"]) in row, path
        if "minimum" in field:
            assert f"≥ {field['minimum']:,}" in row, path


def test_every_config_field_has_a_docstring():
    undocumented = [path for path, field in _fields(config_schema()) if not field.get("description")]
    assert not undocumented, f"give these settings fields a docstring under them: {undocumented}"


@dataclass(frozen=True)
class WarmthSettings:
    """A learner of this test only."""

    warmth: int = 3
    """How warm the test learner starts."""

    def __post_init__(self) -> None:
        at_least(self, 1, "warmth")


def test_a_new_settings_field_documents_itself_in_the_config_reference():
    spec = registry.LearnerSpec(
        name="warm_start",
        train="tests.nowhere:train",
        summary="a learner of this test",
        settings=(("warm_start", WarmthSettings),),
        artifact=registry.POLICY_STATE,
    )
    with registry.registered(spec):
        page = docs_reference.config_page()
    assert "| `train.warm_start.warmth` | integer | `3` | ≥ 1 | How warm the test learner starts. |" in page
    assert "warm_start" not in docs_reference.config_page()


def test_a_store_column_without_a_description_is_refused(monkeypatch):
    import pyarrow as pa

    tables = dict(TABLE_SCHEMAS, episodes=TABLE_SCHEMAS["episodes"].append(pa.field("mood", pa.string())))
    monkeypatch.setattr(docs_reference, "TABLE_SCHEMAS", tables)
    with pytest.raises(ValueError, match="episodes: no description of column"):
        docs_reference.store_page()


def test_the_store_reference_has_every_column_with_its_arrow_type():
    page = docs_reference.store_page()
    for schema in TABLE_SCHEMAS.values():
        for field in schema:
            assert f"| `{field.name}` | `{field.type}` |" in page


def marked_tables(document: Path) -> dict[str, str]:
    """{name: the table between `<!-- table: name -->` and `<!-- /table -->`} of a page; fails
    on a marker left open, a name used twice or anything but a table between the markers."""
    tables, name, rows = {}, None, []
    for number, line in enumerate(document.read_text().splitlines(), 1):
        start = TABLE_START.match(line)
        if start:
            assert name is None, f"{document.relative_to(ROOT)}:{number}: table {name} is not closed"
            name, rows = start["name"], []
        elif line == "<!-- /table -->":
            assert name is not None, f"{document.relative_to(ROOT)}:{number}: a close without a table marker"
            assert name not in tables, f"{document.relative_to(ROOT)}: table {name} twice"
            assert len(rows) >= 3, f"{document.relative_to(ROOT)}: table {name} has no rows"
            tables[name], name = "\n".join(rows), None
        elif name is not None:
            assert line.startswith("|"), f"{document.relative_to(ROOT)}:{number}: not a table row in {name}"
            rows.append(line)
    assert name is None, f"{document.relative_to(ROOT)}: table {name} is not closed"
    return tables


def test_every_study_table_sits_between_named_markers():
    names = {}
    for document in [README, *PAGES]:
        for name in marked_tables(document):
            names.setdefault(name, []).append(document.relative_to(ROOT))
    for question in range(1, 6):
        assert f"question-{question}" in names, question
    assert [path for path in names["question-1"]] == [Path("README.md"), Path("docs/results/question-1.md")]


def test_the_readme_s_headline_table_is_question_1_s_of_the_results_page():
    assert marked_tables(README)["question-1"] == marked_tables(DOCS / "results" / "question-1.md")["question-1"]


def test_the_readme_is_a_front_page():
    text = README.read_text()
    assert len(text.splitlines()) <= 150
    for link in re.findall(r"\]\((docs/[^)#]+)", text):
        assert (ROOT / link).exists(), link
