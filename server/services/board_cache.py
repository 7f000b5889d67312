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
computing it. Each entry also keeps its gzip encoding (made once, on first demand) and an ETag
(a digest of the body), so a large board is neither recompressed per request nor re-sent to a
client that already has it.
"""

from __future__ import annotations

import contextlib
import functools
import gzip
import hashlib
from collections.abc import Callable, Hashable
from dataclasses import dataclass
from typing import Any

from sqlalchemy import bindparam, select
from sqlalchemy.dialects import postgresql, sqlite
from sqlalchemy.orm import Session

from server.db.models import BoardGeneration
from server.services.generation_cache import GenerationCache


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


class GenerationReader:
    """Reads phase generations on one dedicated autocommit connection (no session, no pool).

    Used by the event-loop side of the leaderboard route: one single-row primary-key read per
    request, tens of microseconds on SQLite, instead of a session's checkout, BEGIN and
    ROLLBACK. Not thread-safe: one per event loop. A broken connection is replaced on the next
    read (and the failing read raises).
    """

    SQL = "SELECT generation FROM board_generations WHERE phase_id = {mark}"

    def __init__(self, engine: Any) -> None:
        self.engine = engine
        self._conn: Any = None
        mark = "%s" if engine.dialect.paramstyle in ("format", "pyformat") else "?"
        self.sql = self.SQL.format(mark=mark)

    def _connection(self) -> Any:
        if self._conn is None:
            raw = self.engine.raw_connection()
            driver = raw.driver_connection
            if self.engine.dialect.name == "postgresql":
                driver.autocommit = True
            self._conn = raw
        return self._conn

    def read(self, phase_id: int) -> int:
        try:
            cursor = self._connection().driver_connection.cursor()
            try:
                cursor.execute(self.sql, (phase_id,))
                row = cursor.fetchone()
            finally:
                cursor.close()
        except Exception:
            self.close()
            raise
        return int(row[0]) if row else 0

    def close(self) -> None:
        if self._conn is not None:
            with contextlib.suppress(Exception):
                self._conn.invalidate()
            self._conn = None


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
