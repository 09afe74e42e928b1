"""The generic part of the results pages: the results folders a page is built from
(`Studies`), what a table, a text or a figure declares (`PageTable`, `PageText`, `PageFigure`),
the pages found by their markers, and building, checking and refreshing the tables and texts and
drawing the figures.

Nothing here names a study, a learner or a page: the declaration modules beside this one
(one per question or page) say which tables, texts and figures there are and what they read.
"""

from __future__ import annotations

import json
import re
import shutil
import tempfile
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import ClassVar

from orchestrator.comparison import compare_runs
from orchestrator.config import ExperimentConfig
from orchestrator.errors import UserError
from orchestrator.report import build_report
from orchestrator.run_dir import RunDir
from workloads.run_layout import CONFIG_FILE, EXPORT_FILE, METRICS_FILE, MODELS_DIR, SUMMARY_FILE, run_key, run_path

ROOT = Path(__file__).resolve().parent.parent.parent
PAGE_GLOBS = ("README.md", "docs/**/*.md")
"""Where pages may hold generated tables and texts, relative to the repository: a page is any of
these files with a marker in it."""
FIGURES_OUT = "docs/figures"
MARKERS = {
    "table": re.compile(r"(<!-- table: (?P<name>[\w-]+) -->\n)(?P<body>.*?)(<!-- /table -->)", flags=re.S),
    "text": re.compile(r"(<!-- text: (?P<name>[\w-]+) -->\n?)(?P<body>.*?)(<!-- /text -->)", flags=re.S),
}
"""The markers around what a page generates, by kind. A table's stand on lines of their own; a
text's either stand on lines of their own around whole paragraphs, or sit inside a line around a
few words (`with <!-- text: NAME -->two findings changed<!-- /text -->, the page goes on`), never
first on it: Markdown reads a line that opens with `<!--` as HTML."""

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

    kind: ClassVar[str] = "table"
    """The word of its markers."""
    name: str
    """The NAME of its markers, `<!-- table: NAME -->`, unique over every declaration module's
    tables and texts."""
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

    def markdown(self, studies: Studies) -> str:
        """What its markers hold: the table, a line a row."""
        return markdown_table(self.build(studies))


@dataclass(frozen=True)
class PageText:
    """Prose a page may hold (paragraphs, a sentence, a few words) whose numbers come from
    results folders, as its question's module declares it."""

    kind: ClassVar[str] = "text"
    """The word of its markers."""
    name: str
    """The NAME of its markers, `<!-- text: NAME -->`, unique as PageTable.name."""
    needs: tuple[str, ...]
    """As PageTable.needs."""
    source: str
    """As PageTable.source."""
    build: Callable[[Studies], str]
    """The Markdown its markers hold, without the newlines around it."""
    partial: bool = False
    """As PageTable.partial."""
    learners: tuple[str, ...] | None = None
    """As PageTable.learners."""

    def markdown(self, studies: Studies) -> str:
        """What its markers hold when they stand on lines of their own (inside a line, the same
        without the last newline)."""
        return self.build(studies).strip("\n") + "\n"


PagePart = PageTable | PageText
"""What a page's markers name: a table or a text, generated from results folders."""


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
    """("table NAME", "text NAME" or "figure FILE", the results folders it needs that are not there)."""
    differing: list[str] = field(default_factory=list)
    """page: NAME of each table or text whose page holds other than what the folders give."""


def markdown_table(rows: Rows) -> str:
    """(header, rows) as the Markdown a page holds between its markers."""
    header, body = rows
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    return "\n".join(lines + ["| " + " | ".join(str(cell) for cell in row) + " |" for row in body]) + "\n"


def pages(root: Path = ROOT) -> list[str]:
    """The pages (relative to `root`, README first, then docs/ in path order) that hold at
    least one table or text marker."""
    found = []
    for pattern in PAGE_GLOBS:
        for path in sorted(root.glob(pattern)):
            if path.is_file() and any(marker.search(path.read_text()) for marker in MARKERS.values()):
                found.append(path.relative_to(root).as_posix())
    return found


def page_markers(root: Path = ROOT) -> list[tuple[str, str, str]]:
    """(page, kind, name) of every marker on the pages: each page's tables, then its texts."""
    return [
        (page, kind, m["name"])
        for page in pages(root)
        for kind, marker in MARKERS.items()
        for m in marker.finditer((root / page).read_text())
    ]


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


def build_tables(studies: Studies, outcome: PagesOutcome, parts: Mapping[str, PagePart]) -> dict[str, str]:
    """{name: its Markdown} of every table and text of `parts` whose results folders are there;
    the others noted as skipped in `outcome`."""
    built = {}
    for name, part in parts.items():
        absent = missing(studies, part.needs, part.partial, part.learners)
        if absent is not None:
            outcome.skipped.append((f"{part.kind} {name}", absent))
        else:
            built[name] = part.markdown(studies)
    return built


def refresh_pages(
    built: dict[str, str], outcome: PagesOutcome, parts: Mapping[str, PagePart], *, write: bool, root: Path = ROOT
) -> None:
    """Note in `outcome` each page table or text that differs from `built` (and, with `write`,
    replace it). UserError for a marker that none of `parts` is (by name and kind)."""
    unknown = [
        f"{page}: <!-- {kind}: {name} -->"
        for page, kind, name in page_markers(root)
        if name not in parts or parts[name].kind != kind
    ]
    if unknown:
        raise UserError(f"markers without a generator: {', '.join(unknown)}; declare them in a module of {__package__}")
    for page in pages(root):
        _refresh_page(root / page, page, built, outcome, write)


def _refresh_page(path: Path, page: str, built: dict[str, str], outcome: PagesOutcome, write: bool) -> None:
    text = path.read_text()

    def replace(match: re.Match) -> str:
        name = match["name"]
        if name not in built:
            return match[0]
        # Markers inside a line hold the text without its last newline.
        body = built[name] if match[1].endswith("\n") else built[name].removesuffix("\n")
        if match["body"] != body:
            outcome.differing.append(f"{page}: {name}")
        return match[1] + body + match[4]

    new = text
    for marker in MARKERS.values():
        new = marker.sub(replace, new)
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
