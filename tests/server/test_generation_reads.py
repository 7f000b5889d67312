"""The leaderboard route's generation read on PostgreSQL: awaited, shared by concurrent requests,
and never older than a change committed before the request (a request arriving while a read is
in flight waits for the next read); it recovers from a broken connection."""

from __future__ import annotations

import asyncio
from typing import Any

import pytest

from server.boards import generation
from server.boards.generation_reads import CoalescedGenerationReader, GenerationReads
from server.db.engine import Database


@pytest.fixture
def pg(db: Database) -> Database:
    if db.dialect != "postgresql":
        pytest.skip("the coalesced reader is PostgreSQL's")
    return db


def bump(db: Database, phase: int, times: int = 1) -> None:
    with db.write() as session:
        for _ in range(times):
            generation.bump(session, phase)


class CountingReader(CoalescedGenerationReader):
    """Counts the round trips that answered (the reader itself keeps no count)."""

    def __init__(self, url: str) -> None:
        super().__init__(url)
        self.reads = 0

    async def _query(self, phase_id: int) -> int:
        value = await super()._query(phase_id)
        self.reads += 1
        return value


def test_follows_bumps_shares_reads_and_recovers(
    pg: Database, competition: dict[tuple[str, str], int]
) -> None:
    phase = competition[("chem", "validation")]
    reader = CountingReader(pg.url)

    async def scenario() -> None:
        start = await reader.read(phase)
        bump(pg, phase, 2)
        assert await reader.read(phase) == start + 2
        assert await reader.read(987654) == 0  # never bumped
        before = reader.reads
        values = await asyncio.gather(*(reader.read(phase) for _ in range(50)))
        assert values == [start + 2] * 50
        assert reader.reads - before <= 2  # one read in flight, one for all who came meanwhile
        reader._conn.pgconn.finish()  # the connection breaks
        with pytest.raises(Exception):  # noqa: B017,PT011 (driver-specific error)
            await reader.read(phase)
        assert await reader.read(phase) == start + 2  # reconnected

    try:
        asyncio.run(scenario())
        asyncio.run(scenario())  # another event loop: a connection of its own
    finally:
        reader.close()


class GatedReader(CountingReader):
    """Holds the first read's answer (read from the database) until the test releases it."""

    def __init__(self, url: str) -> None:
        super().__init__(url)
        self.read_done = asyncio.Event()
        self.release = asyncio.Event()
        self.first = True

    async def _query(self, phase_id: int) -> int:
        value = await super()._query(phase_id)
        if self.first:
            self.first = False
            self.read_done.set()
            await self.release.wait()
        return value


def test_a_request_never_gets_a_read_made_before_it_arrived(
    pg: Database, competition: dict[tuple[str, str], int]
) -> None:
    phase = competition[("chem", "validation")]

    async def scenario() -> tuple[int, int, int]:
        reader = GatedReader(pg.url)
        try:
            early = asyncio.ensure_future(reader.read(phase))
            await reader.read_done.wait()  # the first read has its (old) answer, not yet given
            bump(pg, phase)  # committed before the second request arrives
            late = asyncio.ensure_future(reader.read(phase))
            await asyncio.sleep(0)
            reader.release.set()
            return await early, await late, reader.reads
        finally:
            reader.close()

    early, late, reads = asyncio.run(scenario())
    assert late == early + 1  # the late request waited for a read of its own
    assert reads == 2


def test_route_reader_is_async_on_both_databases(
    db: Database, competition: dict[tuple[str, str], int]
) -> None:
    phase = competition[("chem", "validation")]
    reads = GenerationReads(db.engine, db.url)
    expected: dict[str, Any] = {"postgresql": CoalescedGenerationReader, "sqlite": type(None)}
    assert isinstance(reads.coalesced, expected[db.dialect])
    try:
        start = asyncio.run(reads.read(phase))
        bump(db, phase)
        assert asyncio.run(reads.read(phase)) == start + 1
    finally:
        reads.close()
