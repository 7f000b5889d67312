"""Values kept per process under the board generation they were computed at
(:mod:`server.boards.generation`): the leaderboard's JSON (:class:`BoardCache`, with its gzip
form and ETag) and its page's ranked board and rendered table (:class:`BoardPages`).

A value is served for generation ``current`` only if it was computed at ``current`` or later, so
a caller that reads the generation before asking is never answered by something older than the
changes committed before it asked. Concurrent misses for one key wait for a single computation;
an older computation finishing late never replaces a newer entry. LRU-bounded.
"""

from __future__ import annotations

import gzip
import hashlib
import threading
from collections import OrderedDict
from collections.abc import Callable, Hashable
from dataclasses import dataclass
from typing import Generic, Protocol, TypeVar

from markupsafe import Markup

from leaderboard.board import Board


class Tagged(Protocol):
    @property
    def generation(self) -> int: ...


E = TypeVar("E", bound=Tagged)


class GenerationCache(Generic[E]):
    """Entries by key with their generation; ``enabled=False`` computes every time."""

    def __init__(self, max_entries: int, *, enabled: bool = True) -> None:
        self.max_entries = max_entries
        self.enabled = enabled
        self._entries: OrderedDict[Hashable, E] = OrderedDict()
        self._locks: dict[Hashable, threading.Lock] = {}
        self._guard = threading.Lock()
        self.hits = 0
        self.misses = 0

    def cached(self, key: Hashable, current: int) -> E | None:
        """The entry for ``key`` if computed at generation ``current`` or later (counts a hit)."""
        if not self.enabled:
            return None
        with self._guard:
            entry = self._entries.get(key)
            if entry is None or entry.generation < current:
                return None
            self._entries.move_to_end(key)
            self.hits += 1
            return entry

    def get(self, key: Hashable, current: int, build: Callable[[], E]) -> E:
        """The entry for ``key`` at generation ``current`` or later; ``build`` makes one (tagged
        with ``current``, which the caller read before the data ``build`` reads)."""
        if not self.enabled:
            return build()
        entry = self.cached(key, current)
        if entry is not None:
            return entry
        with self._guard:
            lock = self._locks.setdefault(key, threading.Lock())
        with lock:
            entry = self.cached(key, current)  # computed meanwhile by a concurrent request?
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


@dataclass
class CachedBody:
    """A board's JSON, its gzip form (made on demand) and its ETag."""

    generation: int
    body: bytes
    etag: str
    _gzipped: bytes | None = None

    @classmethod
    def of(cls, generation: int, body: bytes) -> CachedBody:
        return cls(generation, body, '"' + hashlib.sha256(body).hexdigest()[:32] + '"')

    def gzipped(self) -> bytes:
        if self._gzipped is None:  # a benign race: two threads may both compress once
            self._gzipped = gzip.compress(self.body, compresslevel=6, mtime=0)
        return self._gzipped


class BoardCache:
    """Serialized boards by key, with the generation each was computed at (LRU-bounded)."""

    def __init__(self, max_entries: int = 256, *, enabled: bool = True) -> None:
        self._cache: GenerationCache[CachedBody] = GenerationCache(max_entries, enabled=enabled)

    @property
    def enabled(self) -> bool:
        return self._cache.enabled

    @enabled.setter
    def enabled(self, value: bool) -> None:
        self._cache.enabled = value

    @property
    def hits(self) -> int:
        return self._cache.hits

    @property
    def misses(self) -> int:
        return self._cache.misses

    def cached(self, key: Hashable, current: int) -> CachedBody | None:
        """The cached board for ``key`` if computed at generation ``current`` or later."""
        return self._cache.cached(key, current)

    def get(self, key: Hashable, current: int, build: Callable[[], bytes]) -> CachedBody:
        """The board for ``key`` at generation ``current`` or later; ``build`` computes it."""
        return self._cache.get(key, current, lambda: CachedBody.of(current, build()))


@dataclass(frozen=True)
class BoardPage:
    """A board (rows included, or hidden) and its unfiltered ``#board-region`` HTML."""

    generation: int
    board: Board
    region: Markup


class BoardPages(GenerationCache[BoardPage]):
    """Board pages by key (phase, viewer class), LRU-bounded; ``enabled=False`` computes every time.

    Ranking 10,000 teams and rendering their rows costs about a second; everything else on the
    page (who is signed in, the boards menu, the search box) is per request and cheap."""

    def __init__(self, max_entries: int = 64, *, enabled: bool = True) -> None:
        super().__init__(max_entries, enabled=enabled)


_attach = threading.Lock()


def pages_of(state: object, *, enabled: bool) -> BoardPages:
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
