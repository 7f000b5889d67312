"""The leaderboard page's expensive part, kept per process: a phase's ranked board and its table
rendered to HTML, tagged with the phase's board generation (:mod:`server.services.board_cache`).

Ranking 10,000 teams from the database and rendering their rows costs about a second; everything
else on the page (who is signed in, the boards menu, the search box) is per request and cheap.
Every change a board shows bumps its phase's generation in the same transaction, so the route
reads the generation first and reuses an entry computed at that generation or later: the table
is never older than the request. Concurrent misses for one board wait for a single computation.
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from collections.abc import Callable, Hashable
from dataclasses import dataclass

from markupsafe import Markup

from leaderboard.board import Board


@dataclass(frozen=True)
class BoardPage:
    """A board (rows included, or hidden) and its unfiltered ``#board-region`` HTML."""

    generation: int
    board: Board
    region: Markup


class BoardPages:
    """Board pages by key (phase, viewer class), LRU-bounded; ``enabled=False`` computes every time."""

    def __init__(self, max_entries: int = 64, *, enabled: bool = True) -> None:
        self.max_entries = max_entries
        self.enabled = enabled
        self._entries: OrderedDict[Hashable, BoardPage] = OrderedDict()
        self._locks: dict[Hashable, threading.Lock] = {}
        self._guard = threading.Lock()
        self.hits = 0
        self.misses = 0

    def _fresh(self, key: Hashable, current: int) -> BoardPage | None:
        with self._guard:
            entry = self._entries.get(key)
            if entry is None or entry.generation < current:
                return None
            self._entries.move_to_end(key)
            self.hits += 1
            return entry

    def get(self, key: Hashable, current: int, build: Callable[[], BoardPage]) -> BoardPage:
        """The entry for ``key`` computed at generation ``current`` or later; ``build`` makes one
        (it must tag it with ``current``, read before the board was)."""
        if not self.enabled:
            return build()
        entry = self._fresh(key, current)
        if entry is not None:
            return entry
        with self._guard:
            lock = self._locks.setdefault(key, threading.Lock())
        with lock:
            entry = self._fresh(key, current)  # computed meanwhile by a concurrent request?
            if entry is not None:
                return entry
            entry = build()
            with self._guard:
                self.misses += 1
                existing = self._entries.get(key)
                if existing is None or existing.generation <= entry.generation:
                    self._entries[key] = entry
                self._entries.move_to_end(key)
                while len(self._entries) > self.max_entries:
                    old, _ = self._entries.popitem(last=False)
                    self._locks.pop(old, None)
        return entry


_attach = threading.Lock()


def of(state: object, *, enabled: bool) -> BoardPages:
    """The app's board pages (one per app, made on first use and kept on ``app.state``)."""
    found = getattr(state, "board_pages", None)
    if isinstance(found, BoardPages):
        return found
    with _attach:
        found = getattr(state, "board_pages", None)
        if not isinstance(found, BoardPages):
            found = BoardPages(enabled=enabled)
            state.board_pages = found  # type: ignore[attr-defined]
        return found
