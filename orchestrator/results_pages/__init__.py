"""The tables, the prose that quotes results, and the figures of the study pages, generated from
the results folders in results/ (`evodemo results tables [--check]`, or `python -m
orchestrator.results_pages [--check]`), never typed.

A page (README.md or any page of docs/) holds each generated table between
`<!-- table: NAME -->` and `<!-- /table -->`, and each generated text (paragraphs, or a few
words inside a line) between `<!-- text: NAME -->` and `<!-- /text -->`. `engine` finds the
pages by those markers, builds each table and text from the results folders it needs
(results/<folder>/, written by `evodemo export`), checks or refreshes the pages and draws the
figures of docs/figures/; a table, text or figure whose folders are not there yet is skipped
and named with what it needs. Each question or page declares its tables, texts and figures in a
module of its own (`question_1` ... `question_7`, `backends`, `keep_best_sample`, `teachers`,
`quick`, `performance`), which `catalogue` collects into TABLES, TEXTS and FIGURES; `cells`
holds what they share. Everything is rebuilt from the folders alone (offline, without weights,
without Ray).
"""

from orchestrator.results_pages.backends import BACKEND_LEARNERS
from orchestrator.results_pages.catalogue import (
    FIGURES,
    PARTS,
    TABLES,
    TEXTS,
    build_tables,
    check_pages,
    refresh_pages,
    regenerate,
    write_pages,
)
from orchestrator.results_pages.engine import (
    ROOT,
    PageFigure,
    PagesOutcome,
    PageTable,
    PageText,
    Studies,
    markdown_table,
    missing,
    page_markers,
    pages,
)
from orchestrator.results_pages.question_3 import QUESTION_3_BUDGETS, QUESTION_3_STEPS, QUESTION_3_TRAINING

__all__ = [
    "BACKEND_LEARNERS",
    "FIGURES",
    "QUESTION_3_BUDGETS",
    "QUESTION_3_STEPS",
    "QUESTION_3_TRAINING",
    "ROOT",
    "PARTS",
    "TABLES",
    "TEXTS",
    "PageFigure",
    "PageTable",
    "PageText",
    "PagesOutcome",
    "Studies",
    "build_tables",
    "check_pages",
    "markdown_table",
    "missing",
    "page_markers",
    "pages",
    "refresh_pages",
    "regenerate",
    "write_pages",
]
