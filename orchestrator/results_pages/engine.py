"""The generic part of the results pages: the results folders a page is built from
(`Studies`), what a table or figure declares (`PageTable`, `PageFigure`), the pages found by
their markers, and building, checking and refreshing the tables and drawing the figures.

Nothing here names a study, a learner or a page: the declaration modules beside this one
(one per question or page) say which tables and figures there are and what they read.
"""

from __future__ import annotations

import json
import re
import shutil
import tempfile
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path

from orchestrator.comparison import compare_runs
from orchestrator.config import ExperimentConfig
from orchestrator.errors import UserError
from orchestrator.report import build_report
from orchestrator.run_dir import RunDir
from workloads.run_layout import CONFIG_FILE, EXPORT_FILE, METRICS_FILE, MODELS_DIR, SUMMARY_FILE, run_key, run_path

ROOT = Path(__file__).resolve().parent.parent.parent
PAGE_GLOBS = ("README.md", "docs/**/*.md")
"""Where pages may hold generated tables, relative to the repository: a page is any of these
files with a table marker in it."""
FIGURES_OUT = "docs/figures"
MARKER = re.compile(r"(<!-- table: (?P<name>[\w-]+) -->\n)(?P<body>.*?)(<!-- /table -->)", flags=re.S)

Rows = tuple[list[str], list[list[str]]]


class Studies:
    """The results folders under one directory, each reported once (in a temporary copy, so
    that nothing is written into results/) and compared on demand."""

    def __init__(self, results: str | Path, figures: bool = True) -> None:
        self.results = Path(results)
        self.figures = figures
        """False: reports without figures, when only page tables are wanted."""
        self._scratch = Path(tempfile.mkdtemp(prefix="evodemo-results-"))
        self._reported: dict[str, Path] = {}
        self._compared: dict[str, dict] = {}

    def has(self, name: str) -> bool:
        folder = self.results / name
        return (folder / EXPORT_FILE).is_file() or any(folder.glob("teachers-T*.json"))

    def folder(self, name: str) -> Path:
        return self.results / name

    def unfinished(self, name: str, learners: tuple[str, ...] | None = None) -> list[str]:
        """The runs `name`'s config plans (of `learners` only, when given) that its folder holds
        no finished run of (their run_key), e.g. a study exported while its last learners still
        train."""
        models = self.folder(name) / MODELS_DIR
        if not self.folder(name).joinpath(CONFIG_FILE).is_file():  # a GA study's: no runs to wait for
            return []
        return [
            run_key(learner, k)
            for learner, runs in self.config(name).run_plan().items()
            if learners is None or learner in learners
            for k in range(runs)
            if not (run_path(models, learner, k) / METRICS_FILE).is_file()
        ]

    def config(self, name: str) -> ExperimentConfig:
        return RunDir.named(self.folder(name)).config()

    def reported(self, name: str) -> Path:
        """A copy of the folder with its report built (report.md, summary.json, figures/)."""
        if name not in self._reported:
            copy = self._scratch / name
            shutil.copytree(self.folder(name), copy)
            build_report(copy, self.config(name), draw_figures=self.figures)
            self._reported[name] = copy
        return self._reported[name]

    def summary(self, name: str) -> dict:
        return json.loads((self.reported(name) / SUMMARY_FILE).read_text())

    def compare(self, a: str, b: str, agents: list[str], **options) -> dict:
        """compare_runs of two folders, once per question asked (a table and its figures ask alike)."""
        key = repr((a, b, list(agents), sorted(options.items())))
        if key not in self._compared:
            self._compared[key] = compare_runs(self.folder(a), self.folder(b), agents, **options)
        return self._compared[key]

    def close(self) -> None:
        shutil.rmtree(self._scratch, ignore_errors=True)


@dataclass(frozen=True)
class PageTable:
    """A table a page may hold, as its question's module declares it."""

    name: str
    """The NAME of its markers, `<!-- table: NAME -->`, unique over every declaration module."""
    needs: tuple[str, ...]
    """The results folders (results/<name>/) it is built from."""
    source: str
    """Where its numbers come from, for people."""
    build: Callable[[Studies], Rows]
    partial: bool = False
    """Built from its folders also while their studies are unfinished (it names its runs);
    otherwise it waits until every run their configs plan is there."""
    learners: tuple[str, ...] | None = None
    """The learners it reads, when it waits only for their runs (a compare of those agents is
    one Holm family of its own); None: every learner (a report's family holds them all)."""


@dataclass(frozen=True)
class PageFigure:
    """A figure of docs/figures/ that results folders rebuild, as its question's module declares it."""

    file: str
    """Its name in docs/figures/."""
    needs: tuple[str, ...]
    """As PageTable.needs."""
    source: str
    """As PageTable.source."""
    draw: Callable[[Studies, Path], None]
    """Writes the figure at the path given."""
    partial: bool = False
    """As PageTable.partial."""
    learners: tuple[str, ...] | None = None
    """As PageTable.learners."""


@dataclass
class PagesOutcome:
    """What building, checking or refreshing the pages did."""

    written: list[str] = field(default_factory=list)
    skipped: list[tuple[str, str]] = field(default_factory=list)
    """(table or figure, the results folders it needs that are not there)."""
    differing: list[str] = field(default_factory=list)
    """page: table whose text differs from what the folders give."""


def markdown_table(rows: Rows) -> str:
    """(header, rows) as the Markdown a page holds between its markers."""
    header, body = rows
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    return "\n".join(lines + ["| " + " | ".join(str(cell) for cell in row) + " |" for row in body]) + "\n"


def pages(root: Path = ROOT) -> list[str]:
    """The pages (relative to `root`, README first, then docs/ in path order) that hold at
    least one table marker."""
    found = []
    for pattern in PAGE_GLOBS:
        for path in sorted(root.glob(pattern)):
            if path.is_file() and MARKER.search(path.read_text()):
                found.append(path.relative_to(root).as_posix())
    return found


def page_markers(root: Path = ROOT) -> list[tuple[str, str]]:
    """(page, table name) of every table marker on the pages."""
    return [(page, m["name"]) for page in pages(root) for m in MARKER.finditer((root / page).read_text())]


def missing(
    studies: Studies, needs: tuple[str, ...], partial: bool = False, learners: tuple[str, ...] | None = None
) -> str | None:
    """What of `needs` is not there yet: folders, or (unless `partial`) runs of their plans (of
    `learners` only, when given)."""
    absent = [f"results/{name}/" for name in needs if not studies.has(name)]
    if not absent and not partial:
        for name in needs:
            unfinished = studies.unfinished(name, learners)
            if unfinished:
                shown = ", ".join(unfinished[:3]) + (f" and {len(unfinished) - 3} more" if len(unfinished) > 3 else "")
                absent.append(f"results/{name}/ finished ({shown} not yet)")
    return ", ".join(absent) if absent else None


def build_tables(studies: Studies, outcome: PagesOutcome, tables: Mapping[str, PageTable]) -> dict[str, str]:
    """{table name: its Markdown} of every table of `tables` whose results folders are there;
    the others noted as skipped in `outcome`."""
    built = {}
    for name, table in tables.items():
        absent = missing(studies, table.needs, table.partial, table.learners)
        if absent is not None:
            outcome.skipped.append((f"table {name}", absent))
        else:
            built[name] = markdown_table(table.build(studies))
    return built


def refresh_pages(
    built: dict[str, str], outcome: PagesOutcome, tables: Mapping[str, PageTable], *, write: bool, root: Path = ROOT
) -> None:
    """Note in `outcome` each page table that differs from `built` (and, with `write`, replace
    it). UserError for a marker that none of `tables` is."""
    unknown = [f"{page}: {name}" for page, name in page_markers(root) if name not in tables]
    if unknown:
        raise UserError(
            f"table markers without a generator: {', '.join(unknown)}; declare them in a module of {__package__}"
        )
    for page in pages(root):
        _refresh_page(root / page, page, built, outcome, write)


def _refresh_page(path: Path, page: str, built: dict[str, str], outcome: PagesOutcome, write: bool) -> None:
    text = path.read_text()

    def replace(match: re.Match) -> str:
        name = match["name"]
        if name not in built:
            return match[0]
        if match["body"] != built[name]:
            outcome.differing.append(f"{page}: {name}")
        return match[1] + built[name] + match[4]

    new = MARKER.sub(replace, text)
    if write and new != text:
        path.write_text(new)
        outcome.written.append(page)


def draw_figures(
    studies: Studies, outcome: PagesOutcome, figures: Mapping[str, PageFigure], *, write: bool, root: Path = ROOT
) -> None:
    """Each figure of `figures` whose results folders are there drawn into docs/figures/ (with
    `write`); the others noted as skipped in `outcome`."""
    for file, figure in figures.items():
        absent = missing(studies, figure.needs, figure.partial, figure.learners)
        if absent is not None:
            outcome.skipped.append((f"figure {file}", absent))
        elif write:
            figure.draw(studies, root / FIGURES_OUT / file)
            outcome.written.append(f"{FIGURES_OUT}/{file}")
