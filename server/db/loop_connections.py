"""Asyncio psycopg connections of one event loop, in autocommit, for the upload's two statements.

A CHEM upload on PostgreSQL is two statements (its target read before the body, its accept after
it). Run in the thread pool, each cost a hand-off to a worker thread and back and SQLAlchemy's
execution of a statement, together about a third of the API's CPU per upload; awaited here on
the event loop they cost neither, and a statement that waits (a lock) does not block the loop.

Statements are SQLAlchemy constructs compiled once for the engine's dialect (psycopg's
``%(name)s`` placeholders); :class:`LoopStatement` applies the bound values' and the columns'
own processors (JSON, UTC datetimes, enums), so values go in and come out as through the engine.
Up to ``size`` connections (more requests wait for one); bound to the event loop they are first
used on, and reopened on another one (a new TestClient). A failed statement closes its
connection and raises.
"""

from __future__ import annotations

import asyncio
import contextlib
from collections.abc import AsyncIterator, Callable, Mapping
from typing import Any

from sqlalchemy.engine import Dialect, make_url
from sqlalchemy.sql.compiler import SQLCompiler
from sqlalchemy.sql.elements import ClauseElement


def conninfo(sqlalchemy_url: str) -> str:
    """A libpq URL for psycopg from a SQLAlchemy ``postgresql+psycopg://`` URL."""
    url = make_url(sqlalchemy_url).set(drivername="postgresql")
    return url.render_as_string(hide_password=False)


class LoopStatement:
    """A statement compiled for psycopg, with its parameters' and columns' processors."""

    def __init__(self, statement: ClauseElement, dialect: Dialect) -> None:
        compiled = statement.compile(dialect=dialect)
        assert isinstance(compiled, SQLCompiler)
        self.sql = compiled.string
        self._binds: dict[str, Callable[[Any], Any]] = {}
        for name, bind in compiled.binds.items():
            process = bind.type.dialect_impl(dialect).bind_processor(dialect)
            if process is not None:
                self._binds[name] = process
        columns = getattr(statement, "selected_columns", None)
        self._results: list[Callable[[Any], Any] | None] | None = None
        if columns is not None:
            self._results = [
                c.type.dialect_impl(dialect).result_processor(dialect, None) for c in columns
            ]

    def params(self, values: Mapping[str, Any]) -> dict[str, Any]:
        out = dict(values)
        for name, process in self._binds.items():
            if name in out:
                out[name] = process(out[name])
        return out

    def row(self, raw: tuple[Any, ...] | None) -> list[Any] | None:
        if raw is None:
            return None
        if self._results is None:
            return list(raw)
        return [
            value if process is None else process(value)
            for value, process in zip(raw, self._results, strict=True)
        ]


class LoopConnections:
    def __init__(self, url: str, size: int) -> None:
        self.conninfo = conninfo(url)
        self.size = max(1, size)
        self._loop: asyncio.AbstractEventLoop | None = None
        self._idle: list[Any] = []
        self._open = 0
        self._freed: asyncio.Condition | None = None

    def _bind(self) -> asyncio.Condition:
        loop = asyncio.get_running_loop()
        if loop is not self._loop or self._freed is None:
            self.close()
            self._loop = loop
            self._freed = asyncio.Condition()
        return self._freed

    async def first(self, statement: LoopStatement, values: Mapping[str, Any]) -> list[Any] | None:
        """The statement's first row (processed), or None; committed (autocommit)."""
        async with self._connection() as conn:
            cursor = await conn.execute(statement.sql, statement.params(values), prepare=True)
            raw = await cursor.fetchone() if cursor.description is not None else None
        return statement.row(raw)

    @contextlib.asynccontextmanager
    async def _connection(self) -> AsyncIterator[Any]:
        conn = await self._acquire()
        try:
            yield conn
        except BaseException:
            _finish(conn)
            await self._release(None)
            raise
        await self._release(conn)

    async def _acquire(self) -> Any:
        import psycopg

        freed = self._bind()
        async with freed:
            while not self._idle and self._open >= self.size:
                await freed.wait()
            if self._idle:
                return self._idle.pop()
            self._open += 1
        try:
            return await psycopg.AsyncConnection.connect(self.conninfo, autocommit=True)
        except BaseException:
            await self._release(None)
            raise

    async def _release(self, conn: Any) -> None:
        freed = self._freed
        if freed is None or asyncio.get_running_loop() is not self._loop:
            _finish(conn)  # closed, or rebound to another loop, meanwhile
            return
        async with freed:
            if conn is None:
                self._open -= 1
            else:
                self._idle.append(conn)
            freed.notify()

    def close(self) -> None:
        """Close every idle connection (at the libpq level: no await, any loop)."""
        for conn in self._idle:
            _finish(conn)
        self._idle = []
        self._open = 0
        self._freed = None


def _finish(conn: Any) -> None:
    if conn is not None:
        with contextlib.suppress(Exception):
            conn.pgconn.finish()
