"""A progress line on stderr for commands that wait (``lbd status --watch``, ``lbd rerun``), and
the polling loop that draws it.

On a terminal the line is redrawn in place; otherwise (a log, a pipe) a line is printed only when
the figures change, so waiting never floods a log. stdout stays free for the result (``--json``).
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from typing import NamedTuple, TextIO, TypeVar

from server.cli.api_client import GaveUp

T = TypeVar("T")


class ProgressLine:
    def __init__(self, stream: TextIO | None = None, width: int = 30) -> None:
        self.stream = stream or sys.stderr
        self.width = width
        self.tty = self.stream.isatty()
        self._last: str | None = None

    def render(self, done: int, total: int, label: str) -> str:
        if total > 0:
            fraction = min(max(done / total, 0.0), 1.0)
            filled = round(fraction * self.width)
            bar = "#" * filled + "-" * (self.width - filled)
            return f"[{bar}] {done}/{total} {fraction * 100:5.1f}%  {label}"
        return f"[{'.' * self.width}] {label}"

    def update(self, done: int, total: int, label: str) -> None:
        line = self.render(done, total, label)
        if line == self._last:
            return
        self._last = line
        if self.tty:
            self.stream.write("\r\x1b[2K" + line)
        else:
            self.stream.write(line + "\n")
        self.stream.flush()

    def close(self) -> None:
        if self.tty and self._last is not None:
            self.stream.write("\n")
            self.stream.flush()
        self._last = None


class Reading(NamedTuple):
    """How far a polled thing is: drawn as the progress line; ``finished`` ends the polling."""

    done: int
    total: int
    label: str
    finished: bool


def poll(
    fetch: Callable[[], T],
    read: Callable[[T], Reading],
    gave_up: Callable[[T], str],
    interval: float,
    timeout: float | None,
) -> T:
    """Fetch every ``interval`` seconds, drawing a progress line on stderr, until the reading is
    finished (returns the last fetch); after ``timeout`` seconds raise :class:`GaveUp` with
    ``gave_up(last fetch)``."""
    bar = ProgressLine()
    started = time.monotonic()
    try:
        while True:
            value = fetch()
            reading = read(value)
            bar.update(reading.done, reading.total, reading.label)
            if reading.finished:
                return value
            if timeout is not None and time.monotonic() - started > timeout:
                raise GaveUp(gave_up(value))
            time.sleep(interval)
    finally:
        bar.close()
