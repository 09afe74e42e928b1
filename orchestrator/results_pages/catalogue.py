"""Every table, text and figure of the pages, collected from the declaration modules of this
package, and the commands over them: `evodemo results tables [--check]`, or `python -m
orchestrator.results_pages [--check]`.

A declaration module is any module of this package but the engine, the shared cells and this
catalogue: it holds one question's or page's tables and figures as `TABLES` and `FIGURES`
(tuples of PageTable and PageFigure, maybe empty) and, when its page's prose quotes results,
its texts as `TEXTS` (a tuple of PageText). It is found here by being there, so adding a
question is a new module and a new page with its markers.
"""

from __future__ import annotations

import importlib
import json
import pkgutil
import sys
from pathlib import Path
from types import ModuleType

from orchestrator.errors import EvodemoError
from orchestrator.results_pages import engine
from orchestrator.results_pages.engine import (
    ROOT,
    PageFigure,
    PagePart,
    PagesOutcome,
    PageTable,
    PageText,
    Rows,
    Studies,
)
from workloads.run_layout import CONFIG_FILE, EXPORT_FILE, SUMMARY_FILE

NOT_DECLARATIONS = frozenset({"engine", "cells", "catalogue", "__main__"})
"""The modules of this package that declare no table: the engine, the cells the declarations
share, and this catalogue."""


def declaration_modules() -> list[ModuleType]:
    """Every declaration module of this package, in name order."""
    package = __name__.rpartition(".")[0]
    names = sorted(m.name for m in pkgutil.iter_modules([str(Path(__file__).parent)]) if m.name not in NOT_DECLARATIONS)
    return [importlib.import_module(f"{package}.{name}") for name in names]


def _collect(
    modules: list[ModuleType], own: tuple[PageTable, ...] = ()
) -> tuple[dict[str, PageTable], dict[str, PageText], dict[str, PageFigure]]:
    """{name: table} (`own` first), {name: text}, {file: figure} of `modules`; EvodemoError for
    a module without TABLES or FIGURES, or a name declared twice (a table and a text share one
    set of names, so that a marker's name says what it holds)."""
    parts: dict[str, PagePart] = {table.name: table for table in own}
    figures: dict[str, PageFigure] = {}
    for module in modules:
        if not hasattr(module, "TABLES") or not hasattr(module, "FIGURES"):
            raise EvodemoError(
                f"{module.__file__}: a declaration module needs TABLES and FIGURES (tuples, maybe empty)"
            )
        declared = ((parts, (*module.TABLES, *getattr(module, "TEXTS", ())), "name"), (figures, module.FIGURES, "file"))
        for found, items, key in declared:
            for item in items:
                name = getattr(item, key)
                if name in found:
                    raise EvodemoError(f"{module.__file__}: {name} is declared twice")
                found[name] = item
    tables = {name: part for name, part in parts.items() if isinstance(part, PageTable)}
    texts = {name: part for name, part in parts.items() if isinstance(part, PageText)}
    return tables, texts, figures


def _results_folders(studies: Studies) -> Rows:
    """Each folder of results/: what it is, its runs finished of those its config plans (a
    tuning study's trials, a teachers study's horizons), when it was exported; and each folder
    a page table needs that is not there yet."""
    rows, present = [], set()
    for folder in sorted(p for p in studies.results.iterdir() if p.is_dir() and studies.has(p.name)):
        name = folder.name
        present.add(name)
        record = json.loads((folder / EXPORT_FILE).read_text()) if (folder / EXPORT_FILE).is_file() else {}
        exported_on = record.get("exported_at", "")[:10] or "—"
        if record.get("kind") == "tuning":
            trials = json.loads((folder / SUMMARY_FILE).read_text())["trials"]
            rows.append([f"`{name}`", "a GA or learner tuning study", f"{trials} trials", exported_on])
        elif not (folder / CONFIG_FILE).is_file():
            horizons = sorted(int(p.stem.removeprefix("teachers-T")) for p in folder.glob("teachers-T*.json"))
            rows.append([f"`{name}`", "teachers against the optimum", f"T = {', '.join(map(str, horizons))}", "—"])
        else:
            planned = sum(studies.config(name).run_plan().values())
            finished = planned - len(studies.unfinished(name))
            rows.append([f"`{name}`", "a study", f"{finished} of {planned} runs", exported_on])
    needed = sorted({need for part in PARTS.values() for need in part.needs} - present)
    rows += [[f"`{name}`", "not exported yet", "—", "—"] for name in needed]
    return ["results folder", "what", "finished", "exported"], rows


RESULTS_FOLDERS = PageTable(
    "results-folders",
    (),
    "the folders of results/ and their configs, and the folders the other tables and texts need",
    _results_folders,
)
"""The table of what results/ holds: the catalogue's own, since it reads every other table's needs."""

TABLES, TEXTS, FIGURES = _collect(declaration_modules(), own=(RESULTS_FOLDERS,))
"""Every table and every text a page may hold, by the NAME of its markers; every figure of
docs/figures/ that results folders rebuild, by file name."""
PARTS: dict[str, PagePart] = {**TABLES, **TEXTS}
"""Every table and text, by name: what the pages' markers name."""


def build_tables(studies: Studies, outcome: PagesOutcome) -> dict[str, str]:
    """{name: its Markdown} of every table and text whose results folders are there; the others
    noted as skipped in `outcome`."""
    return engine.build_tables(studies, outcome, PARTS)


def refresh_pages(built: dict[str, str], outcome: PagesOutcome, *, write: bool, root: Path = ROOT) -> None:
    """Note in `outcome` each page table or text that differs from `built` (and, with `write`,
    replace it)."""
    engine.refresh_pages(built, outcome, PARTS, write=write, root=root)


def regenerate(
    results: str | Path = "results", *, write: bool = True, figures: bool = True, root: Path = ROOT
) -> PagesOutcome:
    """Rebuild every page table and text (and, with `figures`, every figure) whose results
    folders are in `results`; with `write`, into the pages and docs/figures/, else only note the
    tables and texts that differ. UserError for a marker no table of TABLES or text of TEXTS is."""
    studies, outcome = Studies(results, figures), PagesOutcome()
    try:
        refresh_pages(build_tables(studies, outcome), outcome, write=write, root=root)
        if figures:
            engine.draw_figures(studies, outcome, FIGURES, write=write, root=root)
    finally:
        studies.close()
    return outcome


def check_pages(results: str | Path = "results", root: Path = ROOT) -> tuple[list[str], list[tuple[str, str]]]:
    """(page: table or text that differs from what results/ gives now, the tables and texts
    skipped and what they need); nothing is written."""
    outcome = regenerate(results, write=False, figures=False, root=root)
    return outcome.differing, [s for s in outcome.skipped if not s[0].startswith("figure ")]


def write_pages(results: str | Path = "results", root: Path = ROOT) -> PagesOutcome:
    """Every page table, text and figure that results/ can give, written."""
    return regenerate(results, root=root)


def main(argv: list[str]) -> int:
    """`python -m orchestrator.results_pages [--check]`: as `evodemo results tables`."""
    if "--check" in argv:
        differing, skipped = check_pages()
    else:
        outcome = write_pages()
        differing, skipped = [], outcome.skipped
        print("\n".join(f"wrote {line}" for line in outcome.written))
    print("\n".join(f"skipped {name}: needs {need}" for name, need in skipped))
    print("\n".join(f"differs: {where}" for where in differing), file=sys.stderr)
    return 1 if differing else 0
