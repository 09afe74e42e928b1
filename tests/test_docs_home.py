"""The home page's Python example runs in a fresh clone and prints what the page says it prints."""

from __future__ import annotations

import contextlib
import io
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
HOME = ROOT / "docs" / "index.md"


def example_and_output() -> tuple[str, str]:
    """The page's first Python block and the text block after it."""
    text = HOME.read_text()
    python = re.search(r"^```python\n(?P<code>.*?)^```$", text, re.S | re.M)
    printed = re.compile(r"^```text\n(?P<output>.*?)^```$", re.S | re.M).search(text, python.end())
    return python["code"], printed["output"]


@pytest.mark.slow
def test_the_home_page_example_prints_what_the_page_shows(monkeypatch):
    code, shown = example_and_output()
    monkeypatch.chdir(ROOT)  # a fresh clone: results/ beside the reader
    printed = io.StringIO()
    with contextlib.redirect_stdout(printed):
        exec(compile(code, f"{HOME}", "exec"), {"__name__": "__main__"})
    assert printed.getvalue() == shown
