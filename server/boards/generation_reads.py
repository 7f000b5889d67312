"""The leaderboard route's board-generation read, without blocking the event loop on PostgreSQL.

A cached board may be served only if it was computed at a generation at least as new as one read
*after the request arrived* (so it reflects every change committed before the request). On
SQLite that read is a few tens of microseconds in-process, so :class:`GenerationReads` simply
calls the synchronous :class:`GenerationReader`.

On PostgreSQL the read is a network round trip to a backend that shares the CPUs with everything
else; done synchronously on the event loop, every concurrent GET queued behind it (the p99 of a
burst of cached GETs was mostly this wait). :class:`CoalescedGenerationReader` reads on an
asyncio psycopg connection (autocommit) instead, and shares reads between requests: a request
that arrives while a read of its phase is in flight does not use that read (it may have been
answered before the request's change committed) but waits for the next one, which starts when
the in-flight read ends, and that next read answers every request that arrived meanwhile. So
each request gets a value read entirely after it arrived, and a burst of N concurrent GETs costs
about two reads instead of N.
"""

from __future__ import annotations

import asyncio
import contextlib
from typing import Any

from server.db.loop_connections import conninfo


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


_SQL = GenerationReader.SQL.format(mark="%s")  # psycopg's placeholder


class CoalescedGenerationReader:
    """Generation reads on one async autocommit connection, shared by requests that arrive while
    a read is in flight (each waits for a read that starts after it arrived).

    Bound to the event loop it first runs on; used from another loop (a new TestClient, say) it
    opens a new connection there. A failed read fails the requests waiting for it, drops the
    connection, and the next read reconnects.
    """

    def __init__(self, url: str) -> None:
        self.conninfo = conninfo(url)
        self._loop: asyncio.AbstractEventLoop | None = None
        self._conn: Any = None
        self._lock: asyncio.Lock | None = None
        self._pending: dict[int, asyncio.Future[int]] = {}  # the next read, not yet started
        self._running: set[int] = set()  # phases with a read in flight
        self._tasks: set[asyncio.Task[None]] = set()

    def _bind(self) -> asyncio.AbstractEventLoop:
        loop = asyncio.get_running_loop()
        if loop is not self._loop:
            self._drop()
            self._loop = loop
            self._lock = asyncio.Lock()
            self._pending = {}
            self._running = set()
            self._tasks = set()
        return loop

    async def read(self, phase_id: int) -> int:
        """The phase's generation, read after this call started (0 if never bumped)."""
        loop = self._bind()
        future = self._pending.get(phase_id)
        if future is None:
            future = loop.create_future()
            future.add_done_callback(_retrieve)
            self._pending[phase_id] = future
            if phase_id not in self._running:
                self._start(phase_id)
        return await asyncio.shield(future)  # a cancelled request leaves the read to the others

    def _start(self, phase_id: int) -> None:
        assert self._loop is not None
        future = self._pending.pop(phase_id)
        self._running.add(phase_id)
        task = self._loop.create_task(self._run(phase_id, future))
        self._tasks.add(task)
        task.add_done_callback(self._tasks.discard)

    async def _run(self, phase_id: int, future: asyncio.Future[int]) -> None:
        try:
            value = await self._query(phase_id)
        except Exception as exc:
            if not future.done():
                future.set_exception(exc)
        else:
            if not future.done():
                future.set_result(value)
        finally:
            self._running.discard(phase_id)
            if phase_id in self._pending:  # requests arrived during this read: the next one
                self._start(phase_id)

    async def _query(self, phase_id: int) -> int:
        import psycopg

        assert self._lock is not None
        async with self._lock:  # one query at a time on the connection, any phase
            try:
                if self._conn is None:
                    self._conn = await psycopg.AsyncConnection.connect(
                        self.conninfo, autocommit=True
                    )
                cursor = await self._conn.execute(_SQL, (phase_id,), prepare=True)
                row = await cursor.fetchone()
            except Exception:
                self._drop()
                raise
        return int(row[0]) if row else 0

    def _drop(self) -> None:
        """Forget the connection (closed at the libpq level: no await, any loop)."""
        if self._conn is not None:
            with contextlib.suppress(Exception):
                self._conn.pgconn.finish()
            self._conn = None

    def close(self) -> None:
        self._drop()


def _retrieve(future: asyncio.Future[int]) -> None:
    """Mark a failed read's exception as seen even when every waiter went away."""
    if not future.cancelled():
        future.exception()


class GenerationReads:
    """What the leaderboard route awaits: the coalesced async reader on PostgreSQL, the
    synchronous single-connection reader elsewhere (SQLite: cheaper than any hand-off)."""

    def __init__(self, engine: Any, url: str) -> None:
        self.sync: GenerationReader | None = None
        self.coalesced: CoalescedGenerationReader | None = None
        if engine.dialect.name == "postgresql":
            self.coalesced = CoalescedGenerationReader(url)
        else:
            self.sync = GenerationReader(engine)

    async def read(self, phase_id: int) -> int:
        if self.coalesced is not None:
            return await self.coalesced.read(phase_id)
        assert self.sync is not None
        return self.sync.read(phase_id)

    def close(self) -> None:
        if self.coalesced is not None:
            self.coalesced.close()
        if self.sync is not None:
            self.sync.close()
