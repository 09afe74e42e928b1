"""Progress for people: live bars on a terminal, a few plain lines anywhere else.

A log (a file, a pipe, `ray job submit`, CI, `nohup`) cannot redraw a bar: tqdm's redraws
there are hundreds of lines for a minutes-long job. So when the stream is not a terminal,
progress is written as whole lines at a bounded rate: at most one every `LOG_INTERVAL_S`
while work moves, and one when it ends.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable

from tqdm import tqdm

LOG_INTERVAL_S = 30.0
"""Seconds between two progress lines of one task in a log (the first and last are always written)."""


def on_terminal(stream) -> bool:
    """Whether `stream` is an interactive terminal (a closed or odd stream is not)."""
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError, OSError):
        return False


class LogLines:
    """The part of tqdm's interface the commands use (`n`, `total`, `update`, `set_postfix`,
    `refresh`, `close`), written as plain lines: `desc: n/total unit (p%), elapsed, postfix`,
    at most one every `interval_s` seconds and one more when closed (if anything was counted)."""

    def __init__(
        self,
        total: int,
        desc: str,
        unit: str,
        *,
        initial: int = 0,
        disable: bool = False,
        stream=None,
        interval_s: float = LOG_INTERVAL_S,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.total, self.desc, self.unit, self.n = total, desc.strip(), unit, initial
        self.disable, self.interval_s, self.clock = disable, interval_s, clock
        self.stream = stream if stream is not None else sys.stderr
        self.started = clock()
        self.last_written: float | None = None
        self.postfix: dict[str, object] = {}
        self.closed = False

    def update(self, count: int = 1) -> None:
        self.n += count
        self.refresh()

    def set_postfix(self, refresh: bool = True, **values) -> None:
        self.postfix = dict(values)
        if refresh:
            self.refresh()

    def line(self) -> str:
        share = f" ({100 * self.n / self.total:.0f}%)" if self.total else ""
        extra = "".join(f", {name}={value}" for name, value in self.postfix.items())
        return f"{self.desc}: {self.n}/{self.total} {self.unit}{share}, {self.clock() - self.started:.0f} s{extra}"

    def refresh(self) -> None:
        """Write the current line if the last one is `interval_s` old (or none was written)."""
        now = self.clock()
        if self.disable or (self.last_written is not None and now - self.last_written < self.interval_s):
            return
        self._write()

    def _write(self) -> None:
        self.last_written = self.clock()
        print(self.line(), file=self.stream, flush=True)

    def close(self) -> None:
        if not self.closed and not self.disable and self.n:
            self._write()
        self.closed = True


def progress_bar(total: int, desc: str, unit: str, *, enabled: bool = True, stream=None, **bar_options):
    """A tqdm bar on a terminal, `LogLines` elsewhere; `bar_options` (position, leave, initial)
    are tqdm's, and `initial` is honoured by both."""
    stream = stream if stream is not None else sys.stderr
    if on_terminal(stream):
        return tqdm(total=total, desc=desc, unit=unit, disable=not enabled, file=stream, **bar_options)
    return LogLines(total, desc, unit, initial=bar_options.get("initial", 0), disable=not enabled, stream=stream)


def tracked(items, desc: str, unit: str, *, enabled: bool = True, stream=None):
    """Each of `items` (a sized collection), counted on a `progress_bar`."""
    bar = progress_bar(len(items), desc, unit, enabled=enabled, stream=stream)
    try:
        for item in items:
            yield item
            bar.update(1)
    finally:
        bar.close()
