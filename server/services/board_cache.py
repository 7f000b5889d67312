"""Leaderboards cached per process, keyed by a generation counter that can never lag.

Every transaction that changes anything a phase's board shows bumps the phase's generation
(:func:`bump`): a new submission (counts, pending evaluations), a recorded or failed evaluation,
a cancellation, a disqualification, a selection, a rerun, a promotion, a publication, a change
of the phase's settings. A request reads the generation first (one primary-key read) and serves
the cached bytes only when they were computed at that generation or later; otherwise it computes
the board in the same read transaction and caches it under the generation it read. Because the
generation is read before the board, the cached bytes are never older than their tag, so a
cached board is never stale: it reflects at least every change committed before the request
started.

Concurrent requests for the same missing board wait for one computation instead of all
computing it.
"""

from __future__ import annotations

import functools
import threading
from collections import OrderedDict
from collections.abc import Callable, Hashable
from dataclasses import dataclass
from typing import Any

from sqlalchemy import bindparam, select
from sqlalchemy.dialects import postgresql, sqlite
from sqlalchemy.orm import Session

from server.db.models import BoardGeneration


@functools.cache
def _bump(dialect: str) -> Any:
    insert = postgresql.insert if dialect == "postgresql" else sqlite.insert
    statement = insert(BoardGeneration).values(phase_id=bindparam("phase_id"), generation=1)
    return statement.on_conflict_do_update(
        index_elements=[BoardGeneration.phase_id],
        set_={"generation": BoardGeneration.generation + 1},
    )


_GENERATION = select(BoardGeneration.generation).where(
    BoardGeneration.phase_id == bindparam("phase_id")
)


def bump(session: Session, phase_id: int) -> None:
    """Invalidate every cached board of the phase, as part of the current transaction."""
    statement = _bump(session.get_bind().dialect.name)
    session.connection().execute(statement, {"phase_id": phase_id})


def generation(session: Session, phase_id: int) -> int:
    found = session.connection().execute(_GENERATION, {"phase_id": phase_id}).scalar()
    return int(found or 0)


@dataclass
class _Entry:
    generation: int
    body: bytes


class BoardCache:
    """Serialized boards by key, with the generation each was computed at (LRU-bounded)."""

    def __init__(self, max_entries: int = 256, *, enabled: bool = True) -> None:
        self.max_entries = max_entries
        self.enabled = enabled
        self._entries: OrderedDict[Hashable, _Entry] = OrderedDict()
        self._locks: dict[Hashable, threading.Lock] = {}
        self._guard = threading.Lock()
        self.hits = 0
        self.misses = 0

    def _fresh(self, key: Hashable, at_least: int) -> bytes | None:
        with self._guard:
            entry = self._entries.get(key)
            if entry is None or entry.generation < at_least:
                return None
            self._entries.move_to_end(key)
            self.hits += 1
            return entry.body

    def get(self, key: Hashable, current: int, build: Callable[[], bytes]) -> bytes:
        """The body for ``key`` at generation ``current`` or later; ``build`` computes it."""
        if not self.enabled:
            return build()
        body = self._fresh(key, current)
        if body is not None:
            return body
        with self._guard:
            lock = self._locks.setdefault(key, threading.Lock())
        with lock:
            body = self._fresh(key, current)  # computed meanwhile by a concurrent request?
            if body is not None:
                return body
            body = build()
            with self._guard:
                self.misses += 1
                existing = self._entries.get(key)
                if existing is None or existing.generation <= current:
                    self._entries[key] = _Entry(current, body)
                self._entries.move_to_end(key)
                while len(self._entries) > self.max_entries:
                    old, _ = self._entries.popitem(last=False)
                    self._locks.pop(old, None)
        return body
