"""Scratch PostgreSQL databases (test sessions, benchmarks) are dropped even while something
still holds a connection to them, and a drop that keeps failing is raised, not swallowed."""

from __future__ import annotations

import os

import pytest
from sqlalchemy import create_engine, text
from sqlalchemy.engine import make_url
from sqlalchemy.exc import DBAPIError

from tests.support import scratch_database as scratch

pytestmark = pytest.mark.postgres


def _exists(server_url: str, name: str) -> bool:
    admin = create_engine(server_url)
    try:
        with admin.connect() as conn:
            found = conn.execute(
                text("SELECT 1 FROM pg_database WHERE datname = :n"), {"n": name}
            ).first()
        return found is not None
    finally:
        admin.dispose()


def test_dropped_although_a_connection_stays_open() -> None:
    server_url = os.environ["LBD_TEST_POSTGRES_URL"]
    with scratch.scratch_database(server_url, "lbd_scratchtest") as url:
        name = make_url(url).database
        assert name is not None
        assert name.startswith("lbd_scratchtest_")
        holder = create_engine(url, poolclass=None)
        conn = holder.connect()  # left open on purpose: a leaked session of a test or bench
        conn.execute(text("CREATE TABLE t (x int)"))
        conn.commit()
        assert _exists(server_url, name)
    assert not _exists(server_url, name)
    holder.dispose()


def test_a_drop_that_keeps_failing_is_raised(monkeypatch: pytest.MonkeyPatch) -> None:
    server_url = os.environ["LBD_TEST_POSTGRES_URL"]
    admin = create_engine(server_url, isolation_level="AUTOCOMMIT")
    monkeypatch.setattr(scratch, "DROP_PAUSE_SECONDS", 0.0)
    monkeypatch.setattr(scratch, "DROP_ATTEMPTS", 2)
    try:
        with pytest.raises(DBAPIError):  # a name PostgreSQL refuses: the error reaches the caller
            scratch.drop_database(admin, 'no"such')
    finally:
        admin.dispose()
