"""Values kept per process under the board generation they were computed at, for the
leaderboard's JSON (:mod:`server.services.board_cache`) and its page (:mod:`server.web.board_pages`).

A value is served for generation ``current`` only if it was computed at ``current`` or later, so
a caller that reads the generation before asking is never answered by something older than the
changes committed before it asked. Concurrent misses for one key wait for a single computation;
an older computation finishing late never replaces a newer entry. LRU-bounded.
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from collections.abc import Callable, Hashable
from typing import Generic, Protocol, TypeVar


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
