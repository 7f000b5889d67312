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
from dataclasses import dataclass

from markupsafe import Markup

from leaderboard.board import Board
from server.services.generation_cache import GenerationCache


@dataclass(frozen=True)
class BoardPage:
    """A board (rows included, or hidden) and its unfiltered ``#board-region`` HTML."""

    generation: int
    board: Board
    region: Markup


class BoardPages(GenerationCache[BoardPage]):
    """Board pages by key (phase, viewer class), LRU-bounded; ``enabled=False`` computes every time."""

    def __init__(self, max_entries: int = 64, *, enabled: bool = True) -> None:
        super().__init__(max_entries, enabled=enabled)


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
