"""The report as typed blocks (a heading, a paragraph, a table, a figure), rendered to
Markdown and to self-contained HTML. What the blocks say is the report's business
(orchestrator.report); how they look is this module's."""

from __future__ import annotations

import base64
import html
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure as MplFigure

from workloads.evaluation import figures
from workloads.run_layout import FIGURES_DIR


@dataclass(frozen=True)
class Heading:
    text: str
    level: int = 2


@dataclass(frozen=True)
class Paragraph:
    text: str


@dataclass(frozen=True)
class Table:
    header: list[str]
    rows: list[list]
    """One list of cells per row; a float is shown with two decimals (— for NaN)."""


@dataclass(frozen=True)
class Figure:
    path: str
    """The PNG, relative to the run directory (figures/NAME.png)."""
    caption: str


Block = Heading | Paragraph | Table | Figure

HTML_HEAD = (
    "<!doctype html><html><head><meta charset='utf-8'><title>evodemo report</title><style>"
    "body{font-family:sans-serif;max-width:1100px;margin:2em auto;padding:0 1em}"
    "table{border-collapse:collapse}td,th{border:1px solid #ccc;padding:3px 8px;text-align:right}"
    "img{max-width:100%}figcaption{font-style:italic;margin-bottom:1.5em}</style></head><body>"
)


class Report:
    """The blocks of a report of the run directory `run_dir` (on this node's disk), in order;
    a figure is drawn and saved to run_dir/figures/ when it is added, or, with figures=False (a
    report wanted for its numbers only), neither drawn nor saved."""

    def __init__(self, run_dir: Path, figures: bool = True) -> None:
        self.run_dir = run_dir
        self.blocks: list[Block] = []
        self.figures = figures

    def heading(self, text: str, level: int = 2) -> None:
        self.blocks.append(Heading(text, level))

    def paragraph(self, text: str) -> None:
        self.blocks.append(Paragraph(text))

    def table(self, header: list[str], rows: list[list]) -> None:
        self.blocks.append(Table(header, rows))

    def figure(self, draw: Callable[[], MplFigure | None], name: str, caption: str) -> None:
        """Add figure `name` that `draw()` makes (None: nothing to show, no figure); what only
        the figure needs belongs inside `draw`, so a report without figures does not compute it."""
        if not self.figures:
            return
        drawn = draw()
        if drawn is None:
            return
        figures.save_figure(drawn, self.run_dir / FIGURES_DIR / name)
        self.blocks.append(Figure(f"{FIGURES_DIR}/{name}.png", caption))

    def markdown(self) -> str:
        return render_markdown(self.blocks)

    def html(self) -> str:
        return render_html(self.blocks, self.run_dir)


def render_markdown(blocks: list[Block]) -> str:
    out = []
    for block in blocks:
        match block:
            case Heading(text, level):
                out.append("#" * level + " " + text)
            case Paragraph(text):
                out.append(text)
            case Table(header, rows):
                out.append("| " + " | ".join(header) + " |")
                out.append("|" + "---|" * len(header))
                out += ["| " + " | ".join(cell_text(c) for c in row) + " |" for row in rows]
            case Figure(path, caption):
                out.append(f"![{caption}]({path})\n\n*{caption}*")
        out.append("")
    return "\n".join(out)


def render_html(blocks: list[Block], run_dir: Path) -> str:
    """One HTML page; figures are read from `run_dir` and embedded, so the page stands alone."""
    parts = [HTML_HEAD]
    for block in blocks:
        match block:
            case Heading(text, level):
                parts.append(f"<h{level}>{html.escape(text)}</h{level}>")
            case Paragraph(text):
                parts.append(f"<p>{html.escape(text)}</p>")
            case Table(header, rows):
                head = "".join(f"<th>{html.escape(h)}</th>" for h in header)
                body = "".join(
                    "<tr>" + "".join(f"<td>{html.escape(cell_text(c))}</td>" for c in row) + "</tr>" for row in rows
                )
                parts.append(f"<table><tr>{head}</tr>{body}</table>")
            case Figure(path, caption):
                data = base64.b64encode((run_dir / path).read_bytes()).decode()
                parts.append(
                    f"<figure><img src='data:image/png;base64,{data}' alt='{html.escape(caption)}'>"
                    f"<figcaption>{html.escape(caption)}</figcaption></figure>"
                )
    parts.append("</body></html>")
    return "\n".join(parts)


def cell_text(value) -> str:
    if isinstance(value, float):
        return "—" if np.isnan(value) else f"{value:.3g}" if abs(value) < 1e-3 and value else f"{value:.2f}"
    return str(value)
